"""Continuous joint-loop margins for a batch of loops at once.

The same quantities as :func:`design.loops.continuous_joint_margins` (``control.stability_margins``
one loop at a time, and its choice among several crossovers), computed for a stack of SISO loops
``L(s) = C (sI - A)^-1 B + D``: each loop in modal form (``A = V diag(lambda) V^-1``) is evaluated
on a log grid of :data:`GRID_POINTS` frequencies over ``[W_MIN, W_MAX]`` rad/s; sign changes of
``|L| - 1`` (gain crossover) and ``Im L`` with ``Re L <= 0`` (phase crossover) are found by
regula falsi on the modal form and finished on the exact response ``C (jwI - A)^-1 B + D`` (linear
solves: the modal form is only as accurate as its eigenvectors), and the local minima of
``|1 + L|`` refined by golden sections (then evaluated exactly). A crossing
pair closer than one grid step is missed (a grid step is 0.4 % in frequency); a loop whose
eigenvector matrix is ill-conditioned (``cond(V) > COND_MAX``) is handed back to
``control.stability_margins`` (:func:`design.loops.continuous_joint_margins`'s own rules).
"""

from __future__ import annotations

import math
from typing import Any

import control as ct
import numpy as np

from ..loops.frequency import margin_summary

__all__ = ["batch_margins", "GRID_POINTS", "W_MIN", "W_MAX", "COND_MAX"]

GRID_POINTS = 800
W_MIN, W_MAX = 1e-3, 1e5        # rad/s
COND_MAX = 1e8
_ROOT_STEPS = 40
_GOLDEN = 45
_CHUNK = 32


class _Modal:
    """``L(jw) = sum_k r_k / (jw - lambda_k) + d`` for a stack of SISO loops."""

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray):
        lam, V = np.linalg.eig(A)
        self.lam = lam
        self.cond = np.linalg.cond(V)
        ok = self.cond < COND_MAX
        Vs = np.where(ok[:, None, None], V, np.eye(A.shape[-1]))
        left = np.linalg.solve(Vs, B.astype(complex))[..., 0]            # V^-1 B  (N, nx)
        right = (C.astype(complex) @ Vs)[:, 0, :]                         # C V     (N, nx)
        self.res = left * right
        self.d = D[:, 0, 0].astype(float)
        self.ok = ok
        self.mats = (A, B, C, D)

    def subset(self, idx: np.ndarray) -> "_Sub":
        return _Sub(self.res[idx], self.lam[idx], self.d[idx])

    def exact(self, idx: np.ndarray) -> "_Exact":
        return _Exact(*(m[idx] for m in self.mats))

    def grid(self, w: np.ndarray) -> np.ndarray:
        """L(jw) for every loop on the grid ``w``, (N, len(w))."""
        return np.einsum("nk,nwk->nw", self.res, 1.0 / (1j * w[None, :, None] - self.lam[:, None, :])) \
            + self.d[:, None]


class _Sub:
    """The loops of some crossings (one row per crossing)."""

    def __init__(self, res, lam, d):
        self.res, self.lam, self.d = res, lam, d

    def at(self, w: np.ndarray) -> np.ndarray:
        return np.sum(self.res / (1j * w[:, None] - self.lam), axis=-1) + self.d


class _Exact:
    """``L(jw) = C (jwI - A)^-1 B + D`` by linear solves: the modal form's accuracy is that of its
    eigenvectors (a few 1e-7 here), so crossings are finished on this."""

    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = A, B, C, D

    def at(self, w: np.ndarray) -> np.ndarray:
        nx = self.A.shape[-1]
        X = np.linalg.solve(1j * w[:, None, None] * np.eye(nx) - self.A, self.B.astype(complex))
        return (self.C @ X + self.D)[:, 0, 0]


def _crossing(model: "_Modal", idx, lo, hi, f) -> np.ndarray:
    """A root of ``f(L(jw))`` per bracket: on the modal form, then finished on the exact response
    inside ``root (1 -+ 1e-4)`` (or the whole bracket where that holds no sign change)."""
    r = _root(model.subset(idx), lo, hi, f)
    exact = model.exact(idx)
    tlo, thi = r * (1 - 1e-4), r * (1 + 1e-4)
    tight = (np.sign(f(exact.at(tlo))) != np.sign(f(exact.at(thi)))) & (tlo >= lo) & (thi <= hi)
    return _root(exact, np.where(tight, tlo, lo), np.where(tight, thi, hi), f)


def _root(sub, lo, hi, f) -> np.ndarray:
    """A root of ``f(L(jw))`` in each bracket ``[lo, hi]`` (Illinois regula falsi in log w)."""
    a, b = np.log(lo), np.log(hi)
    fa, fb = f(sub.at(lo)), f(sub.at(hi))
    side = np.zeros(a.shape)
    for _ in range(_ROOT_STEPS):
        c = np.where(fb != fa, b - fb * (b - a) / np.where(fb != fa, fb - fa, 1.0), 0.5 * (a + b))
        c = np.clip(c, np.minimum(a, b), np.maximum(a, b))
        fc = f(sub.at(np.exp(c)))
        same = np.sign(fc) == np.sign(fb)
        # Illinois: halve the stale end's value when the same end is kept twice.
        fa = np.where(same, np.where(side == 1, fa / 2, fa), fb)
        a = np.where(same, a, b)
        side = np.where(same, 1, -1)
        step = np.abs(c - b)
        b, fb = c, fc
        if np.all((step < 1e-13) | (fb == 0)):          # log w: 1e-13 relative in w
            break
    return np.exp(b)


