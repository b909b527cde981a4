"""One module per ``ddc`` subcommand, found by name (see ``reports.cli``).

A command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int`` (0 success, 1 the analysis answered "no").
"""
