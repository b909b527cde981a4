"""The exported controller as a C99 source tree: CasADi's generated step and the API around it.

:func:`export_sources` returns the tree as ``{file name: text}`` (writing it is the caller's:
``ddc export`` writes it atomically). The step is CasADi's ``CodeGenerator`` output of
:attr:`design.export.ControllerExport.step` (the simulator's ``controller_step``, paper Eq. 16
with the sensor chain); ``ddc.h``, ``ddc.c``, ``main.c``, ``CMakeLists.txt`` and ``README.md``
are rendered from the Jinja2 templates of this package; ``export.json`` records what the export
was made for (robot fingerprint, vehicle mode, layouts, design values), read back by
:mod:`design.export.software_in_loop`; ``robot.toml`` is the robot file.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import jinja2
import numpy as np

import linmodel
from linmodel import strict_json

from .parameters import ControllerExport

__all__ = ["export_sources", "export_metadata", "generated_step_c", "MEASUREMENT_DOCS", "PARAMETER_DOCS",
           "EXPORT_FORMAT"]

#: Version of ``export.json``'s layout.
EXPORT_FORMAT = 2   # 2: ddc_reference.tau_ff

#: What each measurement field is (units, frames).
MEASUREMENT_DOCS = {
    "theta": "joint angles from the encoders [rad] (quantised inside to the parameter enc; enc = 0 passes them)",
    "accel": "vehicle acceleration x, y at its centre of gravity [m/s^2], world axes, gravity removed",
    "gyro": "vehicle rotation rate d(theta_v)/dt [rad/s]",
    "pitch": "vehicle in-plane rotation theta_v [rad] (attitude)",
    "roll": "tilt of the arm's plane about the vehicle x axis [rad] (scales the in-plane gravity by cos(roll))",
    "accel_true": "vehicle acceleration x, y [m/s^2] passed on by ideal sensors",
    "rate_true": "vehicle rotation rate [rad/s] passed on by ideal sensors",
    "ang_accel": "vehicle angular acceleration [rad/s^2] passed on by ideal sensors",
    "velocity": "vehicle velocity x, y [m/s] passed on by ideal sensors",
}

#: What each tunable parameter is (units).
PARAMETER_DOCS = {
    "ddc": "1: dynamic disturbance compensation on, 0: off (PID with gravity compensation)",
    "aware": "1: reaction-aware DDC (the arm's own reaction removed from the measured acceleration), 0: as measured",
    "lead": "latency of the external-acceleration predictor per vehicle channel x, y, theta [samples]",
    "gatt": "1: gravity compensation at the measured attitude, 0: at the nominal one",
    "m_model": "payload mass of the DDC's model [kg]",
    "enc": "encoder step [rad] (0: not quantised)",
    "tlim": "torque limits [N m]",
    "kp": "proportional gains [N m/rad]",
    "kd": "derivative gains [N m s/rad]",
    "ki": "integral gains [N m/(rad s)]",
    "tauf": "time constant of the derivative's filter [s]",
    "abw": "accelerometer low-pass bandwidth [Hz]",
    "gbw": "gyro (and attitude) low-pass bandwidth [Hz]",
    "tlat": "attitude predictor's horizon [s] (0: no prediction)",
}


def generated_step_c(*functions: ca.Function, name: str = "ddc_casadi") -> str:
    """CasADi's C of ``functions`` (the step, the rest state). Their entry points take work arrays
    (``iw``, ``w``, ``mem``) that SX functions of this kind leave unused: a pragma keeps ``-Wextra
    -Werror`` quiet about them. ``name`` prefixes CasADi's own global symbols (one per file linked
    together)."""
    cg = ca.CodeGenerator(name, {"casadi_real": "double", "casadi_int": "long long int",
                                         "with_header": False, "with_export": False})
    for fn in functions:
        cg.add(fn)
    pragma = ("/* CasADi's entry points take work arrays (iw, w, mem) this function does not use. */\n"
              "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunused-parameter\"\n#endif\n")
    return pragma + cg.dump()


def _c_double(x: float) -> str:
    """A C double literal that reads back to ``x`` exactly (shortest round-trip form)."""
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"a baked value must be finite (got {x})")
    text = repr(x)
    return text if any(ch in text for ch in ".e") else text + ".0"


def _c_array(values) -> str:
    items = [_c_double(v) for v in np.asarray(values, dtype=float).ravel()]
    return ",\n".join("    " + ", ".join(items[i:i + 4]) for i in range(0, len(items), 4)) or "    0.0"


#: Fields with one entry per joint: arrays in C whatever the number of joints.
PER_JOINT = frozenset({"theta", "tlim", "kp", "kd", "ki"})


def _fields(layout: linmodel.Layout, docs: dict[str, str], values: np.ndarray | None = None) -> list[dict]:
    out = []
    for name, size in layout.parts:
        sl = layout.slices[name]
        scalar = size == 1 and name not in PER_JOINT
        row = {"name": name, "size": size, "offset": sl.start, "dim": "" if scalar else f"[{size}]",
               "scalar": scalar, "doc": docs.get(name, "")}
        if values is not None:
            row["value"] = ", ".join(f"{v:.6g}" for v in values[sl])
        out.append(row)
    return out


def export_metadata(export: ControllerExport, zmp: dict[str, Any] | None = None) -> dict[str, Any]:
    """``export.json``: what the export was made for and how its vectors are laid out (``zmp``: the
    ZMP filter's entry, :func:`design.export.zmp_export.zmp_metadata`, when it is exported)."""
    def layout(lay, values=None):
        return [{"name": n, "offset": lay.slices[n].start, "size": s,
                 **({"value": values[lay.slices[n]].tolist()} if values is not None else {})} for n, s in lay.parts]
    return {"format": EXPORT_FORMAT, "written_by": "mobile-ddc " + linmodel.__version__, "casadi": ca.__version__,
            "robot_fingerprint": export.fingerprint, "vehicle": export.vehicle, "n": export.n,
            "sample_rate_hz": export.sample_rate_hz, "baked": export.baked,
            "measurement": layout(export.measurement), "parameters": layout(export.parameters, export.defaults),
            "state": layout(export.state, export.rest_state), "zmp_filter": zmp is not None,
            **({"zmp": zmp} if zmp is not None else {})}


def _context(export: ControllerExport, zmp_filter: bool = False) -> dict[str, Any]:
    step, robot = export.step, export.robot
    vehicle_text = ("a free vehicle on its suspension (reaction-aware DDC)" if export.vehicle == "free"
                    else "a vehicle whose motion is prescribed (Eq. 16 as printed, the Table 2 experiment)")
    return {"title": f"DDC joint controller, {robot.n}-link arm", "version": linmodel.__version__,
            "casadi_version": ca.__version__, "fingerprint": export.fingerprint, "vehicle_text": vehicle_text,
            "rate_hz": export.sample_rate_hz, "n": robot.n, "state_size": export.state.size,
            "m_size": export.measurement.size, "p_size": export.parameters.size,
            "taup_offset": export.state.slices["taup"].start,
            **{k: max(getattr(f, k)() for f in (step, export.rest)) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")},
            "rest_state": export.rest_state, "defaults": export.defaults,
            "nominal": [float(v) for v in robot.nominal_joints],
            "measurement": _fields(export.measurement, MEASUREMENT_DOCS),
            "parameters": _fields(export.parameters, PARAMETER_DOCS, export.defaults),
            "state": _fields(export.state, {}), "delay": export.state.sizes()["buf"] // 5,
            "sensors_text": "ideal sensors" if export.baked.get("ideal") else "real sensors",
            "zmp_filter": zmp_filter}


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.PackageLoader("design.export", "templates"),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    env.filters["c_double"] = _c_double
    env.filters["c_array"] = _c_array
    env.filters["c_list"] = lambda v: ", ".join(_c_double(x) for x in v)
    return env


def export_sources(export: ControllerExport, zmp_filter=None) -> dict[str, str]:
    """The C99 source tree of ``export``: ``{file name: text}``; with ``zmp_filter`` (a
    :class:`design.zmp.ZmpFilter` of the same robot, :func:`design.export.zmp_export.export_filter`)
    also the tip-over filter's embedded C (:mod:`design.export.zmp_export`)."""
    from .zmp_export import zmp_filter_sources, zmp_metadata

    env, context = _environment(), _context(export, zmp_filter is not None)
    files = {"ddc_casadi.c": generated_step_c(export.step, export.rest)}
    for name in ("ddc.h", "ddc.c", "main.c", "CMakeLists.txt", "README.md"):
        files[name] = env.get_template(name + ".j2").render(**context)
    zmp = None
    if zmp_filter is not None:
        files.update(zmp_filter_sources(zmp_filter, env))
        zmp = zmp_metadata(zmp_filter)
    files["export.json"] = strict_json.dumps(export_metadata(export, zmp), indent=1) + "\n"
    files["robot.toml"] = linmodel.robot_to_toml(export.robot)
    return files
