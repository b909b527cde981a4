"""Hostile but fair input through the ``ddc`` entry point (``reports.cli.main``), in-process.

A seeded generator (``random.Random``, no network, no files outside ``tmp_path``) makes
malformed and extreme robot files, scenario files and argument lists. Every run must end with
an exit status of the README's table (0, 1 the analysis answered no, 2 bad input; 3, an
internal error, is a bug here), no traceback on stderr, no output file left behind when it
fails, and within its time limit. The default part is a small, cheap sample (``ddc robot``
checks and argument errors); the full corpus runs in a subprocess with an address-space limit
(``resource.RLIMIT_AS``) and is marked slow.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import linmodel

EXAMPLE = linmodel.example_toml()
#: Exit statuses a run may end with (README, "Exit status"); 3 would be an internal error.
ALLOWED = {0, 1, 2}
#: Seconds per run: the cheap sample, and every run of the full corpus (the issue's bound).
FAST_LIMIT_S, SLOW_LIMIT_S = 10.0, 120.0
#: Address space of the process that runs the full corpus.
MEMORY_LIMIT = 4 << 30


class RunOverTime(BaseException):
    """Raised by the alarm inside a run (a BaseException: the CLI's error path must not catch it)."""


def _replace(text: str, key: str, value: str, rng: random.Random) -> str:
    """``key = ...`` (one occurrence, chosen by ``rng``) set to ``value``."""
    hits = [m for m in re.finditer(rf"^{re.escape(key)} = [^\n#]*", text, flags=re.M)]
    if not hits:
        return text
    m = rng.choice(hits)
    return text[:m.start()] + f"{key} = {value}" + text[m.end():]


_KEYS = ["mass", "inertia", "stiffness", "damping", "length", "com", "gravity", "kp", "kd", "ki", "kfp", "kfi",
         "derivative_filter_s", "sample_rate_hz", "delay_s", "encoder_bits", "torque_limit", "joints",
         "cg_height", "footprint", "mount", "accel_bandwidth_hz", "estimator_bandwidth_hz", "thv_ddot_estimator"]
_BAD_VALUES = ["-1.0", "0.0", "0", "nan", "inf", "-inf", "1" + "0" * 400, "-" + "9" * 30, '"abc"', "true", "[]",
               "[1.0]", "[1.0, 2.0, 3.0, 4.0, 5.0]", "{ a = 1 }", "1e308", "-1e308", "1e-320", '"\u00e9\u4e2d"',
               "[nan, nan, nan]", "[-1.0, -1.0, -1.0]", "[0.0, 0.0, 0.0]", '["a", "b", "c"]']
_EXTREME_VALUES = {"mass": ["1e-6", "1e6"], "inertia": ["1e-9", "1e5"], "stiffness": ["[1e2, 1e2, 1e2]", "[1e9, 1e9, 1e9]"],
                   "damping": ["[0.0, 0.0, 0.0]", "[1e7, 1e7, 1e7]"], "length": ["1e-3", "50.0"],
                   "kp": ["[1e-3, 1e-3, 1e-3]", "[1e6, 1e6, 1e6]", "[-80.0, -110.0, -150.0]"],
                   "kd": ["[0.0, 0.0, 0.0]", "[1e4, 1e4, 1e4]", "[-7.0, -6.0, -9.0]"],
                   "sample_rate_hz": ["1.0", "1e5"], "delay_s": ["0.0", "0.5"], "gravity": ["1e-6", "1e3"],
                   "encoder_bits": ["1", "64"], "torque_limit": ["[1e-3, 1e-3, 1e-3]", "[1e9, 1e9, 1e9]"],
                   "joints": ["[3.1, 3.1, 3.1]", "[0.0, 0.0, 0.0]", "[720.0, 0.0, 0.0]"],
                   "cg_height": ["1e-4", "100.0"], "footprint": ["[-1e-3, 1e-3]", "[-100.0, 100.0]"]}


def malformed_robot(rng: random.Random) -> bytes:
    """One broken robot file: a bad value, a structural fault or bytes that are not TOML/UTF-8."""
    kind = rng.randrange(9)
    text = EXAMPLE
    if kind <= 2:
        return _replace(text, rng.choice(_KEYS), rng.choice(_BAD_VALUES), rng).encode()
    if kind == 3:                                 # cut anywhere
        return text.encode()[:rng.randrange(len(text))]
    if kind == 4:                                 # random bytes flipped (often not UTF-8)
        raw = bytearray(text.encode())
        for _ in range(rng.randrange(1, 6)):
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        return bytes(raw)
    if kind == 5:                                 # a table removed, or duplicated
        tables = [m.start() for m in re.finditer(r"^\[", text, flags=re.M)] + [len(text)]
        i = rng.randrange(len(tables) - 1)
        block = text[tables[i]:tables[i + 1]]
        return (text.replace(block, "", 1) if rng.random() < 0.5 else text + "\n" + block).encode()
    if kind == 6:                                 # an unknown key, or a known key in the wrong table
        key = rng.choice(["masss", "stiffnes", "kp", "payload", "links", "x" * 200])
        return text.replace("[world]", f"[world]\n{key} = 1.0", 1).encode()
    if kind == 7:                                 # a link added or removed: the per-link lists no longer match
        link = "[[links]]\nlength = 0.5\nmass = 1.0\ninertia = 0.1\n\n"
        return (text.replace("[payload]", link + "[payload]", 1) if rng.random() < 0.5
                else re.sub(r"\[\[links\]\][^\[]*", "", text, count=1)).encode()
    return rng.choice([b"", b"\x00" * 64, b"\xff\xfe\x00n\x00a", b"[[[", b"name = ", "name = \"\u2603\"\n".encode(),
                       b"a = 1\n" * 5000, ("x = [" * 200 + "]" * 200).encode()])


def extreme_robot(rng: random.Random) -> bytes:
    """One valid (or nearly valid) file with values at the ends of what a robot may be."""
    text = EXAMPLE
    for key in rng.sample(sorted(_EXTREME_VALUES), rng.randrange(1, 4)):
        text = _replace(text, key, rng.choice(_EXTREME_VALUES[key]), rng)
    return text.encode()


_SCENARIO_BAD = {
    "table2": ["[table2]\nsubsteps = 100000\n", "[table2]\nsubsteps = 0\n", "[table2]\nfrequencies_hz = []\n",
               "[table2]\nfrequencies_hz = [-1.0]\n", "[table2]\nfrequencies_hz = [nan]\n", "[table2]\nseeds = 1000\n",
               "[table2]\nwindow_s = 0.0\n", "[table2]\nharmonics = 0\n", "[table2]\nerror_frame = \"moon\"\n",
               "[table2]\npayload_kg = -1.0\n", "[table2]\nnominal_deg = [1.0]\n", "[tabel2]\nseed = 1\n",
               "[table2]\nseed = -1\n", "[table2]\nfit_window_s = 1e9\n"],
    "insert": ["[run]\nsubsteps = 100000\n", "[run]\nsubsteps = 0\n", "[stage]\nslant_deg = 90.0\n",
               "[stage]\nfriction = 5.0\n", "[segment]\nmass = 0.0\n", "[plan]\nrate_hz = -50.0\n",
               "[plan]\nmax_senses = 0\n", "[run]\nseed = -3\n", "[scene]\nbase_distance = nan\n",
               "[limits]\ndamage_force = \"x\"\n", "[segmnt]\nmass = 1.0\n", "[run]\nnoise = 1\n"],
}


def scenario_file(rng: random.Random) -> tuple[str, bytes]:
    """(command, file) for a broken scenario file of ``ddc table2`` or ``ddc insert``."""
    command = rng.choice(sorted(_SCENARIO_BAD))
    base = rng.choice(_SCENARIO_BAD[command])
    kind = rng.randrange(4)
    if kind == 0:
        return command, base.encode()
    if kind == 1:                                 # two faults in one file
        return command, (base + rng.choice(_SCENARIO_BAD[command]).split("\n", 1)[1]).encode()
    if kind == 2:
        cut = base.index("=") + 1                 # cut in the value: never a valid file
        return command, base.encode()[:rng.randrange(cut - 4, cut + 1)]
    return command, base.encode().replace(b"=", rng.choice([b"==", b"= \xff", b"= [", b"= 1e999"]), 1)


def argument_cases() -> list[list[str]]:
    """Argument lists that must each be refused in one line (or answered), cheap to run."""
    cases = [["certify", "--grid", g] for g in ("0", "-1", "x", "1e3", "100", "99999999999999999999")]
    cases += [["certify", "--seed", s] for s in ("-1", "x", "1.5", "")]
    cases += [["certify", "--payload-range", *p] for p in (("1", "0"), ("-1", "2"), ("nan", "1"), ("0", "inf"))]
    cases += [["certify", "--pose-halfwidth-deg", d] for d in ("-1", "nan", "inf")]
    cases += [["certify", "--scope", s] for s in ("", "moon", "paper,,moon")]
    cases += [["bode", "--freq", f] for f in ("0", "-1", "nan", "inf", "x")]
    cases += [["bode", "--out", "{tmp}/x.jpg"], ["bode", "--out", "{tmp}"], ["certify", "--out", "{tmp}"]]
    cases += [["contact", "--seed", "-1"], ["contact", "--trials", "-1"], ["contact", "--trials", "x"],
              ["contact", "--runs", "-1"], ["contact", "--trials", "10000000000"], ["contact", "--noise", "nan"], ["contact", "--noise", "-1"]]
    cases += [["table2", "--controller", "moon"], ["table2", "--controller", "c"], ["table2", "--mpc-solver", "x"],
              ["table2", "--scenario", "{tmp}/missing.toml"], ["insert", "--scenario", "/dev/zero"],
              ["insert", "--controller", "c", "{tmp}"], ["zmp", "--controller", "x"]]
    cases += [["robot", "--robot", p] for p in ("/dev/zero", "/dev/null", "{tmp}", "{tmp}/missing.toml", "/proc/self/mem")]
    cases += [["export", "--payload-kg", v] for v in ("-1", "nan")] + [["export", "--vehicle", "moon"]]
    cases += [["moon"], ["--robot"], ["certify", "--moon"], ["sweep", "{tmp}/missing.toml"], ["report", "--out", "/dev/null"],
              ["tune", "--spec", "{tmp}/missing.toml"]]
    return cases


def _run(argv: list[str], limit_s: float) -> tuple[int, str, float]:
    """``(exit status, stderr, seconds)`` of ``main(argv)``, stopped by an alarm after ``limit_s``."""
    from reports.cli import main

    def over(signum, frame):
        raise RunOverTime(f"ddc {' '.join(argv)} ran over {limit_s:g} s")

    old = signal.signal(signal.SIGALRM, over)
    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main(argv)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return rc, err.getvalue(), time.perf_counter() - t0


def _check(argv: list[str], rc: int, err: str, outdir: Path | None = None) -> None:
    what = f"ddc {' '.join(argv)}: exit {rc}, stderr {err[-600:]!r}"
    assert rc in ALLOWED, what
    assert "Traceback" not in err, what
    if rc == 2:          # one line per problem, each an error line (a robot file lists all of its problems)
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("ddc: warning:")]
        assert lines and all(ln.startswith("ddc: error:") for ln in lines), what
    if rc != 0 and outdir is not None:
        assert sorted(p.name for p in outdir.iterdir()) == [], what


