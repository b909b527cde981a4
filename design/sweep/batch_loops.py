"""The closed loops of :mod:`design.loops` for a batch of robots of one structure, as stacked arrays.

A sweep evaluates the same loop (Fig. 2, Eqs. 15-16) for thousands of robots that differ only
in numbers. The interconnection of the blocks is a fixed linear map of their matrices, so it is
read once from ``control.interconnect`` (:func:`design.loops.motion_interconnection`,
:func:`design.loops.joint_loop_interconnection`: its ``connect_map``, ``input_map`` and
``output_map``) and applied to the stacked block matrices of the whole batch
(:func:`batched_interconnect`): with ``u_b = K y_b + E u``, ``y_b = C_b x + D_b u_b`` and
``M = (I - K D_b)^-1``,

    A = A_b + B_b M K C_b,   B = B_b M E,   [y_b; u_b] = [I + D_b M K; M K] C_b x + [D_b M E; M E] u,

the outputs ``y = O [y_b; u_b]``. The block matrices come from the same block functions as the
single-robot path (:func:`design.blocks.pid.pid_block`, :func:`design.blocks.ddc.ddc_block`,
:func:`design.blocks.sensors.sensor_block`) and the plant from the parametric arm linearisation
(:mod:`linmodel.parametric`). Frequency responses are batched linear solves.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import control as ct
import numpy as np

import linmodel
from linmodel.linearise import (ERRORS, VEHICLE, VEHICLE_DDOT, VEHICLE_DOT, joint_names,
                                joint_rate_names, torque_names)

from ..blocks.ddc import ddc_block
from ..blocks.pid import PIDGains, pid_block
from ..blocks.sensors import SensorModel, sensor_block
from ..loops.closed_loop import Blocks, joint_loop_interconnection, motion_interconnection

__all__ = ["ArmTerms", "BatchLoops", "batched_interconnect", "batch_loops", "motion_response"]

Mats = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class ArmTerms:
    """The fields of a :class:`linmodel.Linearisation` that the loop's blocks read, for one robot.

    ``pid_block`` reads ``n``, ``gravity_joints``, ``gravity_vehicle``; ``ddc_block`` reads
    ``n``, ``F_v``, ``velocity_coupling`` (the DDC's model is the robot itself).
    """

    n: int
    gravity_joints: np.ndarray
    gravity_vehicle: np.ndarray
    F_v: np.ndarray
    velocity_coupling: np.ndarray


def _mats(sys: ct.StateSpace) -> Mats:
    return tuple(np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))


def batched_interconnect(ic: ct.LinearICSystem, blocks: list[Mats]) -> Mats:
    """``ic``'s interconnection applied to stacked block matrices (module docstring).

    ``blocks[k]`` holds the matrices of ``ic.syslist[k]``, each (N, rows, cols) (a 2-D
    array is shared by the whole batch). Returns ``(A, B, C, D)``, each (N, rows, cols).
    """
    N = max(m.shape[0] for mats in blocks for m in mats if m.ndim == 3)
    full = [tuple(np.broadcast_to(m, (N,) + m.shape[-2:]) for m in mats) for mats in blocks]
    nx = sum(m[0].shape[-1] for m in full)
    ny = sum(m[2].shape[-2] for m in full)
    nu = sum(m[1].shape[-1] for m in full)
    Ab, Bb = np.zeros((N, nx, nx)), np.zeros((N, nx, nu))
    Cb, Db = np.zeros((N, ny, nx)), np.zeros((N, ny, nu))
    ix = iy = iu = 0
    for A, B, C, D in full:
        sx, sy, su = A.shape[-1], C.shape[-2], B.shape[-1]
        Ab[:, ix:ix + sx, ix:ix + sx] = A
        Bb[:, ix:ix + sx, iu:iu + su] = B
        Cb[:, iy:iy + sy, ix:ix + sx] = C
        Db[:, iy:iy + sy, iu:iu + su] = D
        ix, iy, iu = ix + sx, iy + sy, iu + su
    K, E, O = (np.asarray(m, dtype=float) for m in (ic.connect_map, ic.input_map, ic.output_map))
    M = np.linalg.inv(np.eye(nu) - K @ Db)
    MK, ME = M @ K, M @ E
    A = Ab + Bb @ MK @ Cb
    B = Bb @ ME
    Oy, Ou = O[:, :ny], O[:, ny:]
    C = (Oy @ (Cb + Db @ MK @ Cb)) + Ou @ (MK @ Cb)
    D = Oy @ (Db @ ME) + Ou @ ME
    return A, B, C, D


def _plant(arm: dict[str, np.ndarray], k: int, n: int) -> ct.StateSpace:
    joints = joint_names(n)
    return ct.ss(arm["arm_A"][k], arm["arm_B"][k], arm["arm_C"][k], arm["arm_D"][k], name="plant",
                 states=joints + joint_rate_names(n),
                 inputs=torque_names(n) + list(VEHICLE) + list(VEHICLE_DOT) + list(VEHICLE_DDOT),
                 outputs=joints + list(ERRORS))


@lru_cache(maxsize=256)
def _sensors(model: SensorModel) -> Mats:
    return _mats(sensor_block(model))


@dataclass(frozen=True)
class BatchLoops:
    """The loops of a batch: ``motion[key]`` (``"without_ddc"``/``"with_ddc"``) and ``joint[j]``.

    Each is ``(A, B, C, D)`` stacked (N, rows, cols): ``motion`` as
    :attr:`design.loops.ClosedLoop.motion` (inputs ``MOTION_INPUTS``, outputs the errors then
    the joints), ``joint[j]`` as :func:`design.loops.joint_loop` (``L = -sys``, SISO).
    """

    motion: dict[str, Mats]
    joint: list[Mats]


def batch_loops(robots: list[linmodel.Robot], arm: dict[str, np.ndarray]) -> BatchLoops:
    """The closed loops of ``robots`` (one structure) from their parametric arm terms ``arm``.

    Blocks as :func:`design.loops.default_blocks` with its defaults (measured gravity, the
    robot's own payload in the DDC model, 3rd-order Pade sensor delays).
    """
    n = robots[0].n
    per = []
    for k, robot in enumerate(robots):
        view = ArmTerms(n, arm["gravity_joints"][k], arm["gravity_vehicle"][k], arm["F_v"][k],
                        arm["velocity_coupling"][k])
        per.append((_mats(pid_block(PIDGains.from_robot(robot), view, "measured")), _mats(ddc_block(view)),
                    _sensors(SensorModel.from_robot(robot))))
    shapes = {tuple(m.shape for m in p[2]) for p in per}
    if len(shapes) != 1:
        raise ValueError("the batch's sensor blocks differ in structure; group the robots by structure first")
    ref = robots[0]
    sm = SensorModel.from_robot(ref)
    view0 = ArmTerms(n, arm["gravity_joints"][0], arm["gravity_vehicle"][0], arm["F_v"][0],
                     arm["velocity_coupling"][0])
    blocks = Blocks(plant=_plant(arm, 0, n), controller=pid_block(PIDGains.from_robot(ref), view0, "measured"),
                    ddc=ddc_block(view0), sensors=sensor_block(sm), n=n)
    plant = (arm["arm_A"], arm["arm_B"], arm["arm_C"], arm["arm_D"])
    ctrl = tuple(np.stack([p[0][i] for p in per]) for i in range(4))
    ddc = tuple(np.stack([p[1][i] for p in per]) for i in range(4))
    sens = tuple(np.stack([p[2][i] for p in per]) for i in range(4))
    motion = {}
    for key, with_ddc in (("without_ddc", False), ("with_ddc", True)):
        ic = motion_interconnection(blocks, with_ddc)
        mats = [plant, sens, ctrl, _mats(ic.syslist[3])] + ([ddc] if with_ddc else [])
        motion[key] = batched_interconnect(ic, mats)
    joint = []
    for j in range(n):
        ic = joint_loop_interconnection(blocks, j)
        A, B, C, D = batched_interconnect(ic, [plant, ctrl, _mats(ic.syslist[2])])
        joint.append((A, B, -C, -D))
    return BatchLoops(motion=motion, joint=joint)


def motion_response(mats: Mats, frequencies_hz, outputs: int = len(ERRORS)) -> np.ndarray:
    """Complex response from ``x_v, y_v, theta_v`` of a batch of motion loops, (N, outputs, 3, freqs).

    As :meth:`design.loops.ClosedLoop.response`: ``G_p + s G_v + s^2 G_a`` on the position,
    rate and acceleration inputs, with the first ``outputs`` outputs (the errors).
    """
    A, B, C, D = mats
    s = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    N, nx = A.shape[0], A.shape[1]
    lhs = s[None, :, None, None] * np.eye(nx) - A[:, None]
    X = np.linalg.solve(lhs, np.broadcast_to(B[:, None], (N, s.size) + B.shape[1:]))
    G = C[:, None, :outputs] @ X + D[:, None, :outputs]          # (N, freqs, outputs, 9)
    k = len(VEHICLE)
    ss = s[None, :, None, None]
    R = G[..., :k] + ss * G[..., k:2 * k] + ss**2 * G[..., 2 * k:3 * k]
    return R.transpose(0, 2, 3, 1)
