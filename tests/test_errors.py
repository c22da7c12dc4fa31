"""Every bad input gets its own clear error (issue 12, section 5: library and CLI).

Each case has its exact expected message, checked through the API (a ``ValueError`` /
``ScenarioError`` subclass, never a raw ``OverflowError`` or ``ZeroDivisionError``) and through
``attitude propagate`` on a scenario file (exit 2, one message, no traceback, no output file).
Ctrl-C and SIGTERM are sent to real subprocesses.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.atomic import STALE_PART_S, DanglingSymlinkError
from attitude_lab.propagation.core.dynamics import TorqueFunctionError
from attitude_lab.propagation.io import atomic_write
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    load_scenario_text,
    preset_text,
)
from bounds import REFUSED_AT_ONCE_S
from cli_helpers import run_cli
from oracles import SEED_INERTIA, SEED_OMEGA0

from attitude_lab.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
BASE = preset_text("seed_torque_free")

_SAMPLES = "samples; at most 2000000 are allowed (increase step or shorten duration)"
_TOL = "(a smaller tolerance overflows the integrators' error norms)"

# id -> (TOML text, the one problem the loader reports)
SCENARIO_CASES = {
    "step 5e-324": (
        BASE.replace("step = 0.1 ", "step = 5e-324 "),
        "propagation.step: duration/step gives more than 1e308 (duration 1000 s / step "
        f"4.94066e-324 s) {_SAMPLES}",
    ),
    "duration 1e308": (
        BASE.replace("duration = 1000.0 ", "duration = 1e308 "),
        f"propagation.step: duration/step gives more than 1e308 (duration 1e+308 s / step 0.1 s) "
        f"{_SAMPLES}",
    ),
    "atol 1e-300": (
        BASE.replace("[propagation]\n", "[propagation]\natol = 1e-300\n"),
        f"propagation.atol: must be >= 1e-100 {_TOL}, got 1e-300",
    ),
    "exact at 1e200 rad/s": (
        BASE.replace("rates = [0.02, 0.35, -0.03]", "rates = [1e200, 0.0, 0.0]").replace(
            'method = "rk45"', 'method = "exact"'
        ),
        "initial.rates: rates of up to 1e+200 rad/s are too large: the angular momentum "
        "|I omega| would be ~2.6e+203 N m s, above 1e+150 (its square overflows a float)",
    ),
    "torque 1e300": (
        BASE + "\n[torque]\nbody = [1e300, 0.0, 0.0]\n",
        "torque.body: a torque of 1e+300 N m over 1000 s is too large: it would spin the body "
        "up to ~1.94e+300 rad/s, an angular momentum above 1e+150 N m s (its square overflows "
        "a float)",
    ),
    "list for a number": (
        BASE.replace("duration = 1000.0 ", "duration = [1000.0] "),
        "propagation.duration: must be a number, got a list [1000.0]",
    ),
    "qx = 1e308": (
        BASE.replace("quaternion = [-0.02085965,", "quaternion = [1e308,"),
        "initial.quaternion: components too large (largest 1e+308): the norm overflows a "
        "float; must be a unit quaternion [x, y, z, w] (scalar last)",
    ),
    "rtol 1e10": (
        BASE.replace("[propagation]\n", "[propagation]\nrtol = 1e10\n"),
        "propagation.rtol: must be in [1e-100, 0.1] (a relative error per step), got 1e+10",
    ),
    # Refused by the screen before the TOML parser sees them (propagation/io/toml_guard.py).
    "nested arrays 10 000 deep": (
        "x = " + "[" * 10_000 + "]" * 10_000 + "\n",
        "scenario file: arrays or inline tables nested deeper than 16 levels (line 1)",
    ),
    "nested tables 10 000 deep": (
        "x = " + "{a = " * 10_000 + "1" + "}" * 10_000 + "\n",
        "scenario file: keys nested deeper than 16 levels (line 1)",
    ),
}


def test_cases_modify_the_preset():
    for text, _ in SCENARIO_CASES.values():
        assert text != BASE


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_scenario_error_api(case):
    text, expected = SCENARIO_CASES[case]
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text)
    assert err.value.problems == [expected]
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_scenario_error_cli(case, tmp_path, capsys):
    text, expected = SCENARIO_CASES[case]
    path = tmp_path / "case.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out.csv"
    rc = main(["propagate", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.err == (
        f"attitude: error: invalid scenario {path} (1 problem):\n  {expected}\n"
    )
    assert "Traceback" not in captured.err and captured.out == ""
    assert sorted(os.listdir(tmp_path)) == ["case.toml"]  # no output, no .part file


# id -> (propagate keywords, exact message)
_I = SEED_INERTIA
API_CASES = {
    "step 5e-324": (
        dict(step=5e-324),
        f"duration/step gives more than 1e308 (duration 10 s / step 4.94066e-324 s) {_SAMPLES}",
    ),
    "duration 1e308": (
        dict(duration=1e308),
        f"duration/step gives more than 1e308 (duration 1e+308 s / step 0.1 s) {_SAMPLES}",
    ),
    "atol 1e-300": (dict(atol=1e-300), f"atol must be at least 1e-100 {_TOL}; got 1e-300"),
    "exact at 1e200 rad/s": (
        dict(omega0_B=[1e200, 0.0, 0.0], method="exact"),
        "omega0_B: rates of up to 1e+200 rad/s are too large: the angular momentum |I omega| "
        "would be ~2.6e+203 N m s, above 1e+150 (its square overflows a float)",
    ),
    "torque 1e300": (
        dict(torque_B=[1e300, 0.0, 0.0]),
        "torque_B: a torque of 1e+300 N m over 10 s is too large: it would spin the body up to "
        "~1.94e+298 rad/s, an angular momentum above 1e+150 N m s (its square overflows a "
        "float)",
    ),
    "list for a number": (
        dict(duration=[10.0]),
        "duration must be a number of seconds; got [10.0]",
    ),
    "qx = 1e308": (
        dict(q0=[1e308, 0.0, 0.0, 1.0]),
        "q0 components are too large (largest 1e+308): their norm overflows a float; give a "
        "unit quaternion [x, y, z, w]",
    ),
    # issue 19: silently accepted, or refused with a misleading message, before
    "quaternion of norm 5": (
        dict(q0=[0.0, 0.0, 3.0, 4.0]),
        "q0 must be a unit quaternion [x, y, z, w] (scalar last), norm 1 within 0.01 (then it "
        "is normalised); got norm 5",
    ),
    "rtol 1e10": (
        dict(rtol=1e10),
        "rtol must be in [1e-100, 0.1] (a relative error per step; beyond 0.1 the step control "
        "controls nothing); got 1e+10",
    ),
    "rtol 1e10 scipy-rk45": (
        dict(rtol=1e10, method="scipy-rk45"),
        "rtol must be in [1e-100, 0.1] (a relative error per step; beyond 0.1 the step control "
        "controls nothing); got 1e+10",
    ),
    "inertia 1e308": (
        dict(inertia_B=[1e308, 1e308, 1e308]),
        "inertia_B entries up to 1e+308 kg m^2 are too large: at most 1e+150 (their squares "
        "overflow a float)",
    ),
    "max_steps 1e30": (dict(max_steps=10**30), "max_steps must be at most 1e+12; got 1e+30"),
    "inertia 1e-320": (
        dict(inertia_B=[1e-320, 1e-320, 1e-320]),
        "inertia_B entries up to 1e-320 kg m^2 are too small: the largest must be at "
        "least 1e-150 (their squares underflow a float)",
    ),
}

# id -> (propagate keywords, exact message): refused with a TypeError naming the field
TYPE_CASES = {
    "complex inertia": (
        dict(inertia_B=np.diag([1200.0 + 1j, 1500.0, 900.0])),
        "inertia_B must be real numbers (a 3x3 matrix or 3 principal moments of numbers); got "
        "complex values",
    ),
    "complex inertia, zero imaginary part": (
        dict(inertia_B=np.array([1200.0, 1500.0, 900.0], dtype=complex)),
        "inertia_B must be real numbers (a 3x3 matrix or 3 principal moments of numbers); got "
        "complex values",
    ),
    "object inertia holding a complex": (
        dict(inertia_B=np.array([1200.0, 1500.0, 900j], dtype=object)),
        "inertia_B must be real numbers (a 3x3 matrix or 3 principal moments of numbers); got "
        "complex values",
    ),
    "complex rates": (
        dict(omega0_B=[0.02 + 0.5j, 0.35, -0.03]),
        "omega0_B must be real numbers (a list of 3 numbers); got complex values",
    ),
    "text rates": (
        dict(omega0_B=["0.02", "0.35", "-0.03"]),
        "omega0_B must be real numbers (a list of 3 numbers); got text",
    ),
    "boolean torque": (
        dict(torque_B=[True, False, False]),
        "torque_B must be real numbers (a list of 3 numbers); got booleans",
    ),
    "rtol as text": (dict(rtol="1e-6"), "rtol must be a real number; got '1e-6'"),
    "complex rtol in options": (
        dict(options={"rtol": 1e-9j}),
        "options.rtol must be a real number; got 1e-09j",
    ),
    "options as text": (
        dict(options="rtol=1e-9"),
        "options must be a dict of method options; got str",
    ),
    "cancel without is_set": (
        dict(cancel=object()),
        "cancel must have an is_set() method (e.g. a threading.Event); got object",
    ),
}


@pytest.mark.parametrize("case", list(API_CASES))
def test_api_error(case):
    kwargs, expected = API_CASES[case]
    args = dict(inertia_B=_I, omega0_B=SEED_OMEGA0, duration=10.0, step=0.1)
    args.update(kwargs)
    with pytest.raises(ValueError) as err:
        propagate(**args)
    assert str(err.value) == expected


@pytest.mark.parametrize("case", list(TYPE_CASES))
def test_api_type_error(case):
    kwargs, expected = TYPE_CASES[case]
    args = dict(inertia_B=_I, omega0_B=SEED_OMEGA0, duration=10.0, step=0.1)
    args.update(kwargs)
    with pytest.raises(TypeError) as err:
        propagate(**args)
    assert str(err.value) == expected


def test_invariant_initial_quaternion_normalised_within_the_tolerance_refused_beyond():
    # The rule of docs/conventions.md: within 1e-2 of unit norm, normalised; beyond, refused
    # (the norm-5 quaternion of issue 19 was normalised silently).
    q = np.array([0.0, 0.0, 0.6, 0.8])
    traj = propagate(inertia_B=_I, omega0_B=SEED_OMEGA0, q0=1.005 * q, duration=1.0, step=0.5)
    np.testing.assert_allclose(traj.q[0], q, rtol=0, atol=1e-15)
    with pytest.raises(
        ValueError, match=r"norm 1 within 0.01 \(then it is normalised\); got norm 1.02$"
    ):
        propagate(inertia_B=_I, omega0_B=SEED_OMEGA0, q0=1.02 * q, duration=1.0, step=0.5)


def test_torque_callable_returning_complex_is_refused():
    with pytest.raises(TorqueFunctionError) as err:
        propagate(
            inertia_B=_I, omega0_B=SEED_OMEGA0, torque_B=lambda t, q, w: np.array([1j, 0, 0]),
            duration=1.0, step=0.1,
        )  # fmt: skip
    assert str(err.value) == (
        "the torque callable returned ndarray at t = 0 s: torque_B must be real numbers (3 "
        "numbers, N m, body frame); got complex values"
    )


@pytest.mark.parametrize("method", ["rk45", "scipy-rk45", "slewing", "standard"])
def test_torque_callable_that_raises_is_wrapped(method):
    def torque(t, q, w):
        if t > 0.5:
            raise ZeroDivisionError("boom")
        return np.zeros(3)

    with pytest.raises(TorqueFunctionError) as err:
        propagate(
            inertia_B=_I, omega0_B=SEED_OMEGA0, torque_B=torque, duration=1.0, step=0.1,
            method=method,
        )  # fmt: skip
    msg = str(err.value)
    assert msg.startswith("the torque callable raised at t = ")
    assert msg.endswith(" s: ZeroDivisionError: boom")
    assert float(msg.split("t = ")[1].split(" s:")[0]) > 0.5
    assert isinstance(err.value.__cause__, ZeroDivisionError)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("method", ["rk45", "dop853", "scipy-rk45", "slewing", "standard"])
def test_invariant_nan_torque_is_refused_at_its_first_evaluation(method):
    # A NaN torque made scipy's step-rejection loop spin for ever, past max_steps and the
    # cancel token (issue 19). The callable gives up after 500 calls so that the old code
    # fails here rather than hangs; the bound separates "at once" from "never".
    calls = []

    def torque(t, q, w):
        calls.append(t)
        if len(calls) > 500:
            raise RuntimeError("still being called")
        return np.array([np.nan, 0.0, 0.0])

    start = time.monotonic()
    with pytest.raises(TorqueFunctionError) as err:
        propagate(
            inertia_B=_I, omega0_B=SEED_OMEGA0, torque_B=torque, duration=1.0, step=0.1,
            method=method, max_steps=1000, cancel=threading.Event(),
        )  # fmt: skip
    assert time.monotonic() - start < REFUSED_AT_ONCE_S
    assert len(calls) == 1
    assert str(err.value) == (
        "torque_B: the torque callable returned [nan, 0.0, 0.0] at t = 0 s; it must return "
        "3 finite numbers (N m, body frame)"
    )


def test_cli_work_limit_refuses_without_output(tmp_path, capsys):
    out = tmp_path / "run.csv"
    rc = main(["propagate", "seed_torque_free", "--out", str(out), "--max-steps", "1000"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("attitude: error: rk45: work limit exceeded: max_steps = 1000 (")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# Files and numbers given to the command, with real processes
# --------------------------------------------------------------------------------------------

# id -> (arguments after `attitude`, with {tmp} for the test's folder; the message lines)
_CLI_CASES = {
    "/dev/zero": (
        ["propagate", "/dev/zero", "--out", "{tmp}/out.csv"],
        "invalid scenario /dev/zero (1 problem):\n  scenario file: is a device, not a regular "
        "file; give a .toml file",
    ),
    "a FIFO": (
        ["propagate", "{tmp}/fifo.toml", "--out", "{tmp}/out.csv"],
        "invalid scenario {tmp}/fifo.toml (1 problem):\n  scenario file: is a FIFO, not a "
        "regular file; give a .toml file",
    ),
    "a sparse file of 5 MiB": (
        ["propagate", "{tmp}/big.toml", "--out", "{tmp}/out.csv"],
        "invalid scenario {tmp}/big.toml (1 problem):\n  scenario file: 5242880 bytes, larger "
        "than 1048576 characters (not read)",
    ),
    "a directory for a preset": (
        ["propagate", "folder", "--out", "{tmp}/out.csv"],
        "invalid scenario folder (1 problem):\n  scenario file: is a directory, not a file",
    ),
    "a sweep whose base is /dev/zero": (
        ["sweep", "{tmp}/zero_base.toml", "--out", "{tmp}/r.parquet", "--dry-run"],
        "invalid sweep {tmp}/zero_base.toml (1 problem):\n  base (/dev/zero): scenario file: "
        "is a device, not a regular file; give a .toml file",
    ),
    "--max-steps 1e30": (
        ["propagate", "seed_torque_free", "--out", "{tmp}/out.csv", "--max-steps", "1" + "0" * 30],
        "argument --max-steps: must be at most 1000000000000, got 1"
        + "0" * 30
        + " (see 'attitude propagate --help')",
    ),
    "full-width digits": (
        ["propagate", "seed_torque_free", "--out", "{tmp}/out.csv", "--duration", "１００"],
        "argument --duration: not a number: '１００' (write it with the ASCII digits 0-9, without "
        "'_') (see 'attitude propagate --help')",
    ),
    "1_000": (
        ["propagate", "seed_torque_free", "--out", "{tmp}/out.csv", "--max-steps", "1_000"],
        "argument --max-steps: not a whole number: '1_000' (write it with the ASCII digits 0-9, "
        "without '_') (see 'attitude propagate --help')",
    ),
}


@pytest.mark.parametrize("case", list(_CLI_CASES))
def test_invariant_bad_file_or_number_ends_in_one_message(case, tmp_path):
    # issue 19: each of these ended in a traceback, read without limit, blocked on the FIFO or
    # was accepted as another number; now exit 2 with the message, at once, nothing written.
    argv, expected = _CLI_CASES[case]
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "folder").mkdir()
    with open(tmp_path / "big.toml", "wb") as f:
        f.truncate(5 << 20)
    (tmp_path / "zero_base.toml").write_text('base = "/dev/zero"\n', encoding="utf-8")
    before = sorted(os.listdir(tmp_path))
    cmd = [sys.executable, "-m", "attitude_lab", *(a.format(tmp=tmp_path) for a in argv)]
    start = time.monotonic()
    proc = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(), cwd=tmp_path, timeout=120
    )
    assert time.monotonic() - start < REFUSED_AT_ONCE_S + 10.0  # + the interpreter's start-up
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == f"attitude: error: {expected.format(tmp=tmp_path)}\n"
    assert proc.stdout == "" and sorted(os.listdir(tmp_path)) == before


def test_cross_cli_max_steps_limit_is_the_librarys():
    from attitude_lab.propagation.core.limits import MAX_STEPS_LIMIT as LIBRARY_LIMIT

    from attitude_lab.cli.main import MAX_STEPS_LIMIT

    assert MAX_STEPS_LIMIT == LIBRARY_LIMIT


# --------------------------------------------------------------------------------------------
# Signals, with real processes
# --------------------------------------------------------------------------------------------


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_ctrl_c_during_propagate(tmp_path):
    # A compute of minutes (1e3 rad/s for 1000 s) with the limit lifted; SIGINT stops it.
    scenario = tmp_path / "long.toml"
    scenario.write_text(
        BASE.replace("rates = [0.02, 0.35, -0.03]", "rates = [0.0, 1000.0, 0.0]"), "utf-8"
    )
    out = tmp_path / "out.csv"
    cmd = [sys.executable, "-m", "attitude_lab", "propagate", str(scenario), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--max-steps", "100000000000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    time.sleep(3.0)  # imports, kernel load or compile, then integrating
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=10)
    assert proc.returncode == 130
    assert stderr == "attitude: interrupted\n" and stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


_WRITER = textwrap.dedent(
    """
    import sys, time
    from attitude_lab.propagation.io import atomic_write

    def write(fh):
        fh.write("partial")
        fh.flush()
        print("writing", flush=True)
        time.sleep(30)

    atomic_write(sys.argv[1], write)
    """
)


def test_sigterm_during_write_leaves_no_part_file(tmp_path):
    dest = tmp_path / "out.csv"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(dest)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    assert proc.stdout.readline() == "writing\n"
    assert any(p.name.endswith(".part") for p in tmp_path.iterdir())
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=10)
    assert proc.returncode == 143 and "Traceback" not in stderr
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# Output files: permissions and symlinks
# --------------------------------------------------------------------------------------------


def test_overwrite_keeps_permissions(tmp_path):
    dest = tmp_path / "out.csv"
    dest.write_text("old")
    dest.chmod(0o640)
    atomic_write(dest, lambda fh: fh.write("new"))
    assert dest.read_text() == "new"
    assert stat.S_IMODE(dest.stat().st_mode) == 0o640


def test_symlink_is_written_through(tmp_path):
    target = tmp_path / "data" / "real.csv"
    target.parent.mkdir()
    target.write_text("old")
    target.chmod(0o604)
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    atomic_write(link, lambda fh: fh.write("new"))
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o604
    assert sorted(p.name for p in target.parent.iterdir()) == ["real.csv"]


def test_invariant_dangling_symlink_out_is_refused_naming_the_option(tmp_path, capsys):
    """Oracle: the filesystem after the command: the link's missing target is never created
    (it could point into another directory), and the message names the option and the rule."""
    nowhere = tmp_path / "elsewhere" / "made.csv"
    nowhere.parent.mkdir()
    link = tmp_path / "link.csv"
    link.symlink_to(nowhere)
    rc, out, err = run_cli(["propagate", "seed_torque_free", "--out", link], capsys)
    assert rc == 2 and out == ""
    assert err == (
        f"attitude: error: --out {link}: is a symlink to {nowhere}, which does not exist; "
        "remove the link or name a file\n"
    )
    assert not nowhere.exists() and list(nowhere.parent.iterdir()) == []
    # The library writer refuses it too (any caller, not only the CLI).
    with pytest.raises(DanglingSymlinkError, match="which does not exist"):
        atomic_write(link, lambda fh: fh.write("x"))
    assert not nowhere.exists()


def _start_writer(dest: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(dest)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    assert proc.stdout is not None and proc.stdout.readline() == "writing\n"
    return proc


def test_invariant_a_killed_writers_part_file_is_removed_by_the_next_write(tmp_path):
    """Oracle: the directory listing. SIGKILL leaves the writer no chance to clean up; the next
    write to the same path removes that file once it is older than the bound, and never the
    file of a writer still running (however old it looks)."""
    dest = tmp_path / "out.csv"
    killed = _start_writer(dest)
    (left,) = [p for p in tmp_path.iterdir() if p.name.endswith(".part")]
    killed.kill()
    killed.communicate(timeout=10)
    live = _start_writer(dest)
    try:
        (running,) = [p for p in tmp_path.iterdir() if p.name.endswith(".part") and p != left]
        old = time.time() - STALE_PART_S - 60.0
        for part in (left, running):
            os.utime(part, (old, old))
        (tmp_path / ".other.csv.1.abc.part").write_text("another file's")  # not out.csv's
        atomic_write(dest, lambda fh: fh.write("new"))
        assert dest.read_text() == "new"
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
            [".other.csv.1.abc.part", running.name, "out.csv"]
        )
        # A recent file of a dead writer is kept too (the bound).
        os.utime(running)
        live.kill()
        live.communicate(timeout=10)
        atomic_write(dest, lambda fh: fh.write("newer"))
        assert running.exists()
    finally:
        live.kill()
        live.communicate(timeout=10)
