"""design: the controller and everything that checks it, following the paper's block diagram.

blocks (sensors, PID, DDC) -> loops (closed loops, Bode) -> simulation (time domain, Table 2)
-> stability (certificates) ; zmp (tip-over) ; contact (estimation, planning) ; cooperative (insertion)
; export (the controller as C99, and that C in the loop) ; mpc (model predictive control beside DDC) ;
sweep (many robot variants through those analyses) ; tuning (gains to a specification).
Returns data; never plots, reads files other than scenarios, or parses command lines.
"""

from . import blocks, contact, cooperative, export, loops, mpc, simulation, stability, sweep, tuning, zmp

from .blocks import *  # noqa: F401,F403
from .blocks import __all__ as _blocks_all
from .loops import *  # noqa: F401,F403
from .loops import __all__ as _loops_all
from .simulation import *  # noqa: F401,F403
from .simulation import __all__ as _simulation_all
from .stability import *  # noqa: F401,F403
from .stability import __all__ as _stability_all
from .zmp import *  # noqa: F401,F403
from .zmp import __all__ as _zmp_all
from .contact import *  # noqa: F401,F403
from .contact import __all__ as _contact_all
from .cooperative import *  # noqa: F401,F403
from .cooperative import __all__ as _cooperative_all
from .export import *  # noqa: F401,F403
from .export import __all__ as _export_all
from .mpc import *  # noqa: F401,F403
from .mpc import __all__ as _mpc_all
from .sweep import *  # noqa: F401,F403
from .sweep import __all__ as _sweep_all
from .tuning import *  # noqa: F401,F403
from .tuning import __all__ as _tuning_all

__all__ = ["blocks", "contact", "cooperative", "export", "loops", "mpc", "simulation", "stability", "sweep", "tuning",
           "zmp"]
for _names in (_blocks_all, _loops_all, _simulation_all, _stability_all, _zmp_all, _contact_all, _cooperative_all,
               _export_all, _mpc_all, _sweep_all, _tuning_all):
    __all__ += [n for n in _names if n not in __all__]
