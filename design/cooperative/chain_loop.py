"""Software in the loop for the cooperative insertion: the exported C controller in each robot.

The closed chain's step (:mod:`design.cooperative.chain`) inlines both robots' joint controllers
(the package's sampled controller plus the master/slave terms of Fig. 12 fed forward as a torque).
Here the same step is cut around the joint controllers, per sample:

1. ``pre(X, t, noise, P)`` (CasADi, compiled): what the sensors read, and each robot's set-point
   ``ref`` and feed-forward torque ``tau_ff`` (the master's set-point tracking with the expected
   wrench through ``J^T``, the slave's wrist force control), with the wrist F/T channel's next state;
2. each robot's joint controller: the exported C ``ddc_step`` (:class:`design.export.
   CompiledController`, made for a free vehicle, its ``ddc_reference.tau_ff``), on that robot's
   readings, ``ref`` and ``tau_ff``;
3. ``post(X, tauA, tauB, wmA, wmB, mA, mB, t)`` (CasADi, compiled): RK4 sub-steps of the whole
   chain under the held torques (paper Eq. 2 twice and the segment) and the step's outputs.

Only the joint controllers are replaced; the readings, terms and plant are the fused step's own
expressions, so the loop reproduces :attr:`ChainModel.step` to rounding.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from linmodel.compile import NativeCall, build_library

from ..export.parameters import ExportMismatch
from ..export.software_in_loop import CompiledController
from .chain import PARAM_LAYOUT, Y_LAYOUT, ChainModel, advance, sample_outputs, sample_symbols

__all__ = ["ChainLoop"]


@dataclass(frozen=True)
class _ControllerSide:
    """What :class:`CompiledController` checks an export against and fills it from: the robot, its
    vehicle mode, and the chain's layouts of a robot's controller parameters and readings."""

    robot: object
    vehicle: str
    parameters: object
    measurement: object


def _functions(model: ChainModel) -> tuple[ca.Function, ca.Function]:
    """``pre`` and ``post`` (module docstring) from the pieces the step was built of."""
    plant, ctrl, substeps = model.parts
    sy = sample_symbols(plant, ctrl, model.state)
    outs = []
    for role, cs, m, wr, p in (("master", sy.cA, sy.mA, sy.wrA, sy.pA), ("slave", sy.cB, sy.mB, sy.wrB, sy.pB)):
        ref, tau_ff, nxt, wm = ctrl.terms(cs, m, wr, role, p, sy.pc, sy.t)
        outs += [m, ref, tau_ff, ctrl.layout.join(symbolic=True, **nxt), wm]
    pre = ca.Function("coop_sil_pre", [sy.X, sy.t, sy.noise, sy.P], outs, {"cse": True})
    n = ctrl.robot.n
    tauA, tauB, wmA, wmB = (ca.SX.sym(k, s) for k, s in (("tauA", n), ("tauB", n), ("wmA", 3), ("wmB", 3)))
    mA, mB = ca.SX.sym("mA", ctrl.measurement.size), ca.SX.sym("mB", ctrl.measurement.size)
    sy_m = dataclasses.replace(sy, mA=mA, mB=mB)   # the readings as given: the same outputs
    x_next = advance(plant, sy.x, tauA, tauB, model.dt, substeps)
    post = ca.Function("coop_sil_post", [sy.X, tauA, tauB, wmA, wmB, mA, mB, sy.t],
                       [x_next, sample_outputs(sy_m, tauA, tauB, wmA, wmB)], {"cse": True})
    return pre, post


class ChainLoop:
    """The chain stepped sample by sample with a compiled export (or another joint controller:
    :meth:`use`) as each robot's joint controller.

    ``controllers``: the master's and the slave's :class:`CompiledController` (two instances of the
    same export: each holds its own state), or joint controllers of :meth:`use`'s interface. :class:`ExportMismatch` when the export was not made
    for this robot on a free vehicle, for this controller state layout or for the run's baked
    values (checked by :meth:`load`).
    """

    def __init__(self, model: ChainModel, controllers: tuple):
        self.model = model
        plant, ctrl, _ = model.parts
        self.side = _ControllerSide(ctrl.robot, "free", ctrl.parameters, ctrl.measurement)
        self.use(controllers)
        pre, post = _functions(model)
        z = np.zeros
        nm, nc, n = ctrl.measurement.size, ctrl.layout.size, ctrl.robot.n
        self.X, self.t, self.noise, self.P = z(model.state.size), z(1), z(6), z(PARAM_LAYOUT.size)
        self.m = [z(nm), z(nm)]
        self.ref, self.ff, self.cs, self.wm = [z(n), z(n)], [z(n), z(n)], [z(nc), z(nc)], [z(3), z(3)]
        self.tau = [z(n), z(n)]
        self.x_next, self.y = z(model.plant.size), z(Y_LAYOUT.size)
        pre_out = [a for k in range(2) for a in (self.m[k], self.ref[k], self.ff[k], self.cs[k], self.wm[k])]
        lib, reason = build_library([pre, post], ("-O1",))
        if lib is None:
            raise RuntimeError(f"the chain's sensing and plant could not be compiled: {reason}")
        self._pre = NativeCall(lib, pre.name(), [self.X, self.t, self.noise, self.P], pre_out)
        self._post = NativeCall(lib, post.name(), [self.X, *self.tau, *self.wm, *self.m, self.t],
                                [self.x_next, self.y])
        sl = model.state.slices
        self._ctrl = [sl["ctrlA"], sl["ctrlB"]]
        self._joint = model.cstate.slices["joint"]

    def use(self, controllers: tuple) -> None:
        """Put ``controllers`` (master, slave) in the loop: :class:`CompiledController` s (checked
        against the chain) or other joint controllers with the same sample interface (``x``, ``m``,
        ``ref``, ``tau_ff`` in, ``step() -> status``, ``tau`` out, ``load_parameters(side, P)``, and
        optionally ``start_interval(pc)`` with the interval's parameters by :data:`PARAM_LAYOUT`
        name), reading the chain's whole measurement vector."""
        model = self.model
        midx = []
        for c in controllers:
            if isinstance(c, CompiledController):
                c.check(self.side)
                state = [(f["name"], f["size"]) for f in c.meta["state"]]
                if state != list(model.joint.parts):
                    raise ExportMismatch(f"{c.folder}: the export's controller state {state} is not the "
                                         f"chain's {list(model.joint.parts)}; export again for this robot")
                midx.append(c.measurement_index(self.side))
            else:
                midx.append(slice(None))
        self.controllers, self._midx = tuple(controllers), midx

    def load(self, P_robot: np.ndarray) -> None:
        """Both controllers' parameter structs from a robot's controller parameters (by name)."""
        for c in self.controllers:
            c.load_parameters(self.side, P_robot)

    def run(self, X: np.ndarray, tk: np.ndarray, noise: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``len(tk)`` samples from ``X`` (arguments as ``ChainModel.mapaccum``'s, ``noise`` (6, N)):
        ``(X at the end, Y (outputs, N))``."""
        self.X[:], self.P[:] = X, P
        pc = PARAM_LAYOUT.split(P)
        for c in self.controllers:
            if hasattr(c, "start_interval"):
                c.start_interval(pc)
        Y = np.empty((Y_LAYOUT.size, tk.size))
        for k, t in enumerate(tk):
            self.t[0], self.noise[:] = t, noise[:, k]
            self._pre()
            for i, c in enumerate(self.controllers):
                c.x[:] = self.X[self._ctrl[i]][self._joint]
                c.m[:], c.ref[:], c.tau_ff[:] = self.m[i][self._midx[i]], self.ref[i], self.ff[i]
                status = c.step()
                if status != 0:
                    raise RuntimeError(f"the joint controller returned status {status} at t = {t:.6g} s")
                self.tau[i][:] = c.tau
                self.cs[i][self._joint] = c.x
            self._post()
            Y[:, k] = self.y
            self.X[self.model.state.slices["plant"]] = self.x_next
            for i in range(2):
                self.X[self._ctrl[i]] = self.cs[i]
        return self.X.copy(), Y