def robot_corpus(seed: int, malformed: int, extreme: int) -> list[bytes]:
    rng = random.Random(seed)
    return [malformed_robot(rng) for _ in range(malformed)] + [extreme_robot(rng) for _ in range(extreme)]


def scenario_corpus(seed: int, count: int) -> list[tuple[str, bytes]]:
    rng = random.Random(seed)
    return [scenario_file(rng) for _ in range(count)]


def _expand(argv: list[str], tmp: Path) -> list[str]:
    return [a.replace("{tmp}", str(tmp)) for a in argv]


# ---- the default part: cheap, in this process ------------------------------------------------


def test_malformed_robot_files_give_one_line_each(tmp_path):
    for k, raw in enumerate(robot_corpus(seed=1, malformed=60, extreme=0)):
        path = tmp_path / f"r{k}.toml"
        path.write_bytes(raw)
        argv = ["robot", "--robot", str(path)]
        rc, err, seconds = _run(argv, FAST_LIMIT_S)
        _check(argv, rc, err)
        assert seconds < FAST_LIMIT_S


def test_broken_scenario_files_are_refused_before_any_simulation(tmp_path):
    for k, (command, raw) in enumerate(scenario_corpus(seed=2, count=40)):
        path = tmp_path / f"s{k}.toml"
        path.write_bytes(raw)
        argv = [command, "--scenario", str(path), "--quiet"]
        rc, err, seconds = _run(argv, FAST_LIMIT_S)
        _check(argv, rc, err)
        assert rc == 2 and seconds < FAST_LIMIT_S, (argv, raw, err)


