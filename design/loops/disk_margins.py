"""Disk margins of a multi-channel loop: loop at a time and all channels at once (mu bounds).

A loop ``L`` (square, ``n`` channels, negative feedback: the loop closes as ``u = -L u``) is
broken at a named point, e.g. the plant's torque input. Each channel's signal is multiplied
by an uncertain factor (Seiler, Packard and Gahinet, "An introduction to disk margins", 2020)

.. math:: f_i = \\frac{1 + \\tfrac{1 - \\sigma}{2} \\delta_i}{1 - \\tfrac{1 + \\sigma}{2} \\delta_i},
          \\qquad |\\delta_i| < \\alpha,

a disk of simultaneous gain and phase variations; ``sigma`` (the skew) chooses the disk
(0: balanced, gain up and down by the same factor; 1: gain increase only; -1: decrease only).
With ``S = (I + L)^{-1}`` and ``M = S + (sigma - 1)/2 I``, ``det(I + L F) = 0`` exactly when
``det(I - M Delta) = 0`` (``F = diag f_i``, ``Delta = diag delta_i``), so the largest ``alpha``
keeping the nominally stable closed loop stable is

- one channel at a time (the others closed): ``1 / max_w |M_ii(jw)|`` (``S_ii`` is the
  sensitivity of channel ``i``'s SISO loop with the others closed);
- all channels at once: ``1 / max_w mu(M(jw))``, ``mu`` the structured singular value for
  diagonal complex ``Delta``. :func:`mu_bounds` gives an upper bound (D-scaling: Osborne's
  balancing, then ``min_D sigma_max(D M D^-1)`` by Nelder-Mead, convex in ``log D``) and a
  lower bound (a destabilising ``Delta = Q / lambda``: ``Q`` unitary diagonal maximising the
  spectral radius of ``M Q``, started from the D-scaled singular vectors). For three channels
  or fewer the upper bound equals ``mu`` (Doyle, 1982), and the two bounds meet.

Disk-based margins from ``alpha``: the gain may change by any factor in ``[g_min, g_max]``
together with a phase change up to ``phase_margin_deg`` (:func:`disk_gain_phase`).

Continuous (``dt`` None; ``s = j w``) or sampled (``dt`` the sample time [s]; ``z = e^{j w dt}``,
``w`` up to Nyquist ``pi / dt``). The peak is found on a log grid of frequencies and refined by
``scipy.optimize.minimize_scalar`` (bounded) around the grid's largest local maxima.

``control.disk_margins`` (python-control 0.10.2) evaluates ``1/|M|`` (SISO) or slycot's
upper bound of ``mu`` (MIMO, needs slycot) on a grid given by the caller; this module adds
the lower bound, the refined peak frequency, the worst-case perturbation, and needs no slycot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import control as ct
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from linmodel.linearise import joint_names, torque_names

from .closed_loop import Blocks, _torque_sum
from .mu import mu_bounds, mu_upper, mu_upper_osborne

__all__ = ["BrokenLoop", "DiskMargin", "broken_loop_of", "sensitivity_response",
           "disk_gain_phase", "loop_at_a_time_disk_margins", "multiloop_disk_margin",
           "perturbation_realisation", "perturbed_closed_loop_poles", "disk_margin_summary",
           "joint_loops_broken"]


@dataclass(frozen=True)
class BrokenLoop:
    """A square loop ``L`` broken at ``broken_at`` (negative feedback, ``u = -L u`` closes it).

    ``dt`` None: continuous time; otherwise the sample time [s]. ``channels`` names the
    signals at the break (e.g. ``tau1..n``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None
    channels: tuple[str, ...]
    broken_at: str

    @property
    def n(self) -> int:
        return self.B.shape[1]

    @property
    def kind(self) -> str:
        return "continuous" if self.dt is None else "sampled"

    def closed_loop_A(self) -> np.ndarray:
        """``A - B (I + D)^-1 C``: the nominal closed loop (the poles of ``S``)."""
        return self.A - self.B @ np.linalg.solve(np.eye(self.n) + self.D, self.C)

    def stable(self) -> bool:
        ev = np.linalg.eigvals(self.closed_loop_A()) if self.A.size else np.zeros(0)
        return bool(np.all(ev.real < 0) if self.dt is None else np.all(np.abs(ev) < 1))


def broken_loop_of(L: ct.StateSpace | Sequence[np.ndarray], dt: float | None = None,
                   channels: Sequence[str] | None = None, broken_at: str = "") -> BrokenLoop:
    """A :class:`BrokenLoop` from a ``control.StateSpace`` (its ``dt``: 0 continuous) or
    ``(A, B, C, D)`` with ``dt`` (None or 0: continuous)."""
    if isinstance(L, ct.StateSpace):
        A, B, C, D = L.A, L.B, L.C, L.D
        dt = None if not L.dt else float(L.dt)      # python-control: dt 0 continuous, True unspecified
        channels = channels or tuple(L.input_labels)
    else:
        A, B, C, D = L
        dt = None if not dt else float(dt)
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
    if D.shape[0] != D.shape[1]:
        raise ValueError(f"the loop must be square (got {D.shape[0]} outputs, {D.shape[1]} inputs)")
    n = D.shape[1]
    names = tuple(channels) if channels is not None else tuple(f"u{i + 1}" for i in range(n))
    if len(names) != n:
        raise ValueError(f"channels must name {n} signals (got {len(names)})")
    return BrokenLoop(A, B, C, D, dt, names, broken_at)


def _points(loop: BrokenLoop, w: np.ndarray) -> np.ndarray:
    """``s = j w`` or ``z = exp(j w dt)``."""
    return 1j * w if loop.dt is None else np.exp(1j * w * loop.dt)


def sensitivity_response(loop: BrokenLoop, w_rad_s: np.ndarray | float) -> np.ndarray:
    """``S = (I + L)^-1`` at frequencies [rad/s], shape (freqs, n, n), from the closed-loop
    realisation (finite where ``L`` has poles on the boundary, e.g. integrators)."""
    w = np.atleast_1d(np.asarray(w_rad_s, float))
    n = loop.n
    E = np.linalg.inv(np.eye(n) + loop.D)
    As, Bs, Cs = loop.closed_loop_A(), loop.B @ E, -E @ loop.C
    if As.size == 0:
        return np.broadcast_to(E, (w.size, n, n)).astype(complex)
    out = np.broadcast_to(E, (w.size, n, n)).astype(complex)   # w = inf (continuous): S = (I + D)^-1
    fin = np.isfinite(w)
    p = _points(loop, w[fin])
    X = np.linalg.solve(p[:, None, None] * np.eye(As.shape[0]) - As, np.broadcast_to(Bs, (p.size,) + Bs.shape))
    out[fin] = Cs @ X + E
    return out


def disk_gain_phase(alpha: float, sigma: float = 0.0) -> tuple[float, float, float]:
    """Disk-based margins of a disk of size ``alpha`` and skew ``sigma`` (``|sigma| <= 1``):
    ``(g_min, g_max, phase_deg)``. Any gain factor in ``[g_min, g_max]`` (ratio; ``g_max`` inf
    when the disk holds infinity) alone, or any phase change within ``+-phase_deg`` alone, keeps
    the loop stable. Gains: ``control.disk_margins``' formulas. Phase: ``e^{j phi}`` is in the
    disk while ``|e^{j phi} - 1| < alpha |a + b e^{j phi}|`` (``a, b = (1 -+ sigma)/2``), i.e.
    ``cos phi > (2 - alpha^2 (a^2 + b^2)) / (2 + 2 alpha^2 a b)`` (balanced: ``2 atan(alpha/2)``;
    python-control returns 90 deg whenever ``g_max`` is infinite instead)."""
    if not -1 <= sigma <= 1:
        raise ValueError(f"sigma must be in [-1, 1] (got {sigma})")
    a, b = 0.5 * (1 - sigma), 0.5 * (1 + sigma)
    gmin = max((1 - alpha * a) / (1 + alpha * b), 0.0)
    gmax = math.inf if alpha * b >= 1 else (1 + alpha * a) / (1 - alpha * b)
    if math.isinf(alpha):
        return 0.0, math.inf, 180.0
    c = (2 - alpha**2 * (a * a + b * b)) / (2 + 2 * alpha**2 * a * b)
    pm = 180.0 if c <= -1 else (0.0 if c >= 1 else math.degrees(math.acos(c)))
    return gmin, gmax, pm


@dataclass(frozen=True)
class DiskMargin:
    """A disk margin and where it is attained.

    ``alpha`` is the certified margin ``1 / mu_upper`` (SISO: exact), ``alpha_upper`` =
    ``1 / mu_lower``, the size of :attr:`delta`, a perturbation that destabilises
    (``alpha <= true margin <= alpha_upper``). ``frequency_rad_s``: where the peak of ``mu``
    is (``inf``: approached as w grows, continuous; JSON ``null``); ``delta`` and ``factor``
    (``f_i``, the complex gain per channel at that frequency).
    """

    channels: tuple[str, ...]
    alpha: float
    alpha_upper: float
    mu_lower: float
    mu_upper: float
    frequency_rad_s: float
    sigma: float
    delta: np.ndarray
    factor: np.ndarray
    kind: str
    broken_at: str

    @property
    def gain_margin(self) -> tuple[float, float]:
        """Disk-based gain margin ``(g_min, g_max)`` [ratio]."""
        return disk_gain_phase(self.alpha, self.sigma)[:2]

    @property
    def phase_margin_deg(self) -> float:
        return disk_gain_phase(self.alpha, self.sigma)[2]

    def to_dict(self) -> dict[str, Any]:
        gmin, gmax = self.gain_margin
        db = (lambda g: None if g <= 0 or math.isinf(g) else 20 * math.log10(g))
        return {"channels": list(self.channels), "disk_margin": _num(self.alpha),
                "disk_margin_upper": _num(self.alpha_upper), "mu_lower": self.mu_lower,
                "mu_upper": self.mu_upper, "frequency_hz": _num(self.frequency_rad_s / (2 * math.pi)),
                "gain_margin_min": gmin, "gain_margin_max": _num(gmax),
                "gain_margin_min_db": db(gmin), "gain_margin_max_db": db(gmax),
                "phase_margin_deg": self.phase_margin_deg, "sigma": self.sigma,
                "perturbation_re": self.factor.real.tolist(), "perturbation_im": self.factor.imag.tolist()}


def _num(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def _factor(delta: np.ndarray, sigma: float) -> np.ndarray:
    return (1 + 0.5 * (1 - sigma) * delta) / (1 - 0.5 * (1 + sigma) * delta)


def _grid(loop: BrokenLoop, points: int) -> np.ndarray:
    """Frequencies [rad/s]: 0, a log grid spanning the closed loop's poles by 1e3 each side, and
    Nyquist (sampled) or infinity (continuous: the limit of a peak that is never reached)."""
    ev = np.linalg.eigvals(loop.closed_loop_A()) if loop.A.size else np.zeros(0)
    if loop.dt is not None:
        ev = np.log(ev[np.abs(ev) > 0].astype(complex)) / loop.dt
    mags = np.abs(ev[np.abs(ev) > 1e-12])
    lo = (mags.min() if mags.size else 1.0) * 1e-3
    hi = (mags.max() if mags.size else 1.0) * 1e3
    if loop.dt is not None:
        hi = math.pi / loop.dt
        lo = min(lo, hi * 1e-6)
        return np.concatenate([[0.0], np.geomspace(lo, hi, points)])
    return np.concatenate([[0.0], np.geomspace(lo, hi, points), [math.inf]])


def _peak_search(loop: BrokenLoop, coarse, fine, points: int, peaks: int) -> tuple[float, float]:
    """``(w, fine(w))`` at the largest value: ``coarse`` (of the grid array, ``>= fine``) on a
    log grid ranks the local maxima; around each of the ``peaks`` largest, and any further one
    whose coarse value exceeds the best fine value so far, ``fine`` is maximised by bounded
    ``minimize_scalar`` in ``log w`` between the neighbouring grid points."""
    w = _grid(loop, points)
    v = np.asarray(coarse(w))
    local = [k for k in range(len(w)) if (k == 0 or v[k] >= v[k - 1]) and (k == len(w) - 1 or v[k] >= v[k + 1])]
    best_w, best_v = -1.0, -math.inf
    for rank, k in enumerate(sorted(local, key=lambda k: -v[k])):
        if rank >= peaks and v[k] <= best_v:
            break
        val = fine(w[k])
        if val > best_v:
            best_w, best_v = float(w[k]), float(val)
        a, b = w[max(k - 1, 1)], w[min(k + 1, len(w) - 1)]
        b = b if math.isfinite(b) else w[k - 1]
        if k == 0 or b <= a:
            continue
        r = minimize_scalar(lambda u: -fine(math.exp(u)), bounds=(math.log(a), math.log(b)),
                            method="bounded", options={"xatol": 1e-8})
        if -r.fun > best_v:
            best_w, best_v = float(math.exp(r.x)), float(-r.fun)
    return best_w, best_v


def _check_stable(loop: BrokenLoop) -> None:
    if not loop.stable():
        raise ValueError(f"the nominal closed loop ({loop.kind}, broken at {loop.broken_at or 'the given point'}) "
                         "is unstable: disk margins are defined for a stable nominal loop")


def loop_at_a_time_disk_margins(loop: BrokenLoop, sigma: float = 0.0, points: int = 400,
                                peaks: int = 4) -> list[DiskMargin]:
    """One :class:`DiskMargin` per channel, the other channels closed: ``1 / max_w |M_ii|``."""
    _check_stable(loop)
    out = []
    shift = 0.5 * (sigma - 1)
    for i in range(loop.n):
        def value(x, i=i):
            return np.abs(sensitivity_response(loop, x)[:, i, i] + shift)
        w, m = _peak_search(loop, value, lambda x: float(value(x)[0]), points, peaks)
        mii = sensitivity_response(loop, w)[0, i, i] + shift
        delta = np.zeros(loop.n, complex)
        delta[i] = 1 / mii if m > 0 else 0.0
        alpha = 1 / m if m > 0 else math.inf
        out.append(DiskMargin((loop.channels[i],), alpha, alpha, m, m, w, sigma, delta,
                              _factor(delta, sigma), loop.kind, loop.broken_at))
    return out


def multiloop_disk_margin(loop: BrokenLoop, sigma: float = 0.0, points: int = 300,
                          peaks: int = 4) -> DiskMargin:
    """All channels at once: ``alpha = 1 / max_w mu_upper(M(jw))``, the peak refined, with the
    lower bound and its destabilising perturbation at the peak frequency."""
    _check_stable(loop)
    I = np.eye(loop.n)
    shift = 0.5 * (sigma - 1)

    def M(x: float) -> np.ndarray:
        return sensitivity_response(loop, x)[0] + shift * I

    def coarse(w: np.ndarray) -> np.ndarray:      # Osborne's scaling alone locates the peaks
        return mu_upper_osborne(sensitivity_response(loop, w) + shift * I)

    last = {"d": None}                              # warm start along the frequency search

    def fine(x: float) -> float:
        val, last["d"] = mu_upper(M(x), d0=last["d"], polish=False)   # mu_bounds polishes at the peak
        return val

    w, _ = _peak_search(loop, coarse, fine, points, peaks)
    lo, up, delta = mu_bounds(M(w))
    return DiskMargin(loop.channels, 1 / up if up > 0 else math.inf, 1 / lo if lo > 0 else math.inf,
                      lo, up, w, sigma, delta, _factor(delta, sigma), loop.kind, loop.broken_at)


def perturbation_realisation(factor: np.ndarray, w_rad_s: float, dt: float | None = None) -> ct.StateSpace:
    """A real, stable, diagonal LTI system equal to ``diag(factor)`` at ``w_rad_s``: per channel
    ``|f_i|`` times a first-order all-pass (``(b - s)/(b + s)``, or ``(1 - c z)/(z - c)``
    sampled) or a sign, matching the phase of ``f_i``."""
    blocks = []
    for f in np.asarray(factor, complex):
        g, ph = abs(f), float(np.angle(f))
        if w_rad_s == 0 or math.isinf(w_rad_s) or abs(ph) < 1e-12 or abs(ph) > math.pi - 1e-12:
            blocks.append(ct.ss([], [], [], [[g if abs(ph) < 0.5 * math.pi else -g]], dt or 0))
            continue
        sign = 1.0
        if ph > 0:                          # an all-pass lags by (0, pi): flip the sign for a lead
            sign, ph = -1.0, ph - math.pi
        if dt is None:                      # g (b - s)/(b + s) = g (-1 + 2 b / (s + b))
            b = w_rad_s / math.tan(-ph / 2)
            blocks.append(ct.ss([[-b]], [[1.0]], [[2 * b * g * sign]], [[-g * sign]]))
        else:                               # g (1 - c z)/(z - c) = g (-c + (1 - c^2)/(z - c))
            z = complex(math.cos(w_rad_s * dt), math.sin(w_rad_s * dt))
            c = brentq(lambda c: np.angle((1 - c * z) / (z - c)) - ph, -1 + 1e-12, 1 - 1e-12, xtol=1e-15)
            blocks.append(ct.ss([[c]], [[1.0]], [[g * sign * (1 - c * c)]], [[-c * g * sign]], dt))
    return ct.append(*blocks) if len(blocks) > 1 else blocks[0]


def perturbed_closed_loop_poles(loop: BrokenLoop, perturbation: ct.StateSpace | np.ndarray) -> np.ndarray:
    """Poles of the loop closed through ``perturbation`` (``u = -F L u``): an LTI system
    (:func:`perturbation_realisation`) or complex constant gains per channel."""
    A, B, C, D = loop.A, loop.B, loop.C, loop.D
    if isinstance(perturbation, ct.StateSpace):
        F = perturbation
        Af, Bf, Cf, Df = (np.asarray(m, float) for m in (F.A, F.B, F.C, F.D))
    else:
        Df = np.diag(np.asarray(perturbation, complex))
        Af, Bf, Cf = np.zeros((0, 0)), np.zeros((0, loop.n)), np.zeros((loop.n, 0))
    # series F(L): states [x, xf]; y = C x + D u; u = -(Cf xf + Df y)
    nx, nf = A.shape[0], Af.shape[0]
    E = np.linalg.inv(np.eye(loop.n) + Df @ D)
    Ku = -E @ np.hstack([Df @ C, Cf])                                   # u = Ku [x; xf]
    Acl = np.block([[A, np.zeros((nx, nf))], [Bf @ C, Af]]).astype(complex)
    Acl = Acl + np.vstack([B, Bf @ D]) @ Ku
    return np.linalg.eigvals(Acl)


def disk_margin_summary(loop: BrokenLoop, sigma: float = 0.0) -> dict[str, Any]:
    """``{"loop", "broken_at", "sigma", "stable", "loop_at_a_time": [...], "multi_loop": {...}}``
    (JSON-ready; frequencies in Hz, gains as ratios and dB, phases in degrees)."""
    doc: dict[str, Any] = {"loop": loop.kind, "broken_at": loop.broken_at, "sigma": sigma,
                           "sample_time_s": loop.dt, "stable": loop.stable()}
    if not doc["stable"]:
        return {**doc, "loop_at_a_time": [], "multi_loop": None}
    doc["loop_at_a_time"] = [m.to_dict() for m in loop_at_a_time_disk_margins(loop, sigma)]
    doc["multi_loop"] = multiloop_disk_margin(loop, sigma).to_dict()
    return doc


def joint_loops_broken(blocks: Blocks, at: str = "input") -> BrokenLoop:
    """The continuous multi-joint loop of ``blocks`` broken at every joint at once.

    ``at="input"``: at the plant's torque input ``tau1..n``, ``L = K P`` (the controller,
    gravity compensation included, on the far side of the break: the same break as
    :func:`design.loops.closed_loop.joint_loop`, all joints at once); ``at="output"``: at the
    measured joint angles ``theta1..n``, ``L = P K``. Vehicle motion is zero, so the sensors and
    the DDC (a feed-forward of the vehicle motion, outside the loop) do not enter.
    """
    n = blocks.n
    taus, thetas = torque_names(n), joint_names(n)
    plant, ctrl = blocks.plant.copy(), blocks.controller.copy()
    summ = _torque_sum(n, False)
    if at == "input":
        names = taus
        plant.update_names(inputs=[f"{s}_in" if s in taus else s for s in plant.input_labels])
        summ.update_names(outputs=[f"{s}_out" for s in summ.output_labels])
    elif at == "output":
        names = thetas
        ctrl.update_names(inputs=[f"{s}_in" if s in thetas else s for s in ctrl.input_labels])
        plant.update_names(outputs=[f"{s}_out" if s in thetas else s for s in plant.output_labels])
    else:
        raise ValueError(f"at must be 'input' or 'output' (got {at!r})")
    sys = ct.interconnect([plant, ctrl, summ], inplist=[f"{s}_in" for s in names],
                          outlist=[f"{s}_out" for s in names], check_unused=False)
    where = ("plant input (joint torques " if at == "input" else "plant output (joint angles ") + ", ".join(names) + ")"
    return broken_loop_of((sys.A, sys.B, -sys.C, -sys.D), None, names, where)
