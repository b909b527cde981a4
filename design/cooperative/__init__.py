"""Cooperative insertion: the two-robot closed chain, its scenario, scene, planner and the insertion run."""

from .chain import (ChainModel, build_chain, PARAM_LAYOUT, Y_LAYOUT)
from .scenario import (SceneConfig, SegmentConfig, GraspConfig, StageConfig, EstimateConfig, PlanConfig,
                       LimitsConfig, RunConfig, CooperativeScenario, load_cooperative_scenario,
                       cooperative_scenario_from_dict)
from .scene import (arm_ik, OutOfReach, Scene, segment_axis)
from .wrist_sensing import (wrist_contact_wrench, segment_inertia_wrench)
from .planner import (PHASES, IntervalReading, InsertionPlanner)
from .kinematics import (link_points_function, link_points)
from .chain_loop import (ChainLoop,)
from .mpc_master import (COOPERATIVE_MPC, MpcMaster, MpcMasterStats, SampledJoint)
from .run import (CooperativeRun, InsertionComparison, run_insertion, compare_insertion, chain_model, software_loop,
                  insertion_not_applicable, mpc_loop)

__all__ = ['ChainModel', 'build_chain', 'PARAM_LAYOUT', 'Y_LAYOUT',
           'SceneConfig', 'SegmentConfig', 'GraspConfig', 'StageConfig', 'EstimateConfig', 'PlanConfig',
           'LimitsConfig', 'RunConfig', 'CooperativeScenario', 'load_cooperative_scenario',
           'cooperative_scenario_from_dict',
           'arm_ik', 'OutOfReach', 'Scene', 'segment_axis',
           'wrist_contact_wrench', 'segment_inertia_wrench',
           'PHASES', 'IntervalReading', 'InsertionPlanner',
           'CooperativeRun', 'InsertionComparison', 'run_insertion', 'compare_insertion', 'chain_model', 'insertion_not_applicable', 'link_points_function', 'link_points',
           'ChainLoop', 'software_loop', 'COOPERATIVE_MPC', 'MpcMaster', 'MpcMasterStats', 'SampledJoint', 'mpc_loop']
