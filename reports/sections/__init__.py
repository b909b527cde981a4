"""One module per report section, found by name and ordered by ``ORDER`` (see ``reports.report``).

A section module defines ``ORDER`` (int), ``TITLE`` and ``build(ctx) -> str``
(an HTML fragment; figures embedded with ``ctx.figure(fig)``).
"""
