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


def random_robot(seed: int) -> dict:
    """A robot file drawn at random, as a user's might be (1-6 links; every key of the example
    file; torque limits absent in about a third): a dict for ``linmodel.robot_from_dict``. The
    draws are Python's ``random.Random(seed)``, the same on every machine."""
    import random
    R = random.Random(seed)
    n = R.choice([1, 2, 3, 3, 4, 5, 6])
    links = []
    for _ in range(n):
        L, m = R.uniform(0.2, 1.2), R.uniform(0.5, 15)
        links.append({"length": L, "mass": m, "inertia": m * L * L / 12 * R.uniform(0.5, 2), "com": R.uniform(0.2, 0.8)})
    d = {"name": f"random {seed}",
         "vehicle": {"mass": R.uniform(5, 200), "inertia": R.uniform(0.5, 50),
                     "stiffness": [10 ** R.uniform(3.5, 6.5) for _ in range(3)],
                     "damping": [10 ** R.uniform(1.5, 4) for _ in range(3)], "wheels": [],
                     "mount": [R.uniform(-0.3, 0.3), R.uniform(0, 0.3)], "cg_height": R.uniform(0.1, 1.0),
                     "footprint": [-R.uniform(0.3, 1.5), R.uniform(0.3, 1.5)]},
         "links": links,
         "controller": {"kp": [R.uniform(20, 300) for _ in range(n)], "kd": [R.uniform(1, 20) for _ in range(n)],
                        "ki": [R.uniform(0, 2) for _ in range(n)], "kfp": [1.0] * n, "kfi": [0.5] * n,
                        "derivative_filter_s": R.choice([0.001, 0.002, 0.005]),
                        "sample_rate_hz": R.choice([250.0, 500.0, 1000.0, 1000.0, 2000.0])},
         "payload": {"mass": R.choice([0.0, R.uniform(0, 20)])},
         "world": {"gravity": 9.81},
         "sensors": {"ideal": R.random() < 0.2, "accel_bandwidth_hz": R.uniform(50, 400),
                     "gyro_bandwidth_hz": R.uniform(50, 400), "accel_noise_density": 1.4715e-3 * R.uniform(0.1, 10),
                     "gyro_noise_density": 1.7453e-4 * R.uniform(0.1, 10), "accel_bias": 0.0, "gyro_bias": 0.0,
                     "delay_s": R.choice([0.0, 0.001, 0.002]), "attitude_prediction": R.random() < 0.7,
                     "encoder_bits": R.choice([12, 14, 16, 18]),
                     "thv_ddot_estimator": R.choice(["tracking", "difference"]),
                     "estimator_bandwidth_hz": R.uniform(5, 40)},
         "nominal": {"joints": [R.uniform(-1.5, 1.5) for _ in range(n)]}}
    if R.random() < 0.7:
        d["actuators"] = {"torque_limit": [R.uniform(50, 1000) for _ in range(n)]}
    return d


def extreme_robot(seed: int) -> dict:
    """A robot file drawn from wider ranges than :func:`random_robot` (a 1-4 link arm of 5 cm to 3 m
    links and 0.1-100 kg, suspension 300 N/m to 1e8 N/m, 100 Hz to 5 kHz, encoders of 8-24 bits,
    the Moon's and Mars's gravity): a dict for ``linmodel.robot_from_dict``."""
    import random
    R = random.Random(10_000 + seed)
    n = R.choice([1, 2, 3, 3, 4])
    links = []
    for _ in range(n):
        L, m = 10 ** R.uniform(-1.3, 0.5), 10 ** R.uniform(-1, 2)
        links.append({"length": L, "mass": m, "inertia": m * L * L / 12 * R.uniform(0.1, 5), "com": R.uniform(0.0, 1.0)})
    d = {"name": f"extreme {seed}",
         "vehicle": {"mass": 10 ** R.uniform(0, 3.3), "inertia": 10 ** R.uniform(-1, 2.5),
                     "stiffness": [10 ** R.uniform(2.5, 8) for _ in range(3)],
                     "damping": [10 ** R.uniform(0, 5) for _ in range(3)], "wheels": [],
                     "mount": [R.uniform(-0.5, 0.5), R.uniform(-0.2, 0.5)], "cg_height": R.uniform(0.02, 2.0),
                     "footprint": [-R.uniform(0.1, 3), R.uniform(0.1, 3)]},
         "links": links,
         "controller": {"kp": [10 ** R.uniform(0, 3.3) for _ in range(n)], "kd": [10 ** R.uniform(-1, 2) for _ in range(n)],
                        "ki": [R.choice([0.0, 10 ** R.uniform(-2, 1.3)]) for _ in range(n)], "kfp": [1.0] * n,
                        "kfi": [0.5] * n, "derivative_filter_s": 10 ** R.uniform(-3.3, -1.3),
                        "sample_rate_hz": R.choice([100.0, 200.0, 1000.0, 5000.0])},
         "payload": {"mass": R.choice([0.0, 10 ** R.uniform(-1, 1.7)])},
         "world": {"gravity": R.choice([9.81, 9.81, 1.62, 3.71])},
         "sensors": {"ideal": R.random() < 0.3, "accel_bandwidth_hz": 10 ** R.uniform(1, 3),
                     "gyro_bandwidth_hz": 10 ** R.uniform(1, 3),
                     "accel_noise_density": 1.4715e-3 * R.choice([0.0, 10 ** R.uniform(-1, 2)]),
                     "gyro_noise_density": 1.7453e-4 * R.choice([0.0, 10 ** R.uniform(-1, 2)]),
                     "accel_bias": R.choice([0.0, 0.05]), "gyro_bias": R.choice([0.0, 0.001]),
                     "delay_s": R.choice([0.0, 0.001, 0.005]), "attitude_prediction": R.random() < 0.5,
                     "encoder_bits": R.choice([8, 12, 16, 24]), "thv_ddot_estimator": R.choice(["tracking", "difference"]),
                     "estimator_bandwidth_hz": 10 ** R.uniform(0, 2)},
         "nominal": {"joints": [R.uniform(-3.0, 3.0) for _ in range(n)]}}
    if R.random() < 0.6:
        d["actuators"] = {"torque_limit": [10 ** R.uniform(0, 4) for _ in range(n)]}
    return d
