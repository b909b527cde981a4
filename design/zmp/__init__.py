"""Zero-moment point (Eq. 20), its affine form, the tip-over QP filter and the swing scenario."""

from .point import (ZmpFunctions, zero_moment_point, zmp_affine, zmp_functions, footprint_world, ground_height)
from .filter import (ZmpFilterSettings, FilterResult, ZmpFilter, zmp_filter)
from .reference import (ZmpFilterReference,)
from .shared import (dynamics_of, shared_zmp_dynamics, zmp_keys)
from .scenario import (ZmpScenario, ZmpRun, ZmpScenarioResult, run_zmp_scenario, simulate_zmp, static_equilibrium, default_endpoints)

__all__ = ['ZmpFunctions', 'zero_moment_point', 'zmp_affine', 'zmp_functions', 'footprint_world', 'ground_height', 'ZmpFilterSettings', 'FilterResult', 'ZmpFilter', 'ZmpFilterReference', 'zmp_filter', 'ZmpScenario', 'ZmpRun', 'ZmpScenarioResult', 'run_zmp_scenario', 'simulate_zmp', 'static_equilibrium', 'default_endpoints', 'shared_zmp_dynamics', 'zmp_keys', 'dynamics_of']
