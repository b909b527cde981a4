"""reports: the ``ddc`` command, HTML design reports, figures and JSON certificates.

Holds no physics: it calls ``design`` and ``linmodel`` and presents their results.
"""
