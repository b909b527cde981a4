"""design: controllers (PID, DDC), closed loops, simulation, stability, ZMP filter, contact.

Returns data; never plots, reads files or parses command lines.
"""

__all__: list[str] = []

from .closed_loop import Blocks, ClosedLoop, closed_loop, closed_loops, default_blocks, joint_loop
from .controllers import PIDGains, ddc_block, ddc_feedforward, gravity_compensation, pid_block
from .controllers import (DDCMode, ddc_mode, ddc_torque, external_acceleration, predicted_reaction,
                          reaction_aware_gains, reaction_latency_s, reaction_matrix)
from .frequency import TABLE2_HZ, BodeData, bode_data, bode_json, joint_margins
from .sensors import SensorModel, sensor_block

__all__ += ["Blocks", "ClosedLoop", "closed_loop", "closed_loops", "default_blocks", "joint_loop",
            "PIDGains", "pid_block", "ddc_block", "ddc_feedforward", "gravity_compensation",
            "DDCMode", "ddc_mode", "ddc_torque", "external_acceleration", "predicted_reaction",
            "reaction_aware_gains", "reaction_latency_s", "reaction_matrix",
            "TABLE2_HZ", "BodeData", "bode_data", "bode_json", "joint_margins",
            "SensorModel", "sensor_block"]

from .contact import (ContactError, ContactEstimate, ContactGeometryError, ContactState, InfeasibleWrenchError,
                      InsertionGeometry, NoiseModel, ObjectGeometry, Pose, SiteGeometry, WrenchReading,
                      combine_wrenches, estimate_contact, forward_wrench, paper_geometry)
from .contact_montecarlo import LocationStudy, location_error_study
from .insertion_planner import (PlannerParams, PlanStep, insertion_study, least_resistance_direction,
                                planner_step, quasi_static_step, simulate_insertion)

__all__ += ["ContactError", "ContactEstimate", "ContactGeometryError", "ContactState", "InfeasibleWrenchError",
            "InsertionGeometry", "NoiseModel", "ObjectGeometry", "Pose", "SiteGeometry", "WrenchReading",
            "combine_wrenches", "estimate_contact", "forward_wrench", "paper_geometry",
            "LocationStudy", "location_error_study",
            "PlannerParams", "PlanStep", "insertion_study", "least_resistance_direction", "planner_step",
            "quasi_static_step", "simulate_insertion"]

from .zmp import ZmpFunctions, footprint_world, ground_height, zmp, zmp_affine, zmp_functions
# (the cached factory design.zmp_filter.zmp_filter is not re-exported: it would shadow the module's name)
from .zmp_filter import FilterResult, ZmpFilter, ZmpFilterReference, ZmpFilterSettings
from .zmp_scenario import ZmpRun, ZmpScenario, ZmpScenarioResult, run_zmp_scenario, simulate_zmp

__all__ += ["ZmpFunctions", "footprint_world", "ground_height", "zmp", "zmp_affine", "zmp_functions",
            "FilterResult", "ZmpFilter", "ZmpFilterReference", "ZmpFilterSettings",
            "ZmpRun", "ZmpScenario", "ZmpScenarioResult", "run_zmp_scenario", "simulate_zmp"]

from .simulation import (BaseMotion, SimulationOptions, SimulationResult, Simulator, simulate, simulator,
                         steady_amplitude, step_halving_error)
from .table2 import Table2Result, Table2Row, Table2Scenario, load_scenario, run_table2

__all__ += ["BaseMotion", "SimulationOptions", "SimulationResult", "Simulator", "simulate", "simulator",
            "steady_amplitude", "step_halving_error",
            "Table2Result", "Table2Row", "Table2Scenario", "load_scenario", "run_table2"]
