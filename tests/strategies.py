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


def example_arm(n: int, payload: float | None = None, lengths: list[float] | None = None) -> dict:
    """The robot file a user makes from ``ddc robot --example`` for an ``n``-link arm: the paper's
    links and gains kept up to ``n``, the last one repeated beyond (nominal angle 0 for the added
    joints); ``payload`` [kg] and the link ``lengths`` [m] replaced when given. A dict for
    ``linmodel.robot_from_dict`` (``linmodel.robot_to_toml`` writes the file)."""
    import tomllib

    d = tomllib.loads(linmodel.example_toml())
    idx = [min(i, len(d["links"]) - 1) for i in range(n)]
    d["name"] = f"{n}-link arm"
    d["links"] = [dict(d["links"][i]) for i in idx]
    for key in ("kp", "kd", "ki", "kfp", "kfi"):
        d["controller"][key] = [d["controller"][key][i] for i in idx]
    d["actuators"]["torque_limit"] = [d["actuators"]["torque_limit"][i] for i in idx]
    nominal = d["nominal"]["joints"]
    d["nominal"]["joints"] = [nominal[i] if i < len(nominal) else 0.0 for i in range(n)]
    if payload is not None:
        d["payload"]["mass"] = payload
    for link, length in zip(d["links"], lengths or []):
        link["length"] = length
    return d
