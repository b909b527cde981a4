"""design: controllers (PID, DDC), closed loops, simulation, stability, ZMP filter, contact.

Returns data; never plots, reads files or parses command lines.
"""

__all__: list[str] = []

from .closed_loop import Blocks, ClosedLoop, closed_loop, closed_loops, default_blocks, joint_loop
from .controllers import PIDGains, ddc_block, ddc_feedforward, gravity_compensation, pid_block
from .frequency import TABLE2_HZ, BodeData, bode_data, bode_json, joint_margins
from .sensors import SensorModel, sensor_block

__all__ += ["Blocks", "ClosedLoop", "closed_loop", "closed_loops", "default_blocks", "joint_loop",
            "PIDGains", "pid_block", "ddc_block", "ddc_feedforward", "gravity_compensation",
            "TABLE2_HZ", "BodeData", "bode_data", "bode_json", "joint_margins",
            "SensorModel", "sensor_block"]
