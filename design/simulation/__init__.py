"""Time-domain simulation: prescribed base motion, the sampled nonlinear simulator, accuracy checks, Table 2."""

from .motion import (BaseMotion,)
from .options import (SimulationOptions, SimulationResult, tip_force_samples)
from .simulator import (Simulator, simulator, simulate, jit_available)
from .shared import (structure_of, shared_simulator)
from .period_map import (PeriodMap, JacobianParts)
from .equilibrium import (Equilibrium, newton_fixed_point)
from .accuracy import (steady_amplitude, step_halving_error, SinusoidFit, sinusoid_fit, sinusoid_fits)
from .periodic import (periodic_start, linear_periodic_start, SHOOTING_STEPS)
from .forced_response import (SeedStats, ForcedResponse, forced_responses, fit_periods)
from .table2 import (Table2Scenario, Amplitude, Table2Row, Table2Result, load_table2_scenario, table2_scenario_from_dict, scenario_robot, run_table2, run_case, run_amplitude)
from .sensitivity import (DdcSensitivity, ddc_sensitivity, HighFrequencyLimits, high_frequency_limits, sensor_phase_lag_deg)

__all__ = ['BaseMotion', 'SimulationOptions', 'SimulationResult', 'tip_force_samples', 'Simulator', 'simulator', 'simulate', 'steady_amplitude', 'step_halving_error', 'jit_available', 'structure_of', 'shared_simulator', 'PeriodMap', 'JacobianParts', 'Equilibrium', 'newton_fixed_point', 'Table2Scenario', 'Amplitude', 'Table2Row', 'Table2Result', 'load_table2_scenario', 'table2_scenario_from_dict', 'scenario_robot', 'run_table2', 'run_case', 'run_amplitude', 'DdcSensitivity', 'ddc_sensitivity', 'HighFrequencyLimits', 'high_frequency_limits', 'sensor_phase_lag_deg',
           'SinusoidFit', 'sinusoid_fit', 'sinusoid_fits', 'SeedStats', 'ForcedResponse', 'forced_responses', 'fit_periods',
           'periodic_start', 'linear_periodic_start', 'SHOOTING_STEPS']
