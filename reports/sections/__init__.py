"""One module per report section; ``reports.report`` calls them in order and passes results on.

A section module defines ``ORDER`` (its place on the page), ``TITLE``, a frozen dataclass of
its result, ``compute(robot, ...) -> result`` (design calls; results of other sections passed
explicitly) and ``render(result) -> str``, an HTML fragment from its template
``reports/templates/<section>.html.j2`` in which every number is a field of the result.
"""
