"""Continuous-time closed loops with and without DDC, and their frequency data (Bode, margins)."""

from .closed_loop import (Blocks, ClosedLoop, default_blocks, closed_loop, closed_loops, from_derivative_inputs, joint_loop, MOTION_INPUTS,
                          motion_interconnection, joint_loop_interconnection)
from .frequency import (TABLE2_HZ, BodeData, bode_data, bode_json, continuous_joint_margins, frequency_gain)
from .suppression import (SuppressionStudy, suppression_study)

__all__ = ['Blocks', 'ClosedLoop', 'default_blocks', 'closed_loop', 'closed_loops', 'from_derivative_inputs', 'joint_loop', 'MOTION_INPUTS', 'motion_interconnection', 'joint_loop_interconnection', 'TABLE2_HZ', 'BodeData', 'bode_data', 'bode_json', 'continuous_joint_margins', 'frequency_gain', 'SuppressionStudy', 'suppression_study']
