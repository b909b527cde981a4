"""Stability certificates (Eqs. 17-19): certification grid, sampled loops, Lyapunov premises, robust LMI."""

from .grid import (CertificationGrid, certification_grid, GridData, evaluate_grid, grid_points, default_points_per_axis, DEFAULT_MAX_POINTS, MAX_GRID_POINTS, DEFAULT_GRID, DEFAULT_POSE_HALFWIDTH, EQUILIBRIUM_TOL, NEWTON_ITERATIONS)
from .period_loop import (LoopOptions, PeriodLoop, period_loop, broken_loop, holding_beyond_limits, loop_simulator, check_loop_step, prepare_loops, SUBSTEPS, EQUILIBRIUM_STEP_TOL, coupled_blocks, ddc_loop_gain)
from .cost import (CertifyCost, certify_cost, loop_instructions, compile_worth_it, finest_grid, default_grid, memory_limit_bytes, DEFAULT_MAX_SECONDS, DEFAULT_GRID_SECONDS, COMPILE_MIN_POINTS, COMPILE_MAX_INSTRUCTIONS)
from .lyapunov import (PremiseResults, check_premises, LyapunovRun, lyapunov_simulation, lyapunov_runs, LyapunovMotion)
from .lmi_coordinates import (modal_coordinates, balance)
from .lmi import (LMIResult, robust_lmi, check_common_lyapunov, a_posteriori, decay_rate, dual_bound,
                  solve_seconds, MAX_SOLVE_SECONDS)
from .checks import (Check, Certificate, REQUIRED_CHECKS)
from .statics import (equilibrium_check_numbers, static_zmp, tip_over_bounds, holding_torques, table2_peak_torques, statics_checks, ddc_torque_check)
from .certificate import (certify, SCOPES, dlyap_certificates, sampled_joint_margins, loop_margins, SKEW_TOL, BALANCE_TOL, CONVERGENCE_RATIO)
from .passivity import (skew_symmetry_residual)
from .disk_margin_check import (sampled_input_loop, nominal_sampled_loop, sampled_disk_margins, disk_margin_check)

__all__ = ['CertificationGrid', 'certification_grid', 'GridData', 'evaluate_grid', 'grid_points', 'default_points_per_axis', 'DEFAULT_MAX_POINTS', 'MAX_GRID_POINTS', 'DEFAULT_GRID', 'DEFAULT_POSE_HALFWIDTH', 'EQUILIBRIUM_TOL', 'NEWTON_ITERATIONS', 'LoopOptions', 'PeriodLoop', 'period_loop', 'broken_loop', 'holding_beyond_limits', 'loop_simulator', 'check_loop_step', 'prepare_loops', 'SUBSTEPS', 'EQUILIBRIUM_STEP_TOL', 'coupled_blocks', 'ddc_loop_gain', 'CertifyCost', 'certify_cost', 'loop_instructions', 'compile_worth_it', 'finest_grid', 'default_grid', 'memory_limit_bytes', 'DEFAULT_MAX_SECONDS', 'DEFAULT_GRID_SECONDS', 'COMPILE_MIN_POINTS', 'COMPILE_MAX_INSTRUCTIONS', 'PremiseResults', 'check_premises', 'LyapunovRun', 'lyapunov_simulation', 'lyapunov_runs', 'LyapunovMotion', 'LMIResult', 'modal_coordinates', 'balance', 'robust_lmi', 'check_common_lyapunov', 'a_posteriori', 'decay_rate', 'dual_bound', 'solve_seconds', 'MAX_SOLVE_SECONDS', 'Check', 'Certificate', 'REQUIRED_CHECKS', 'equilibrium_check_numbers', 'static_zmp', 'tip_over_bounds', 'holding_torques', 'table2_peak_torques', 'statics_checks', 'ddc_torque_check', 'certify', 'SCOPES', 'dlyap_certificates', 'sampled_joint_margins', 'loop_margins', 'SKEW_TOL', 'BALANCE_TOL', 'CONVERGENCE_RATIO', 'skew_symmetry_residual',
           'sampled_input_loop', 'nominal_sampled_loop', 'sampled_disk_margins', 'disk_margin_check']
