"""Continuous-time closed loops with and without DDC, and their frequency data (Bode, margins, disk margins)."""

from .closed_loop import (Blocks, ClosedLoop, default_blocks, closed_loop, closed_loops, from_derivative_inputs, joint_loop, MOTION_INPUTS,
                          motion_interconnection, joint_loop_interconnection)
from .frequency import (TABLE2_HZ, BodeData, bode_data, bode_json, continuous_joint_margins, frequency_gain,
                        margin_summary)
from .mu import (mu_upper, mu_lower, mu_bounds, mu_upper_osborne, osborne_scalings)
from .disk_margins import (BrokenLoop, DiskMargin, broken_loop_of, sensitivity_response, disk_gain_phase, loop_at_a_time_disk_margins, multiloop_disk_margin, perturbation_realisation, perturbed_closed_loop_poles, disk_margin_summary, joint_loops_broken)
from .suppression import (SuppressionStudy, suppression_study)

__all__ = ['Blocks', 'ClosedLoop', 'default_blocks', 'closed_loop', 'closed_loops', 'from_derivative_inputs', 'joint_loop', 'MOTION_INPUTS', 'TABLE2_HZ', 'BodeData', 'bode_data', 'bode_json', 'continuous_joint_margins', 'frequency_gain', 'margin_summary', 'SuppressionStudy', 'suppression_study', 'BrokenLoop', 'DiskMargin', 'broken_loop_of', 'sensitivity_response', 'mu_bounds', 'mu_upper', 'mu_lower', 'mu_upper_osborne', 'osborne_scalings', 'disk_gain_phase', 'loop_at_a_time_disk_margins', 'multiloop_disk_margin', 'perturbation_realisation', 'perturbed_closed_loop_poles', 'disk_margin_summary', 'joint_loops_broken', 'motion_interconnection', 'joint_loop_interconnection']