def _golden(sub: _Sub, lo, hi) -> np.ndarray:
    f = lambda w: np.abs(1 + sub.at(w))
    a, b = np.log(lo), np.log(hi)
    r = (math.sqrt(5) - 1) / 2
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(np.exp(c)), f(np.exp(d))
    for _ in range(_GOLDEN):
        left = fc < fd
        b, a = np.where(left, d, b), np.where(left, a, c)
        c_new = np.where(left, b - r * (b - a), d)
        d_new = np.where(left, c, a + r * (b - a))
        # one new evaluation per step: the kept interior point is reused
        f_new = f(np.exp(np.where(left, c_new, d_new)))
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
        c, d = c_new, d_new
    return np.exp((a + b) / 2)


def _crossings(model: _Modal, L: np.ndarray, w: np.ndarray):
    """Gain crossovers, phase crossovers, stationary minima of ``|1 + L|``: (loop, w, L(jw)) each."""
    out = []
    for values, f in ((np.abs(L) - 1, lambda z: np.abs(z) - 1), (L.imag, lambda z: z.imag)):
        i, k = np.nonzero(np.diff(np.sign(values), axis=1) != 0)
        wr = _crossing(model, i, w[k], w[k + 1], f) if i.size else np.zeros(0)
        out.append((i, wr, model.exact(i).at(wr) if i.size else np.zeros(0, complex)))
    dist = np.abs(1 + L)
    inner = (dist[:, 1:-1] <= dist[:, :-2]) & (dist[:, 1:-1] < dist[:, 2:])
    i, k = np.nonzero(inner)
    ws = _golden(model.subset(i), w[k], w[k + 2]) if i.size else np.zeros(0)
    # |1 + L| is flat at its minimum: the modal minimiser, evaluated exactly, is exact to second order.
    out.append((i, ws, model.exact(i).at(ws) if i.size else np.zeros(0, complex)))
    return out


def batch_margins(loops: list[tuple[np.ndarray, ...]], names: list[str]) -> list[list[dict[str, Any]]]:
    """Margins of joint loops ``loops[j] = (A, B, C, D)`` stacked over N robots.

    Returns, per robot, the list of :func:`design.loops.continuous_joint_margins` dicts
    (one per joint ``names[j]``), same keys and rules.
    """
    N = loops[0][0].shape[0]
    out: list[list[dict[str, Any]]] = [[] for _ in range(N)]
    for start in range(0, N, _CHUNK):
        rows = slice(start, min(N, start + _CHUNK))
        for j, (A, B, C, D) in enumerate(loops):
            for r, m in enumerate(_loop_margins(A[rows], B[rows], C[rows], D[rows], names[j])):
                out[start + r].append(m)
    return out


def _split(i: np.ndarray, count: int) -> np.ndarray:
    return np.searchsorted(i, np.arange(count + 1))


def _loop_margins(A, B, C, D, name: str) -> list[dict[str, Any]]:
    model = _Modal(A, B, C, D)
    w = np.geomspace(W_MIN, W_MAX, GRID_POINTS)
    (gi, gw, g_resp), (pi, pw, p_resp), (si, _, s_resp) = _crossings(model, model.grid(w), w)
    L0 = _at_zero(model)
    unstable = np.sum(model.lam.real > 1e-9, axis=1)
    bg, bp, bs = _split(gi, len(A)), _split(pi, len(A)), _split(si, len(A))
    out = []
    for r in range(len(A)):
        if not model.ok[r]:
            out.append(_reference(A[r], B[r], C[r], D[r], name))
            continue
        w180, resp180 = pw[bp[r]:bp[r + 1]], p_resp[bp[r]:bp[r + 1]]
        wsr = s_resp[bs[r]:bs[r + 1]]
        if L0[r] is not None:         # w = 0 is a real crossing and a stationary point of |1 + L|
            w180, resp180 = np.r_[0.0, w180], np.r_[L0[r], resp180]
            wsr = np.r_[L0[r], wsr]
        out.append(_select(name, w180, resp180, gw[bg[r]:bg[r + 1]], g_resp[bg[r]:bg[r + 1]], wsr,
                           int(unstable[r])))
    return out


def _at_zero(model: _Modal) -> list:
    """L(0) where it is finite (no pole at s = 0), else None."""
    out = []
    A, B, C, D = model.mats
    for r in range(model.lam.shape[0]):
        lam = model.lam[r]
        if np.min(np.abs(lam)) < 1e-9 * max(1.0, np.max(np.abs(lam))):
            out.append(None)
        else:
            out.append(complex((D[r] - C[r] @ np.linalg.solve(A[r], B[r])).item()))
    return out


def _select(name, w180, resp180, wc, wc_resp, ws_resp, unstable) -> dict[str, Any]:
    """continuous_joint_margins' choice among the crossovers of one loop."""
    keep180 = resp180.real <= 0
    w180, resp180 = w180[keep180], resp180[keep180]
    with np.errstate(divide="ignore"):
        gm = 1.0 / np.abs(resp180)
    pm = np.remainder(np.angle(wc_resp, deg=True), 360.0) - 180.0
    sm = np.abs(ws_resp + 1.0)
    return margin_summary(name, gm, pm, sm, w180, wc, unstable)


def _reference(A, B, C, D, name) -> dict[str, Any]:
    """One loop through ``control.stability_margins`` (the ill-conditioned case)."""
    L = ct.ss(A, B, C, D)
    gm, pm, sm, wpc, wgc, _ = (np.atleast_1d(np.asarray(x, dtype=float))
                               for x in ct.stability_margins(L, returnall=True))
    resp180 = 1.0 / gm * -1.0  # only |.| and the sign matter to _select (stability_margins kept Re <= 0)
    wc_resp = np.exp(1j * np.radians(pm + 180.0))
    return _select(name, wpc, resp180.astype(complex), wgc, wc_resp, sm.astype(complex) - 1.0,
                   int(np.sum(np.linalg.eigvals(A).real > 1e-9)))