@pytest.mark.parametrize("argv", argument_cases(), ids=" ".join)
def test_bad_arguments_are_refused_in_one_line(argv, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    argv = _expand(argv, out)
    rc, err, seconds = _run(argv, FAST_LIMIT_S)
    _check(argv, rc, err, out)
    assert rc == 2 and seconds < FAST_LIMIT_S


def test_bad_robot_with_an_output_leaves_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.replace("mass = 10.0", "mass = -10.0"))
    out = tmp_path / "out"
    out.mkdir()
    for argv in (["bode", "--robot", str(bad), "--out", str(out / "b.png")],
                 ["certify", "--robot", str(bad), "--out", str(out / "c.json"), "--quiet"],
                 ["report", "--robot", str(bad), "--out", str(out / "rep"), "--quiet"],
                 ["export", "--robot", str(bad), "--out", str(out / "exp")]):
        rc, err, _ = _run(argv, FAST_LIMIT_S)
        _check(argv, rc, err, out)
        assert rc == 2


def test_the_generators_are_seeded_and_varied():
    a, b = robot_corpus(7, 30, 10), robot_corpus(7, 30, 10)
    assert a == b and len(set(a)) > 30
    assert scenario_corpus(3, 40) == scenario_corpus(3, 40)
    assert len(argument_cases()) >= 50


