"""The controller's blocks: sensor models and estimators, PID with gravity compensation, DDC (Eqs. 15-16)."""

from .sensors import (SensorModel, sensor_block, SENSOR_INPUTS, SENSOR_OUTPUTS, measured, attitude_latency_s, estimator_latency_s, tracking_filter, tracking_filter_discrete, thv_ddot_filter)
from .pid import (PIDGains, pid_block, GravityMode)
from .ddc import (ddc_block, DDCMode, ddc_mode, reaction_matrix, reaction_aware_gains, ddc_torque, predicted_reaction, external_acceleration, reaction_latency_s)

__all__ = ['SensorModel', 'sensor_block', 'SENSOR_INPUTS', 'SENSOR_OUTPUTS', 'measured', 'attitude_latency_s', 'estimator_latency_s', 'tracking_filter', 'tracking_filter_discrete', 'thv_ddot_filter', 'PIDGains', 'pid_block', 'GravityMode', 'ddc_block', 'DDCMode', 'ddc_mode', 'reaction_matrix', 'reaction_aware_gains', 'ddc_torque', 'predicted_reaction', 'external_acceleration', 'reaction_latency_s']
