"""The paper's published numbers (Sujan & Meggiolaro), for comparison beside ours only.

Nothing here feeds a computation: reports print these next to what this run computed.
"""

#: Table 1: per link (length m, mass kg, inertia kg m^2, Kp, Kd, Ki, Kfp, Kfi).
TABLE1 = [
    {"length": 0.813, "mass": 5.0, "inertia": 0.523, "kp": 80.0, "kd": 7.0, "ki": 0.25, "kfp": 1.0, "kfi": 0.5},
    {"length": 0.508, "mass": 3.0, "inertia": 0.360, "kp": 110.0, "kd": 6.0, "ki": 1.0, "kfp": 1.0, "kfi": 0.5},
    {"length": 0.508, "mass": 3.0, "inertia": 0.360, "kp": 150.0, "kd": 9.0, "ki": 1.0, "kfp": 1.0, "kfi": 0.5},
]

#: The text above Table 1.
VEHICLE = {"mass": 10.0, "inertia": 1.0, "stiffness": 2.0e5, "damping": 1.0e3, "payload": 8.0, "gravity": 9.81}

#: Table 2: end-effector amplitude [mm] under base oscillation; None = "down to simulated sensor resolution".
TABLE2 = [
    {"frequency_hz": 0.06, "without_ddc": {"x_mm": 5.0, "y_mm": 5.0}, "with_ddc": {"x_mm": None, "y_mm": None}},
    {"frequency_hz": 0.1, "without_ddc": {"x_mm": 6.0, "y_mm": 6.0}, "with_ddc": {"x_mm": None, "y_mm": None}},
    {"frequency_hz": 0.5, "without_ddc": {"x_mm": 15.0, "y_mm": 13.0}, "with_ddc": {"x_mm": 0.5, "y_mm": 0.5}},
    {"frequency_hz": 1.0, "without_ddc": {"x_mm": 52.0, "y_mm": 41.0}, "with_ddc": {"x_mm": 2.0, "y_mm": 1.5}},
    {"frequency_hz": 100.0, "without_ddc": {"x_mm": 2.0, "y_mm": 2.0}, "with_ddc": {"x_mm": 0.6, "y_mm": 0.5}},
]

#: The base oscillation of the Table 2 experiment.
TABLE2_OSCILLATION = {"roll_deg": 11.0, "pitch_deg": 2.0, "periods_s": [17.0, 10.0, 2.0, 1.0, 0.01]}

#: The cooperative insertion (Figs. 14-16).
INSERTION = {"base_distance_m": 2.5, "segment_mass_kg": 2.0, "segment_inertia_kgm2": 0.21,
             "stage_slant_deg": 6.0, "insertion_angle_deg": 84.0, "target_height_m": 1.0,
             "load_per_robot_n": 10.0}


def table2_reduction(frequency_hz: float, axis: str) -> float | None:
    """Table 2's amplitude ratio without / with DDC at ``frequency_hz`` on ``axis`` ("x" or "y"),
    None where the paper gives no number with DDC or no such row."""
    ref = next((r for r in TABLE2 if abs(r["frequency_hz"] - frequency_hz) < 1e-9), None)
    if ref is None or not ref["with_ddc"][f"{axis}_mm"]:
        return None
    return ref["without_ddc"][f"{axis}_mm"] / ref["with_ddc"][f"{axis}_mm"]


def table2_reduction_range(frequencies_hz=(0.5, 1.0)) -> tuple[float, float]:
    """Smallest and largest of Table 2's reductions at ``frequencies_hz`` on both axes (about 26-30x)."""
    v = [table2_reduction(f, a) for f in frequencies_hz for a in ("x", "y")]
    v = [x for x in v if x is not None]
    return min(v), max(v)


def table2_row(frequency_hz: float) -> dict | None:
    """Table 2's row at ``frequency_hz`` (None: the paper has none there)."""
    return next((r for r in TABLE2 if abs(r["frequency_hz"] - frequency_hz) < 1e-9), None)


def table2_amplitude_mm(frequency_hz: float, key: str, axis: str) -> float | None:
    """Table 2's amplitude [mm] (``key`` "without_ddc" or "with_ddc", ``axis`` "x" or "y"); None if not a number."""
    ref = table2_row(frequency_hz)
    return None if ref is None else ref[key][f"{axis}_mm"]
