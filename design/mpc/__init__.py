"""Model predictive control beside DDC: a constrained linear MPC with base-motion preview (QP on OSQP)."""

from .problem import DenseQp, LinearModel, MpcWeights, QpStructure, QpVectors
from .model import ScaledModel, arm_model, operating_point, torque_scale
from .preview import HarmonicPredictor, HoldPredictor, predictor
from .solvers import SOLVED, SOLVERS, DaqpMpc, OsqpMpc, ProxsuiteMpc, cvxpy_reference
from .controller import MpcController, MpcSettings, MpcStep, mpc_weights
from .table2 import MpcCase, MpcRunStats, run_mpc_case, simulate_mpc
from .zmp import ZmpMpcRun, ZmpMpcSettings, simulate_zmp_mpc
from .margins import LinearMpc, MpcMargins, linear_mpc, mpc_margins

__all__ = ["DenseQp", "LinearModel", "MpcWeights", "QpStructure", "QpVectors",
           "ScaledModel", "arm_model", "operating_point", "torque_scale",
           "HarmonicPredictor", "HoldPredictor", "predictor",
           "SOLVED", "SOLVERS", "DaqpMpc", "OsqpMpc", "ProxsuiteMpc", "cvxpy_reference",
           "MpcController", "MpcSettings", "MpcStep", "mpc_weights",
           "MpcCase", "MpcRunStats", "run_mpc_case", "simulate_mpc",
           "ZmpMpcRun", "ZmpMpcSettings", "simulate_zmp_mpc",
           "LinearMpc", "MpcMargins", "linear_mpc", "mpc_margins"]
