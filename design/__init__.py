"""design: controllers (PID, DDC), closed loops, simulation, stability, ZMP filter, contact.

Returns data; never plots, reads files or parses command lines.
"""

__all__: list[str] = []
