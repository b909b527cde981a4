"""linmodel: robot description, suspension reduction (Eq. 1), CasADi dynamics (Eqs. 2-7).

Knows nothing of controllers, files other than robot descriptions, or plots.
"""

from .config import RobotConfigError, RobotConfigWarning
from .description import (Actuators, Controller, Link, Nominal, Payload, Robot, Sensors, Vehicle,
                          Wheel, World, example_toml, load_robot, paper_robot, robot_from_dict,
                          robot_to_toml)
from .dynamics import N_VEHICLE, Body, Dynamics, derive, derived, robot_value
from .compiled import BatchHCG, FastHCG, batch_hcg, fast_hcg
from .suspension import cg_matrices, planar_suspension, series_element
from .linearise import Linearisation, linearise
from . import compile, discrete, frames, latency, layout, reaction, step_limit, strict_json
from .reaction import reaction_matrix
from .compile import CompileError, compile_function, compiler_available
from .layout import Layout
from .parametric import ParametricModel, parametric_model
from .parametric_dynamics import (BoundDynamics, ParametricDynamics, SymbolicDynamics, VariantDynamics,
                                  geometry_names, geometry_vector, parametric_dynamics, symbolic_dynamics)
from .step_limit import RK4_SAFETY, StepLimit, check_rk4_step, rk4_step_limit, suspension_modes

__all__ = [
    "RobotConfigError", "RobotConfigWarning", "Robot", "Vehicle", "Wheel", "Link", "Payload", "World", "Controller",
    "Sensors", "Actuators", "Nominal", "load_robot", "robot_from_dict", "paper_robot",
    "example_toml", "robot_to_toml", "Dynamics", "Body", "derive", "derived", "N_VEHICLE",
    "cg_matrices", "planar_suspension", "series_element",
    "FastHCG", "BatchHCG", "fast_hcg", "batch_hcg",
    "Linearisation", "linearise",
    "compile", "discrete", "frames", "latency", "layout", "reaction", "reaction_matrix", "compile_function", "compiler_available", "CompileError", "Layout",
    "ParametricModel", "parametric_model",
    "ParametricDynamics", "BoundDynamics", "parametric_dynamics", "geometry_names", "geometry_vector",
    "SymbolicDynamics", "VariantDynamics", "symbolic_dynamics", "robot_value",
    "step_limit", "strict_json", "RK4_SAFETY", "StepLimit", "check_rk4_step", "rk4_step_limit", "suspension_modes",
]

__version__ = "0.1.0"
