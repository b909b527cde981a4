"""Robot files: the paper's robot, round trips, and every documented kind of bad input."""

from __future__ import annotations

import copy
import re
import tomllib
import warnings

import numpy as np
import pytest

import linmodel
from reports import paper


def paper_data() -> dict:
    return tomllib.loads(linmodel.example_toml())


def test_paper_robot_matches_table1_and_text():
    r = linmodel.paper_robot()
    assert r.n == 3
    for link, ref in zip(r.links, paper.TABLE1):
        assert (link.length, link.mass, link.inertia) == (ref["length"], ref["mass"], ref["inertia"])
    assert r.controller.kp == (80.0, 110.0, 150.0) and r.controller.ki == (0.25, 1.0, 1.0)
    assert r.vehicle.mass == 10.0 and r.vehicle.inertia == 1.0 and r.payload.mass == 8.0
    K, D = r.vehicle.planar_matrices()
    assert np.allclose(K, 2e5 * np.eye(3)) and np.allclose(D, 1e3 * np.eye(3))


def test_round_trip_through_toml(tmp_path):
    r = linmodel.paper_robot()
    path = tmp_path / "r.toml"
    path.write_text(linmodel.robot_to_toml(r))
    assert linmodel.load_robot(path) == r


def test_descriptions_are_frozen():
    r = linmodel.paper_robot()
    with pytest.raises(AttributeError):
        r.payload.mass = 3.0  # type: ignore[misc]
    assert r.with_payload(3.0).payload.mass == 3.0 and r.payload.mass == 8.0


def _bad(mutate):
    data = paper_data()
    mutate(data)
    with pytest.raises(linmodel.RobotConfigError) as e:
        linmodel.robot_from_dict(data)
    return str(e.value)


@pytest.mark.parametrize("mutate, expected", [
    (lambda d: d["links"][1].update(mass=-3.0), "links[1].mass must be > 0 (got -3.0)"),
    (lambda d: d["vehicle"].update(inertia=0.0), "vehicle.inertia must be > 0 (got 0.0)"),
    (lambda d: d["links"][0].update(com=1.5), "links[0].com must be in [0, 1] (got 1.5)"),
    (lambda d: d["vehicle"].update(damping=[1e3, -1.0, 1e3]), "vehicle.damping[1] must be >= 0 (got -1.0)"),
    (lambda d: d["controller"].update(kp=[80.0, 110.0]),
     "controller.kp must have one entry per link (3) (got 2: [80.0, 110.0])"),
    (lambda d: d["vehicle"].update(stiffness=[2e5, 2e5]), "vehicle.stiffness must have 3 entries (got 2"),
    (lambda d: d["vehicle"].update(masss=10.0), "vehicle.masss is not a known key; did you mean 'vehicle.mass'?"),
    (lambda d: d.update(payloads={"mass": 1.0}), "payloads is not a known key; did you mean 'payload'?"),
    (lambda d: d["links"][2].pop("length"), "links[2].length is required (missing)"),
    (lambda d: d["links"][0].update(length="long"), "links[0].length must be a number (got 'long')"),
    (lambda d: d["sensors"].update(ideal="yes"), "sensors.ideal must be true or false (got 'yes')"),
    (lambda d: d["vehicle"].update(footprint=[0.5, -0.5]), "vehicle.footprint must be [x_rear, x_front]"),
    (lambda d: d["vehicle"].pop("damping"), "vehicle.damping is required unless vehicle.wheels are given"),
    (lambda d: d["vehicle"].update(wheels=[{"position": [0, 0, 0], "tyre_stiffness": [1, 1, 1],
                                            "suspension_stiffness": [1, 1, 1]}]), "cannot be given together"),
    (lambda d: d.update(links=[]), "links must have at least one link (got ())"),
    (lambda d: d.update(payload={"mass": 0.0}) or d["links"][2].update(inertia=0.0, com=0.0),
     "links[2] has no inertia about its joint"),
    (lambda d: d["nominal"].update(joints=[0.1]), "nominal.joints must have one entry per link (3)"),
    (lambda d: d["world"].update(gravity=float("nan")), "world.gravity must be finite"),
])
def test_bad_robot_data_names_key_value_and_rule(mutate, expected):
    assert expected in _bad(mutate)


