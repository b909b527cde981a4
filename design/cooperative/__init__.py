"""Cooperative insertion: the two-robot closed chain, its scenario and the insertion run."""

from .chain import (ChainModel, build_chain, PARAM_LAYOUT, Y_LAYOUT)
from .run import (SceneConfig, SegmentConfig, GraspConfig, StageConfig, EstimateConfig, PlanConfig, LimitsConfig, RunConfig, CooperativeScenario, load_cooperative_scenario, cooperative_scenario_from_dict, CooperativeRun, InsertionComparison, run_insertion, compare_insertion, chain_model, arm_ik, Scene)
from .kinematics import (link_points_function, link_points)

__all__ = ['ChainModel', 'build_chain', 'PARAM_LAYOUT', 'Y_LAYOUT', 'SceneConfig', 'SegmentConfig', 'GraspConfig', 'StageConfig', 'EstimateConfig', 'PlanConfig', 'LimitsConfig', 'RunConfig', 'CooperativeScenario', 'load_cooperative_scenario', 'cooperative_scenario_from_dict', 'CooperativeRun', 'InsertionComparison', 'run_insertion', 'compare_insertion', 'chain_model', 'arm_ik', 'Scene', 'link_points_function', 'link_points']
