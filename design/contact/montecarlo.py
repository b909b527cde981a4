"""Fig. 11 by seeded Monte Carlo: contact-location error against F/T-sensor noise.

Each trial draws a single-point contact state (1, 2 or 3 with equal probability),
a configuration realising it (:func:`design.contact.configure_state`: which edge,
corner or face, the tilt and where along the face), contact forces inside the
friction cone (normal force uniform in ``force_range``, friction ratio uniform in
``(-0.95 mu, 0.95 mu)``), an error of the believed pose (Gaussian, ``pose_sigma``)
and sensor noise (force ``sigma`` N per axis, moment ``sigma * moment_length``
N m); :func:`design.contact.estimate_contact` then estimates state and point.
The location error is measured in the object frame (the sensor's), so it is
zero at zero noise for a correctly identified state, whatever the pose error; a
state-3 estimate is the corner; a trial misread as a two-point state counts the
distance to the nearest admissible location (:func:`location_error`).  Side
contacts are drawn with tilts of at least 0.05 rad: nearer alignment, a mouth
edge on the side and the side flush on the wall give the same wrench family and
only the pose can tell them apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .detection import detect_contacts
from .errors import ContactError
from .estimator import ContactEstimate, estimate_contact
from .geometry import InsertionGeometry, Pose
from .states import ContactState, configure_state
from .wrench import Contact, NoiseModel, forward_wrench

__all__ = ["LocationStudy", "location_error_study", "location_error", "draw_single_contact", "DEFAULT_NOISE_LEVELS"]

DEFAULT_NOISE_LEVELS = (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)

_VARIANTS = {
    ContactState.EDGE_ON_END: [("MR", (-0.15, 0.15), (0.1, 0.9)), ("ML", (-0.15, 0.15), (0.1, 0.9))],
    ContactState.EDGE_ON_SIDE: [("MR", (-0.2, -0.05), (0.15, 0.85)), ("ML", (0.05, 0.2), (0.15, 0.85))],
    ContactState.CORNER_ON_SITE: [("BL@top_left", (-0.1, 0.1), (0.9, 0.99)), ("BR@top_right", (-0.1, 0.1), (0.01, 0.1)),
                                  ("BL@left_wall", (-0.2, -0.05), (0.1, 0.9)),
                                  ("BR@right_wall", (0.05, 0.2), (0.1, 0.9))],
}


@dataclass(frozen=True)
class LocationStudy:
    """Result of :func:`location_error_study` (the Fig. 11 analogue)."""

    noise_n: list[float]
    rms_error_m: list[float]
    trials_per_level: int
    state_accuracy: list[float]
    moment_length_m: float
    pose_sigma: tuple[float, float, float]
    rms_by_state_m: dict[str, list[float]] = field(default_factory=dict)
    accuracy_by_state: dict[str, list[float]] = field(default_factory=dict)
    median_confidence: list[float] = field(default_factory=list)
    seed: int = 0


def draw_single_contact(geom: InsertionGeometry, rng: np.random.Generator,
                        force_range: tuple[float, float] = (5.0, 20.0)
                        ) -> tuple[ContactState, Pose, Contact, np.ndarray]:
    """One random single-point contact: ``(state, pose, contact, wrench)``."""
    states = list(_VARIANTS)
    for _ in range(100):
        st = states[rng.integers(len(states))]
        var, tilt_r, par_r = _VARIANTS[st][rng.integers(len(_VARIANTS[st]))]
        try:
            pose = configure_state(st, geom, variant=var, tilt=float(rng.uniform(*tilt_r)),
                                   param=float(rng.uniform(*par_r)))
        except ContactError:
            continue
        (pair,) = detect_contacts(pose, geom, tol=1e-9)
        fn = float(rng.uniform(*force_range))
        c = pair.with_forces(fn, fn * geom.mu * float(rng.uniform(-0.95, 0.95)))
        return st, pose, c, forward_wrench([c], geom.obj)
    raise ContactError("could not draw a realisable single contact in this geometry")  # pragma: no cover


def location_error(est: ContactEstimate, true_point: np.ndarray) -> float:
    """Distance (m, object frame) from ``true_point`` to the estimate's location: its
    point (single-point states), else the nearest point of its admissible segments
    (two-point states), else (no contact) the distance to the sensor-frame origin's
    end-face centre, i.e. a miss counts as the point's distance from the end centre."""
    if est.point is not None:
        return float(np.linalg.norm(est.point - true_point))
    if est.admissible:
        best = math.inf
        for a, b in est.admissible:
            d = b - a
            L2 = float(d @ d)
            t = 0.0 if L2 == 0 else min(max(float((true_point - a) @ d) / L2, 0.0), 1.0)
            best = min(best, float(np.linalg.norm(a + t * d - true_point)))
        return best
    if est.contacts:
        return min(float(np.linalg.norm(p - true_point)) for p, _ in est.contacts)
    return float(np.linalg.norm(true_point))


def location_error_study(geom: InsertionGeometry, noise_levels: Sequence[float] = DEFAULT_NOISE_LEVELS, *,
                         trials: int = 1000, seed: int = 11, moment_length: float = 0.1,
                         pose_sigma: tuple[float, float, float] = (1e-3, 1e-3, math.radians(0.5)),
                         force_range: tuple[float, float] = (5.0, 20.0)) -> LocationStudy:
    """RMS contact-location error and state accuracy per force-noise level (Fig. 11).

    The same drawn contacts (seeded ``numpy.random.Generator``) are reused at every
    noise level, so the curve's shape is not sampling noise between levels.
    """
    if trials < 1:
        raise ContactError(f"trials must be >= 1 (got {trials})")
    rng = np.random.default_rng(seed)
    draws = [draw_single_contact(geom, rng, force_range) for _ in range(trials)]
    pose_err = rng.normal(0.0, 1.0, (trials, 3)) * np.asarray(pose_sigma)
    unit_noise = rng.normal(0.0, 1.0, (trials, 3))
    rms, acc, conf = [], [], []
    names = [s.name for s in _VARIANTS]
    by_rms = {n: [] for n in names}
    by_acc = {n: [] for n in names}
    for sigma in noise_levels:
        nm = NoiseModel(float(sigma), moment_length)
        scale = np.array([sigma, sigma, sigma * moment_length])
        err2, ok, cf = [], [], []
        per = {n: ([], []) for n in names}
        for k, (st, pose, c, w) in enumerate(draws):
            est = estimate_contact(w + unit_noise[k] * scale, pose.moved(pose_err[k]), geom, noise=nm,
                                   pose_sigma=pose_sigma)
            e2 = location_error(est, c.point) ** 2
            err2.append(e2)
            ok.append(est.state == st)
            cf.append(est.confidence)
            per[st.name][0].append(e2)
            per[st.name][1].append(est.state == st)
        rms.append(float(math.sqrt(np.mean(err2))))
        acc.append(float(np.mean(ok)))
        conf.append(float(np.median(cf)))
        for n in names:
            e, o = per[n]
            by_rms[n].append(float(math.sqrt(np.mean(e))) if e else float("nan"))
            by_acc[n].append(float(np.mean(o)) if o else float("nan"))
    return LocationStudy([float(s) for s in noise_levels], rms, trials, acc, moment_length,
                         tuple(float(x) for x in pose_sigma), by_rms, by_acc, conf, seed)
