"""Hypothesis strategies for robots and states shared by the tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

import linmodel

pos = st.floats(0.1, 3.0)


@st.composite
def robots(draw, min_links: int = 1, max_links: int = 6) -> linmodel.Robot:
    n = draw(st.integers(min_links, max_links))
    links = [{"length": draw(st.floats(0.1, 1.5)), "mass": draw(st.floats(0.2, 8.0)),
              "inertia": draw(st.floats(0.01, 0.8)), "com": draw(st.floats(0.0, 1.0))} for _ in range(n)]
    gains = {k: [1.0] * n for k in ("kp", "kd", "ki", "kfp", "kfi")}
    data = {
        "vehicle": {"mass": draw(st.floats(2.0, 50.0)), "inertia": draw(st.floats(0.2, 5.0)),
                    "stiffness": [2e5, 2e5, 2e5], "damping": [1e3, 1e3, 1e3],
                    "mount": [draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5))]},
        "links": links,
        "payload": {"mass": draw(st.floats(0.0, 10.0))},
        "controller": gains,
    }
    return linmodel.robot_from_dict(data)


def states(nq: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, nq)
    q[:2] = rng.uniform(-0.5, 0.5, 2)
    return q, rng.uniform(-2.0, 2.0, nq)