# ---- the full corpus: a subprocess with an address-space limit -------------------------------

_WORKER = r"""
import json, resource, sys, time
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
sys.path.insert(0, {tests!r})
import test_fuzz
for line in sys.stdin:
    argv = json.loads(line)
    try:
        rc, err, seconds = test_fuzz._run(argv, {seconds})
    except test_fuzz.RunOverTime as e:
        rc, err, seconds = -1, str(e), {seconds}
    except MemoryError:
        rc, err, seconds = -2, "MemoryError", 0.0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({{"argv": argv, "rc": rc, "err": err[-2000:], "seconds": seconds, "rss_kib": rss}}), flush=True)
"""


def _run_corpus(runs: list[list[str]], cwd: Path) -> list[dict]:
    code = _WORKER.format(limit=MEMORY_LIMIT, tests=str(Path(__file__).parent), seconds=SLOW_LIMIT_S)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", code], input="".join(json.dumps(a) + "\n" for a in runs),
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=SLOW_LIMIT_S * len(runs))
    results = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert len(results) == len(runs), proc.stderr[-3000:]
    return results


@pytest.mark.slow
def test_full_corpus_no_traceback_no_hang_bounded_memory(tmp_path):
    """>= 150 robot files, >= 40 scenario files, >= 50 argument cases; every run under 120 s and
    4 GiB (the worker's address space), exit 0/1/2, no traceback, nothing left on failure."""
    runs = []
    robots = robot_corpus(seed=11, malformed=120, extreme=40)
    for k, raw in enumerate(robots):
        path = tmp_path / f"r{k}.toml"
        path.write_bytes(raw)
        runs.append(["robot", "--robot", str(path)])
        if k >= 120:                               # the extreme but valid ones: analysed too
            runs.append(["bode", "--robot", str(path), "--json", "--out", str(tmp_path / f"out{k}" / "b.png")])
            runs.append(["zmp", "--robot", str(path), "--json"])
    for k, (command, raw) in enumerate(scenario_corpus(seed=12, count=48)):
        path = tmp_path / f"s{k}.toml"
        path.write_bytes(raw)
        runs.append([command, "--scenario", str(path), "--quiet"])
    for argv in argument_cases():
        runs.append(_expand(argv, tmp_path / "args"))
    (tmp_path / "args").mkdir()
    results = _run_corpus(runs, tmp_path)
    summary = {"runs": len(results), "max_seconds": max(r["seconds"] for r in results),
               "max_rss_mib": max(r["rss_kib"] for r in results) / 1024,
               "exit": {c: sum(r["rc"] == c for r in results) for c in sorted({r["rc"] for r in results})}}
    print(json.dumps(summary))
    failures = []                                  # every failing run listed, not only the first
    for r in results:
        try:
            _check(r["argv"], r["rc"], r["err"])
            assert r["seconds"] < SLOW_LIMIT_S, f"ddc {' '.join(r['argv'])}: {r['seconds']:.0f} s"
        except AssertionError as e:
            failures.append(str(e).splitlines()[0][:400])
    assert not failures, "\n".join(failures)
    assert max(r["rss_kib"] for r in results) < MEMORY_LIMIT // 1024
    for k in range(120, len(robots)):              # a failed bode run left no figure (nor folder)
        out = tmp_path / f"out{k}"
        failed = [r for r in results if r["argv"][0] == "bode" and str(out) in r["argv"][-1] and r["rc"] != 0]
        assert not failed or not out.exists()
    assert sorted(p.name for p in (tmp_path / "args").iterdir()) == []
