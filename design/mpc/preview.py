r"""Base-motion preview: the measured vehicle motion predicted over the MPC's horizon.

Two predictors of a vector signal ``y_k`` (the measured vehicle accelerations, one sample ``T``
apart), each ``update(y) -> (N, channels)`` the prediction of ``y_{k + lead + j}``, ``j = 0 .. N-1``:

- :class:`HoldPredictor`: the last sample held (constant acceleration);
- :class:`HarmonicPredictor`: per channel, a bias plus one oscillator whose frequency is fitted
  online. A sampled sinusoid with a bias satisfies ``y_{k+1} - 2 y_k + y_{k-1} = -theta (y_k - m)``,
  ``theta = 2 - 2 cos(w T)``; recursive least squares with forgetting ``lam`` estimates ``theta`` and
  ``theta m`` from that regression (``theta`` held within the band ``f_min .. f_max``); a Kalman
  filter on the oscillator state ``s = [m, c, d]`` (``y = m + c``, ``(c, d)`` rotated by ``w T`` a
  sample) at the fitted frequency estimates bias, amplitude and phase, and the prediction rotates
  the estimate forward. On a pure sinusoid both estimates converge to the exact values, so the
  prediction error decays to zero after the settling time (a few periods).

Both keep a record of their prediction error: every prediction is compared with the samples as
they arrive (:meth:`relative_error`: rms of the error over all predicted steps, relative to the rms
of the signal itself, since ``reset_error``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["HoldPredictor", "HarmonicPredictor", "predictor"]


class _ErrorRecord:
    """Predictions made ``i`` samples ago, compared with each sample as it arrives."""

    def __init__(self, N: int, channels: int):
        # a ring of the last N predictions [slot, step ahead, channel]: the one made i samples ago
        # in slot (newest + i) mod N (no copy of the whole history a sample)
        self._hist = np.full((N, N, channels), np.nan)
        self._newest = 0
        self._compared: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.reset_error()

    def reset_error(self) -> None:
        self._sq_err, self._sq_sig, self._count = 0.0, 0.0, 0

    def _ages(self, lead: int) -> tuple[np.ndarray, np.ndarray]:
        """The ages i of the predictions compared with this sample, and the step ahead
        ``j = i - lead`` each made for it (in order of age)."""
        if lead not in self._compared:
            N = self._hist.shape[0]
            ages = np.arange(1, N)
            ahead = ages - lead
            ok = (ahead >= 0) & (ahead < N)
            self._compared[lead] = (ages[ok], ahead[ok])
        return self._compared[lead]

    def _store(self, slot: int, pred: np.ndarray) -> None:
        self._hist[slot] = pred

    def _past(self, slots: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        """(ages, channels): the step ``ahead`` of the prediction kept in each slot."""
        return self._hist[slots, ahead]

    def _record(self, y: np.ndarray, pred: np.ndarray, lead: int) -> None:
        N = self._hist.shape[0]
        self._newest = (self._newest - 1) % N        # the oldest slot takes the new prediction
        self._store(self._newest, pred)
        ages, ahead = self._ages(lead)
        past = self._past((self._newest + ages) % N, ahead)
        good = np.all(np.isfinite(past), axis=1)
        if good.any() and np.all(np.isfinite(y)):
            e = past[good] - y
            self._sq_err += float(np.sum(e ** 2))
            self._sq_sig += float(np.sum(y ** 2)) * int(good.sum())
            self._count += int(good.sum())

    def relative_error(self) -> float:
        """rms prediction error / rms signal over the compared predictions (nan before any)."""
        return math.sqrt(self._sq_err / self._sq_sig) if self._sq_sig > 0 else float("nan")


class HoldPredictor(_ErrorRecord):
    """The last finite sample held over the horizon (constant acceleration)."""

    name = "hold"

    def __init__(self, N: int, channels: int, lead: int = 0):
        super().__init__(N, channels)
        self.N, self.lead = N, lead
        self._last = np.zeros(channels)
        self._held = np.full((N, channels), np.nan)   # a prediction is its held value at every step

    def _store(self, slot: int, pred: np.ndarray) -> None:
        self._held[slot] = pred[0]

    def _past(self, slots: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        return self._held[slots]

    def update(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        self._last = np.where(np.isfinite(y), y, self._last)
        pred = np.repeat(self._last[None, :], self.N, axis=0)
        self._record(y, pred, self.lead)
        return pred


class HarmonicPredictor(_ErrorRecord):
    """Bias plus one oscillator per channel at a frequency fitted online (module docstring).

    ``T`` the sample period [s]; ``f_min``, ``f_max`` [Hz] the band of the fitted frequency;
    ``lam`` the least squares' forgetting factor; ``q``, ``r`` the Kalman filter's process and
    measurement variances relative to the signal's (a tuning of its bandwidth)."""

    name = "harmonic"

    def __init__(self, N: int, channels: int, T: float, lead: int = 0, f_min: float = 0.02,
                 f_max: float | None = None, lam: float = 0.999, q: float = 1e-6, r: float = 1e-2):
        super().__init__(N, channels)
        self.N, self.T, self.lead, self.lam, self.q, self.r = N, T, lead, lam, q, r
        f_max = 0.25 / T if f_max is None else f_max
        self._theta_lim = tuple(2 - 2 * math.cos(2 * math.pi * f * T) for f in (f_min, f_max))
        self.theta = np.full(channels, self._theta_lim[0])
        self._R = np.repeat(np.eye(2)[None] * 1e3, channels, axis=0)  # RLS covariance
        self._p = np.zeros((channels, 2))                                # [theta, theta m]
        self._y = np.full((2, channels), np.nan)                         # y_{k-1}, y_{k-2}
        self._s = np.zeros((channels, 3))                                # [m, c, d]
        self._S = np.repeat(np.eye(3)[None], channels, axis=0)
        self._scale = np.zeros(channels)

    @property
    def frequency_hz(self) -> np.ndarray:
        """The fitted frequency of each channel [Hz]."""
        return np.arccos(np.clip(1 - self.theta / 2, -1, 1)) / (2 * math.pi * self.T)

    def _fit(self, y: np.ndarray) -> None:
        """One RLS step on ``y_k - 2 y_{k-1} + y_{k-2} = -theta y_{k-1} + theta m``."""
        y1, y2 = self._y
        if not (np.all(np.isfinite(y1)) and np.all(np.isfinite(y2))):
            return
        for i in range(y.size):
            phi = np.array([-y1[i], 1.0])
            R = self._R[i]
            k = R @ phi / (self.lam + phi @ R @ phi)
            err = (y[i] - 2 * y1[i] + y2[i]) - phi @ self._p[i]
            self._p[i] = self._p[i] + k * err
            self._R[i] = (R - np.outer(k, phi @ R)) / self.lam
        self.theta = np.clip(self._p[:, 0], *self._theta_lim)

    def _transition(self, i: int) -> np.ndarray:
        wT = math.acos(min(max(1 - self.theta[i] / 2, -1.0), 1.0))
        c, s = math.cos(wT), math.sin(wT)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    def update(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        finite = np.all(np.isfinite(y))
        if finite:
            self._fit(y)
            self._y = np.vstack([y, self._y[0]])
            self._scale = np.maximum(self._scale * 0.9999, np.abs(y))
        pred = np.zeros((self.N, y.size))
        Hm = np.array([1.0, 1.0, 0.0])
        for i in range(y.size):
            F = self._transition(i)
            s, S = F @ self._s[i], F @ self._S[i] @ F.T
            v = max(self._scale[i], 1e-12) ** 2
            S = S + self.q * v * np.diag([0.01, 1.0, 1.0])
            if finite:
                k = S @ Hm / (Hm @ S @ Hm + self.r * v)
                s = s + k * (y[i] - Hm @ s)
                S = S - np.outer(k, Hm @ S)
            self._s[i], self._S[i] = s, S
            st = s
            for _ in range(self.lead):
                st = F @ st
            for j in range(self.N):
                pred[j, i] = st[0] + st[1]
                st = F @ st
        self._record(y, pred, self.lead)
        return pred


def predictor(kind: str, N: int, channels: int, T: float, lead: int = 0):
    """A predictor by name: ``"hold"``, ``"harmonic"`` or ``"none"`` (zero preview: a hold of
    zeros, i.e. the MPC without base-motion preview)."""
    if kind == "hold":
        return HoldPredictor(N, channels, lead)
    if kind == "harmonic":
        return HarmonicPredictor(N, channels, T, lead)
    if kind == "none":
        p = HoldPredictor(N, channels, lead)
        p.update = lambda y: np.zeros((N, channels))   # no preview
        return p
    raise ValueError(f"preview must be 'hold', 'harmonic' or 'none' (got {kind!r})")