def test_toml_syntax_error_names_the_line(tmp_path):
    text = linmodel.example_toml().replace("mass = 10.0", "mass = = 10.0")
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(linmodel.RobotConfigError, match=r"broken.toml: TOML syntax error: .*line 9"):
        linmodel.load_robot(path)


def test_file_errors_are_prefixed_with_the_file(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(linmodel.example_toml().replace("mass = 5.0", "mass = -5.0"))
    with pytest.raises(linmodel.RobotConfigError, match=r"r.toml: links\[0\].mass must be > 0 \(got -5.0\)"):
        linmodel.load_robot(path)
    with pytest.raises(linmodel.RobotConfigError, match="cannot read file"):
        linmodel.load_robot(tmp_path / "missing.toml")


def test_robot_config_error_is_a_value_error():
    assert issubclass(linmodel.RobotConfigError, ValueError)


def test_wheels_replace_stiffness_and_damping():
    data = paper_data()
    del data["vehicle"]["stiffness"], data["vehicle"]["damping"]
    wheel = {"tyre_stiffness": [4e5] * 3, "suspension_stiffness": [1e5] * 3,
             "suspension_damping": [500.0] * 3}
    data["vehicle"]["wheels"] = [dict(wheel, position=[x, -0.2, z]) for x in (-0.3, 0.3) for z in (-0.25, 0.25)]
    r = linmodel.robot_from_dict(copy.deepcopy(data))
    K, D = r.vehicle.planar_matrices()
    assert np.isclose(K[0, 0], 4 * 8e4) and np.isclose(K[1, 1], 4 * 8e4)
    dyn = linmodel.derive(r)
    assert np.allclose(dyn.K_suspension, K)


def test_every_problem_of_a_file_is_reported_at_once(tmp_path):
    from linmodel.config import MAX_ERRORS
    text = (linmodel.example_toml().replace("mass = 3.0", "mass = -3.0", 1)
            .replace("length = ", "lenght = ", 1))
    path = tmp_path / "r.toml"
    path.write_text(text)
    with pytest.raises(linmodel.RobotConfigError) as info:
        linmodel.load_robot(path)
    lines = str(info.value).splitlines()
    assert any("links[1].mass must be > 0 (got -3.0)" in s for s in lines)
    assert any("links[0].lenght is not a known key; did you mean 'links[0].length'?" in s for s in lines)
    assert all(s.startswith(f"{path}: ") for s in lines)
    # many problems: the first MAX_ERRORS listed, the rest counted
    data = {"links": [{"length": -1.0, "mass": -1.0, "inertia": -1.0}] * 10, "vehicle": {"mass": -1.0}}
    with pytest.raises(linmodel.RobotConfigError) as info:
        linmodel.robot_from_dict(data)
    assert len(info.value.errors) > MAX_ERRORS
    assert str(info.value).splitlines()[-1] == f"... and {len(info.value.errors) - MAX_ERRORS} more"


def test_an_angle_that_looks_like_degrees_warns():
    data = tomllib.loads(linmodel.example_toml())
    data["nominal"] = {"joints": [45.0, -45.0, -45.0]}
    with pytest.warns(linmodel.RobotConfigWarning, match=r"nominal.joints\[0\] = 45.0 is in radians"):
        linmodel.robot_from_dict(data)
    data["nominal"] = {"joints": [0.7, -0.7, -0.7]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        linmodel.robot_from_dict(data)


def test_an_integer_too_large_for_a_float_is_an_error():
    data = tomllib.loads(linmodel.example_toml())
    data["payload"] = {"mass": 10 ** 400}
    with pytest.raises(linmodel.RobotConfigError, match=r"payload.mass must be finite \(got an integer of 401 digits\)"):
        linmodel.robot_from_dict(data)


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe[vehicle]\n", "not UTF-8 text (byte 0"),
    (b"name = 'x'\n" + b"#" * (1 << 20), "file is larger than 1048576 bytes"),
])
def test_unreadable_files_are_one_line_errors(tmp_path, content, message):
    path = tmp_path / "r.toml"
    path.write_bytes(content)
    with pytest.raises(linmodel.RobotConfigError, match=re.escape(message)) as info:
        linmodel.load_robot(path)
    assert len(str(info.value).splitlines()) == 1 and str(info.value).startswith(f"{path}: ")


def test_a_device_is_read_bounded():
    with pytest.raises(linmodel.RobotConfigError, match="file is larger than"):
        linmodel.load_robot("/dev/zero")
