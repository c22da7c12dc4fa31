"""The ``attitude`` command: outputs, exit codes and messages, conversions against scipy.

Oracles: the definitions of the CSV columns (h = I omega, T = 1/2 omega.I omega, unit q),
scipy ``Rotation`` for every attitude conversion (docs/conventions.md: ``dcm_BN = R(q)^T``, sequence
``"ijk"`` = scipy intrinsic ``"IJK"``), and the file system for "no file left behind".
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from attitude_lab.propagation.core.trajectory import CSV_COLUMNS
from attitude_lab.propagation.methods.base import MethodNotApplicable
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, list_presets, load_scenario
from cli_helpers import read_csv, run_cli
from oracles import SEED_INERTIA, SEED_OMEGA0
from scipy.spatial.transform import Rotation

from attitude_lab.cli import main as cli

ROOT = Path(__file__).resolve().parents[1]
SCIPY_SEQ = {str(i): "XYZ"[i - 1] for i in (1, 2, 3)}


def _scipy_seq(sequence: str) -> str:
    return "".join(SCIPY_SEQ[c] for c in sequence)


def _write_scenario(path: Path, **changes) -> Path:
    doc = {
        "name": "tmp",
        "body": {"inertia": SEED_INERTIA.tolist()},
        "initial": {"quaternion": [0.0, 0.0, 0.0, 1.0], "rates": SEED_OMEGA0.tolist()},
        "propagation": {"method": "rk45", "duration": 2.0, "step": 0.1},
    }
    for table, values in changes.items():
        doc.setdefault(table, {}).update(values)
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------------
# attitude propagate: outputs
# ------------------------------------------------------------------------------------------


def test_invariant_propagate_csv_header_and_columns(tmp_path, capsys):
    out = tmp_path / "seed.csv"
    rc, stdout, err = run_cli(
        ["propagate", DEFAULT_PRESET, "--duration", 5, "--step", 0.5, "--out", out], capsys
    )
    assert rc == 0, err
    header, data = read_csv(out)
    assert header == list(CSV_COLUMNS)
    col = {name: data[:, i] for i, name in enumerate(header)}
    np.testing.assert_allclose(col["t"], np.arange(11) * 0.5, atol=1e-12)
    q = data[:, 1:5]
    w = data[:, 5:8]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(data[:, 11:14], w @ SEED_INERTIA.T, rtol=1e-12)  # h = I w
    np.testing.assert_allclose(col["T"], 0.5 * np.sum(w * (w @ SEED_INERTIA.T), axis=1))
    euler = Rotation.from_quat(q).as_euler("XYZ", degrees=True)  # sequence "123"
    np.testing.assert_allclose(data[:, 8:11], euler, atol=1e-8)
    np.testing.assert_allclose(w[0], SEED_OMEGA0)
    for label in (
        "percent variation T",
        "percent variation |h|",
        "max quaternion norm error",
        "h_N drift",
        "steps",
        "function evaluations",
        "wall time",
        f"wrote: {out}",
    ):
        assert label in stdout
    assert os.listdir(tmp_path) == ["seed.csv"]  # no temporary file left over


def test_cross_scipy_propagate_csv_other_sequence_and_unwrap(tmp_path, capsys):
    wrapped, unwrapped = tmp_path / "w.csv", tmp_path / "u.csv"
    base = ["propagate", DEFAULT_PRESET, "--duration", 60, "--step", 0.5]
    assert run_cli([*base, "--euler-sequence", "321", "--out", wrapped], capsys)[0] == 0
    assert (
        run_cli([*base, "--euler-sequence", "321", "--unwrap", "--out", unwrapped], capsys)[0] == 0
    )
    _, a = read_csv(wrapped)
    _, b = read_csv(unwrapped)
    expected = Rotation.from_quat(a[:, 1:5]).as_euler("ZYX", degrees=True)
    np.testing.assert_allclose(a[:, 8:11], expected, atol=1e-8)
    assert np.max(np.abs(np.diff(b[:, 8:11], axis=0))) < 180.0  # continuous
    assert np.ptp(b[:, 8:11], axis=0).max() > 360.0  # Vincenzi's accumulating angle
    np.testing.assert_allclose(np.mod(b[:, 8:11] - a[:, 8:11] + 180.0, 360.0), 180.0, atol=1e-9)


def test_invariant_propagate_npz_keys(tmp_path, capsys):
    out = tmp_path / "run.npz"
    rc, _, err = run_cli(
        ["propagate", "seed_constant_torque", "--duration", 3, "--out", out], capsys
    )
    assert rc == 0, err
    with np.load(out) as z:
        keys = set(z.files)
        assert {"t", "q", "omega_B", "dcm_BN", "h_B", "h_N", "T", "inertia_B"} <= keys
        assert {"diag_percent_variation_T", "diag_percent_variation_h"} <= keys
        assert z["q"].shape == (31, 4) and z["t"][-1] == 3.0
        np.testing.assert_array_equal(z["inertia_B"], SEED_INERTIA)
        np.testing.assert_allclose(
            z["dcm_BN"], np.swapaxes(Rotation.from_quat(z["q"]).as_matrix(), 1, 2), atol=1e-12
        )
    assert os.listdir(tmp_path) == ["run.npz"]


@pytest.mark.parametrize("name", [n for n, _ in list_presets()])
def test_invariant_every_preset_propagates_from_the_command_line(name, tmp_path, capsys):
    s = load_scenario(name)
    out = tmp_path / "p.csv"
    step = min(s.step, 0.05)
    rc, _, err = run_cli(
        ["propagate", name, "--duration", 0.5, "--step", step, "--out", out], capsys
    )
    assert rc == 0, err
    header, data = read_csv(out)
    assert header == list(CSV_COLUMNS) and data.shape[0] == round(0.5 / step) + 1


def _aem_run(tmp_path, capsys, scenario, *extra):
    out = tmp_path / "run.aem"
    rc, stdout, err = run_cli(["propagate", scenario, *extra, "--out", out], capsys)
    assert rc == 0, err
    assert f"wrote: {out}" in stdout
    return out


def test_invariant_propagate_aem_reads_back_to_the_trajectory(tmp_path, capsys):
    # Oracle: the trajectory itself (propagated in-process with the same overrides) and the
    # AEM's definition (q_BN unchanged as Q1 Q2 Q3 QC, times = epoch + t; docs/conventions.md).
    from attitude_lab.propagation.io.aem import DEFAULT_EPOCH, parse_epoch, read_aem
    from attitude_lab.propagation.scenarios.scenario import propagate_scenario

    out = _aem_run(tmp_path, capsys, DEFAULT_PRESET, "--duration", 20, "--step", 0.1)
    scenario = load_scenario(DEFAULT_PRESET).replace(duration=20.0, step=0.1)
    traj = propagate_scenario(scenario)
    aem = read_aem(out, epoch=scenario.epoch)
    assert scenario.epoch == DEFAULT_EPOCH
    assert aem.version == "2.0" and len(aem.segments) == 1
    np.testing.assert_allclose(aem.t, traj.t, rtol=0.0, atol=1e-14)
    np.testing.assert_array_equal(aem.t[::10], np.arange(21.0))  # whole seconds: exact
    np.testing.assert_allclose(aem.q_BN, traj.q, rtol=0.0, atol=1e-15)
    meta = aem.metadata
    assert meta["OBJECT_NAME"] == scenario.name.upper() and meta["OBJECT_ID"] == "UNKNOWN"
    assert (meta["REF_FRAME_A"], meta["REF_FRAME_B"]) == ("EME2000", "SC_BODY_1")
    assert meta["TIME_SYSTEM"] == "UTC" and meta["ATTITUDE_TYPE"] == "QUATERNION"
    seg = aem.segments[0]
    assert seg.start_time == parse_epoch(DEFAULT_EPOCH)
    assert seg.stop_time.seconds_since(seg.start_time) == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.aem"]


def test_invariant_propagate_aem_scenario_epoch_and_frame_option(tmp_path, capsys):
    from attitude_lab.propagation.io.aem import parse_epoch, read_aem

    epoch = "2024-03-01T10:20:30.125"
    path = _write_scenario(
        tmp_path / "epoch.toml", propagation={"epoch": epoch + "Z", "duration": 2.0, "step": 0.5}
    )
    out = _aem_run(tmp_path, capsys, path, "--ref-frame-a", "icrf")
    aem = read_aem(out)  # default epoch: the first data line
    assert aem.epoch == parse_epoch(epoch)
    assert aem.segments[0].time_tags[0] == epoch and aem.segments[0].time_tags[-1].startswith(
        "2024-03-01T10:20:32.125"
    )
    np.testing.assert_array_equal(aem.t, [0.0, 0.5, 1.0, 1.5, 2.0])
    assert aem.metadata["REF_FRAME_A"] == "ICRF" and aem.metadata["OBJECT_NAME"] == "TMP"
    np.testing.assert_allclose(np.linalg.norm(aem.q_BN, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(aem.q_BN[0], [0.0, 0.0, 0.0, 1.0], atol=1e-15)


def test_invalid_propagate_aem_epoch_is_reported_with_its_key(tmp_path, capsys):
    path = _write_scenario(
        tmp_path / "bad.toml",
        propagation={"epoch": "2024-03-01 10:20:30", "step": -1.0},
    )
    rc, stdout, err = run_cli(["propagate", path, "--out", tmp_path / "run.aem"], capsys)
    assert rc == 2 and stdout == ""
    lines = err.splitlines()
    assert lines[0].startswith("attitude: error: invalid scenario") and "2 problems" in lines[0]
    assert any(
        ln.strip().startswith("propagation.epoch: time '2024-03-01 10:20:30'") for ln in lines
    )
    assert any(ln.strip().startswith("propagation.step: must be > 0") for ln in lines)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


# ------------------------------------------------------------------------------------------
# attitude propagate: every class of user error -> one message, status 2, no file
# ------------------------------------------------------------------------------------------


TRIANGLE = np.diag([1.0, 1.0, 5.0]).tolist()  # I1 + I2 < I3: no physical body
NAN_RATES = [0.1, float("nan"), 0.0]


def _error_cases(tmp_path: Path) -> list[tuple[str, list, str]]:
    out = tmp_path / "out.csv"
    out_aem = tmp_path / "out.aem"
    bad = tmp_path / "inputs"
    bad.mkdir()
    syntax = bad / "syntax.toml"
    syntax.write_text("[body\n", encoding="utf-8")
    return [
        ("missing file", [bad / "nope.toml", "--out", out], "file: cannot read"),
        ("TOML syntax", [syntax, "--out", out], "toml: not valid TOML"),
        (
            "typo key",
            [_write_scenario(bad / "typo.toml", body={"inertai": 1.0}), "--out", out],
            "body.inertai: unknown key",
        ),
        (
            "unphysical inertia",
            [
                _write_scenario(
                    bad / "tri.toml", body={"inertia": np.diag([1.0, 1.0, 5.0]).tolist()}
                ),
                "--out",
                out,
            ],
            "body.inertia: violates the triangle inequality",
        ),
        (
            "zero duration in file",
            [_write_scenario(bad / "zero.toml", propagation={"duration": 0.0}), "--out", out],
            "propagation.duration: must be > 0",
        ),
        (
            "zero duration option",
            [DEFAULT_PRESET, "--duration", 0, "--out", out],
            "argument --duration: must be a positive finite number, got 0",
        ),
        (
            "non-finite",
            [
                _write_scenario(bad / "nan.toml", initial={"rates": [0.1, float("nan"), 0.0]}),
                "--out",
                out,
            ],
            "initial.rates: must be finite",
        ),
        ("unknown preset", ["no_such_preset", "--out", out], "unknown preset 'no_such_preset'"),
        (
            "bad suffix",
            [DEFAULT_PRESET, "--out", tmp_path / "out.txt"],
            "must end in .csv or .npz or .aem",
        ),
        (
            "missing output dir",
            [DEFAULT_PRESET, "--out", tmp_path / "no" / "out.csv"],
            "does not exist",
        ),
        ("output is a directory", [DEFAULT_PRESET, "--out", bad / "x.csv"], None),
        (
            "output parent is a regular file",  # fails for root too, unlike a permission check
            [DEFAULT_PRESET, "--out", syntax / "out.csv"],
            f"--out {syntax / 'out.csv'}: {syntax} is not a directory",
        ),
        (
            "unknown method",
            [DEFAULT_PRESET, "--method", "rk4", "--out", out],
            "argument --method: invalid choice: 'rk4'",
        ),
        (
            "step above duration",
            [DEFAULT_PRESET, "--duration", 1, "--step", 2, "--out", out],
            "propagation.step: must be <= duration",
        ),
        (
            "bad epoch",
            [
                _write_scenario(bad / "epoch.toml", propagation={"epoch": "2024-02-30T00:00:00"}),
                "--out",
                tmp_path / "out.aem",
            ],
            "propagation.epoch: time '2024-02-30T00:00:00': day is out of range for month",
        ),
        (
            "AEM frame option with a CSV",
            [DEFAULT_PRESET, "--ref-frame-a", "ICRF", "--out", out],
            "--ref-frame-a: only used with an .aem output",
        ),
        (
            "body frame as the AEM's inertial frame",  # refused after the run, before writing
            [DEFAULT_PRESET, "--duration", 1, "--ref-frame-a", "SC_BODY_1", "--out", out_aem],
            "cannot write the AEM: ref_frame_a = SC_BODY_1 is a spacecraft body frame",
        ),
    ]


N_ERROR_CASES = 17


@pytest.mark.parametrize("case", range(N_ERROR_CASES))
def test_invalid_propagate_one_message_status_2_no_file(case, tmp_path, capsys):
    cases = _error_cases(tmp_path)
    assert len(cases) == N_ERROR_CASES
    name, args, expected = cases[case]
    if name == "output is a directory":
        (tmp_path / "inputs" / "x.csv").mkdir()
        expected = "is a directory"
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    rc, stdout, err = run_cli(["propagate", *args], capsys)
    assert rc == 2, (name, err)
    assert err.startswith("attitude: error: ") and err.count("attitude: error:") == 1, err
    assert expected in err, (name, err)
    assert "Traceback" not in err and stdout == ""
    after = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert after == before, f"{name}: files changed: {set(after) ^ set(before)}"


def test_invalid_every_scenario_problem_on_its_own_line(tmp_path, capsys):
    path = _write_scenario(
        tmp_path / "many.toml",
        body={"inertia": np.diag([1.0, 1.0, 5.0]).tolist()},
        initial={"rates": [0.1, "x", 0.3]},
        propagation={"method": "rk4", "duration": -1.0, "step": float("inf")},
    )
    rc, _, err = run_cli(["propagate", path, "--out", tmp_path / "x.csv"], capsys)
    assert rc == 2
    lines = err.rstrip("\n").splitlines()
    assert lines[0].startswith("attitude: error: invalid scenario") and "(5 problems)" in lines[0]
    keys = [line.strip().split(":")[0] for line in lines[1:]]
    assert keys == [
        "body.inertia",
        "initial.rates",
        "propagation.method",
        "propagation.duration",
        "propagation.step",
    ]


def test_invalid_method_not_applicable_is_a_user_error(tmp_path, capsys, monkeypatch):
    def refuse(scenario, **overrides):
        raise MethodNotApplicable("method 'exact' needs a torque-free body; this one has a torque")

    monkeypatch.setattr("attitude_lab.propagation.scenarios.scenario.propagate_scenario", refuse)
    out = tmp_path / "x.csv"
    rc, _, err = run_cli(["propagate", "seed_constant_torque", "--out", out], capsys)
    assert rc == 2
    assert (
        err == "attitude: error: method 'exact' needs a torque-free body; this one has a torque\n"
    )
    assert not out.exists() and os.listdir(tmp_path) == []


def test_invalid_exact_method_with_torque(tmp_path, capsys):
    rc, _, err = run_cli(
        ["propagate", "seed_constant_torque", "--method", "exact", "--out", tmp_path / "x.csv"],
        capsys,
    )
    assert rc == 2 and "Traceback" not in err
    assert err == (
        "attitude: error: method 'exact' is the torque-free closed form; this scenario has a "
        "torque: use 'rk45' or 'slewing'\n"
    )
    assert os.listdir(tmp_path) == []


def test_invalid_unwritable_output_directory(tmp_path, capsys, monkeypatch):
    # A permission bit does not stop root (CI runs as root), so the refusal is exercised by
    # making the writability check itself answer "no"; the parent-is-a-file and missing-
    # directory cases of _error_cases fail for every user.
    locked = tmp_path / "locked"
    locked.mkdir()
    asked = []

    def access(path, mode):
        asked.append((Path(path), mode))
        return False

    monkeypatch.setattr(cli.os, "access", access)
    rc, stdout, err = run_cli(["propagate", DEFAULT_PRESET, "--out", locked / "x.csv"], capsys)
    assert rc == 2 and stdout == ""
    assert err == (
        f"attitude: error: --out {locked / 'x.csv'}: the directory {locked} is not writable\n"
    )
    assert asked == [(locked, os.W_OK | os.X_OK)]
    assert os.listdir(locked) == []


# ------------------------------------------------------------------------------------------
# attitude presets / attitude convert
# ------------------------------------------------------------------------------------------


def test_invariant_presets_lists_every_preset(capsys):
    rc, out, _ = run_cli(["presets"], capsys)
    assert rc == 0
    lines = out.splitlines()
    presets = list_presets()
    assert len(lines) == len(presets)
    for line, (name, description) in zip(lines, presets, strict=True):
        assert line.startswith(name) and description in line
    assert lines[0].startswith(DEFAULT_PRESET) and lines[0].endswith("(default)")


def _convert(argv, capsys) -> dict:
    rc, out, err = run_cli(["convert", *argv, "--json"], capsys)
    assert rc == 0, err
    return json.loads(out)


@pytest.mark.parametrize("seed", range(4))
def test_cross_scipy_convert_quaternion(seed, capsys):
    rot = Rotation.random(random_state=seed)
    q = rot.as_quat()
    got = _convert(["--quaternion", *q, "--to-sequence", "321"], capsys)
    assert abs(abs(np.dot(got["quaternion"], q)) - 1.0) < 1e-12
    np.testing.assert_allclose(got["dcm"], rot.as_matrix().T, atol=1e-12)
    np.testing.assert_allclose(got["euler"], rot.as_euler("ZYX", degrees=True), atol=1e-9)
    assert (got["euler_sequence"], got["euler_unit"]) == ("321", "deg")


@pytest.mark.parametrize("sequence", ["123", "313", "231", "121"])
def test_cross_scipy_convert_euler_and_dcm_round_trip(sequence, capsys):
    angles = [25.0, 70.0, -130.0]
    rot = Rotation.from_euler(_scipy_seq(sequence), angles, degrees=True)
    got = _convert(["--euler", *angles, "--sequence", sequence], capsys)
    np.testing.assert_allclose(got["dcm"], rot.as_matrix().T, atol=1e-12)
    np.testing.assert_allclose(got["euler"], angles, atol=1e-9)  # same sequence back
    # DCM in (row by row) -> quaternion and Euler angles out, back to the start.
    back = _convert(["--dcm", *np.ravel(got["dcm"]), "--to-sequence", sequence], capsys)
    assert abs(abs(np.dot(back["quaternion"], rot.as_quat())) - 1.0) < 1e-12
    np.testing.assert_allclose(back["euler"], angles, atol=1e-9)
    rad = _convert(["--euler", *np.radians(angles), "--sequence", sequence, "--radians"], capsys)
    np.testing.assert_allclose(rad["euler"], np.radians(angles), atol=1e-12)
    assert rad["euler_unit"] == "rad"


def test_invariant_convert_text_output(capsys):
    rc, out, _ = run_cli(["convert", "--euler", "0", "0", "90"], capsys)
    assert rc == 0
    assert "quaternion q_BN [x, y, z, w]: [0.000000000000, 0.000000000000, 0.707106781187" in out
    assert "dcm_BN" in out and "Euler angles, sequence 123 [deg]: 0.0000000000" in out


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--quaternion", "0", "0", "0", "2"], "must be a unit quaternion"),
        (["--quaternion", "0", "0", "0", "nan"], "--quaternion: must be finite numbers"),
        (["--dcm", "1", "0", "0", "0", "1", "0", "0", "0", "inf"], "--dcm: must be finite"),
        (["--euler", "1", "inf", "3"], "--euler: must be finite numbers"),
        (["--dcm", "1", "0.2", "0", "0", "1", "0", "0", "0", "1"], "not orthonormal"),
        (["--dcm", "1", "0", "0", "0", "1", "0", "0", "0", "-1"], "improper rotation"),
        (["--euler", "1", "2", "3", "--sequence", "124"], "--sequence 124"),
        (["--euler", "1", "2", "3", "--to-sequence", "12"], "--to-sequence 12"),
        (["--euler", "1", "2"], "expected 3 arguments"),
        (["--euler", "1", "2", "3", "--quaternion", "0", "0", "0", "1"], "not allowed with"),
    ],
)
def test_invalid_convert_inputs(argv, expected, capsys):
    rc, out, err = run_cli(["convert", *argv], capsys)
    assert rc == 2 and out == ""
    assert err.startswith("attitude: error: ") and expected in err and "Traceback" not in err


# ------------------------------------------------------------------------------------------
# attitude view / attitude screenshot (viewer modules replaced by stand-ins)
# ------------------------------------------------------------------------------------------


class _PortInUse(OSError):
    pass


def _fake_app(monkeypatch, behaviour):
    calls = []
    app = types.ModuleType("attitude_lab.viewer.app")
    app.PortInUseError = _PortInUse

    def serve(scenario, *, host="127.0.0.1", port=8080):
        calls.append((scenario, host, port))
        behaviour()

    app.serve = serve
    monkeypatch.setitem(sys.modules, "attitude_lab.viewer.app", app)
    return calls


def test_invariant_view_serves_default_scenario(monkeypatch, capsys):
    calls = _fake_app(monkeypatch, lambda: None)
    rc, _, err = run_cli(["view"], capsys)
    assert rc == 0, err
    ((scenario, host, port),) = calls
    assert scenario.name == DEFAULT_PRESET and (host, port) == ("127.0.0.1", 8080)
    rc, _, _ = run_cli(["view", "dzhanibekov", "--host", "0.0.0.0", "--port", "9000"], capsys)
    assert rc == 0 and calls[1][0].name == "dzhanibekov" and calls[1][1:] == ("0.0.0.0", 9000)


def test_invariant_view_ctrl_c_exits_cleanly(monkeypatch, capsys):
    def interrupt():
        raise KeyboardInterrupt

    _fake_app(monkeypatch, interrupt)
    assert run_cli(["view"], capsys)[0] == 0


@pytest.mark.parametrize(
    "exc",
    [_PortInUse("port 8080 is already in use"), OSError(errno.EADDRINUSE, "Address in use")],
)
def test_invalid_view_busy_port(exc, monkeypatch, capsys):
    def busy():
        raise exc

    _fake_app(monkeypatch, busy)
    rc, _, err = run_cli(["view", "--port", "8080"], capsys)
    assert rc == 2 and err.startswith("attitude: error: cannot serve on 127.0.0.1:8080")
    assert "in use" in err and err.count("\n") == 1


def test_invalid_view_bad_scenario_and_port(monkeypatch, capsys):
    calls = _fake_app(monkeypatch, lambda: None)
    assert run_cli(["view", "no_such_preset"], capsys)[0] == 2
    assert run_cli(["view", "--port", "70000"], capsys)[0] == 2
    assert calls == []


def _fake_screenshot(monkeypatch, behaviour):
    calls = []
    mod = types.ModuleType("attitude_lab.viewer.offline.screenshot")

    class BrowserNotFoundError(RuntimeError):
        pass

    mod.BrowserNotFoundError = BrowserNotFoundError

    def take_screenshot(scenario, *, time, out, width, height, view):
        calls.append((scenario.name, time, Path(out), width, height, view))
        behaviour(BrowserNotFoundError)
        return Path(out)

    mod.take_screenshot = take_screenshot
    monkeypatch.setitem(sys.modules, "attitude_lab.viewer.offline.screenshot", mod)
    return calls


def test_invariant_screenshot_passes_its_arguments(tmp_path, monkeypatch, capsys):
    calls = _fake_screenshot(monkeypatch, lambda cls: None)
    out = tmp_path / "shot.png"
    argv = ["screenshot", "dzhanibekov", "--time", 12.5, "--out", out, "--view", "momentum"]
    rc, stdout, err = run_cli([*argv, "--width", 640, "--height", 480], capsys)
    assert rc == 0, err
    assert calls == [("dzhanibekov", 12.5, out, 640, 480, "momentum")]
    assert f"wrote: {out}" in stdout


def test_invalid_screenshot_errors(tmp_path, monkeypatch, capsys):
    def no_browser(cls):
        raise cls("Chromium is not installed: run 'playwright install chromium'")

    calls = _fake_screenshot(monkeypatch, no_browser)
    out = tmp_path / "shot.png"
    rc, _, err = run_cli(["screenshot", DEFAULT_PRESET, "--time", 1, "--out", out], capsys)
    assert rc == 2 and "Chromium is not installed" in err and err.count("\n") == 1
    n = len(calls)
    for argv, expected in (
        (["--time", 1, "--out", tmp_path / "shot.jpg"], "must end in .png"),
        (["--time", 5000, "--out", out], "--time 5000: must be within"),
        (["--time", "nan", "--out", out], "--time nan"),
    ):
        rc, _, err = run_cli(["screenshot", DEFAULT_PRESET, *argv], capsys)
        assert rc == 2 and expected in err, err
    assert len(calls) == n  # refused before the screenshot tool is called
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------
# The installed entry point, in a fresh process
# ------------------------------------------------------------------------------------------


def _entry_point() -> list[str]:
    exe = Path(sys.executable).with_name("attitude")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "attitude_lab"]


def test_invariant_entry_point_subprocess(tmp_path):
    done = subprocess.run(
        [*_entry_point(), "presets"], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert DEFAULT_PRESET in done.stdout
    done = subprocess.run(
        [*_entry_point(), "propagate", "no_such_preset", "--out", "x.csv"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.startswith("attitude: error: ") and "Traceback" not in done.stderr
    assert os.listdir(tmp_path) == []
    done = subprocess.run(
        [sys.executable, "-m", "attitude_lab", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "usage: attitude" in done.stdout


def test_invariant_propagate_does_not_import_the_viewer_or_dask(tmp_path):
    out = str(tmp_path / "a.csv")
    code = (
        "import sys\n"
        "from attitude_lab.cli.main import main\n"
        f"rc = main(['propagate', 'seed_torque_free', '--duration', '1', '--out', {out!r}])\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in HEAVY or m in VIEWER)\n"
        "print(rc, heavy)\n"
    )
    code = code.replace(
        "HEAVY", "('viser', 'trimesh', 'playwright', 'dask', 'distributed', 'sweeps', 'pyarrow')"
    )
    code = code.replace(
        "VIEWER", "('attitude_lab.viewer.app', 'attitude_lab.viewer.offline.screenshot')"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "0 []"


def test_invariant_cli_module_has_no_heavy_imports():
    assert not hasattr(cli, "viser") and not hasattr(cli, "app")


# ------------------------------------------------------------------------------------------
# attitude sweep / sweep-plot: handed to cli.sweep unparsed
# ------------------------------------------------------------------------------------------


def test_invariant_help_lists_the_sweep_commands(capsys):
    rc, out, _ = run_cli(["--help"], capsys)
    assert rc == 0
    listed = {line.split()[0] for line in out.splitlines() if line.startswith("    ")}
    assert {"propagate", "presets", "convert", "view", "screenshot"} <= listed
    assert {"sweep", "sweep-plot"} <= listed


@pytest.mark.parametrize(
    ("command", "function"), [("sweep", "main_sweep"), ("sweep-plot", "main_sweep_plot")]
)
def test_invariant_sweep_commands_get_exactly_the_arguments_after_their_name(
    command, function, monkeypatch, capsys
):
    import attitude_lab.cli.sweep as sweep_cli

    calls = []

    def fake(argv):
        calls.append(argv)
        return 1  # a sweep stopped part-way: the status must come through unchanged

    monkeypatch.setattr(sweep_cli, function, fake)
    argv = ["file.toml", "--out", "r.parquet", "--workers", "2", "--help", "--", "-x"]
    rc, _, _ = run_cli([command, *argv], capsys)
    assert rc == 1 and calls == [argv]


def test_invariant_sweep_dry_run_and_sweep_help(tmp_path, capsys):
    sweep = ROOT / "examples" / "sweeps" / "seed_dispersion.toml"
    rc, _, err = run_cli(["sweep", sweep, "--out", tmp_path / "r.parquet", "--dry-run"], capsys)
    assert rc == 0, err
    assert "runs in" in err and list(tmp_path.iterdir()) == []  # the plan only, on stderr
    rc, out, _ = run_cli(["sweep", "--help"], capsys)
    assert rc == 0 and out.startswith("usage: attitude sweep")
    rc, out, _ = run_cli(["sweep-plot", "--help"], capsys)
    assert rc == 0 and out.startswith("usage: attitude sweep-plot")


def test_invalid_sweep_commands_one_message_status_2(tmp_path, capsys):
    for argv in (
        ["sweep"],
        ["sweep", tmp_path / "missing.toml", "--out", tmp_path / "r.parquet"],
        ["sweep-plot", tmp_path / "missing.parquet", "--x", "a", "--out", tmp_path / "m.png"],
    ):
        rc, stdout, err = run_cli(argv, capsys)
        assert rc == 2, (argv, err)
        assert err.startswith("attitude: error: ") and err.count("attitude: error:") == 1, err
        assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_invariant_python_dash_m_attitude_runs_a_sweep_subcommand():
    done = subprocess.run(
        [sys.executable, "-m", "attitude_lab", "sweep-plot", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert done.returncode == 0 and done.stdout.startswith("usage: attitude sweep-plot")


def test_invariant_cli_view_choices_are_the_viewers_views():
    """The CLI's --view choices (kept in cli.main so the parser never imports viser) are
    exactly the views the viewer draws."""
    from attitude_lab.viewer.scene.views import VIEWS as SCENE_VIEWS

    from attitude_lab.cli.main import VIEWS

    assert VIEWS == SCENE_VIEWS


def test_invariant_view_share_is_off_unless_asked(monkeypatch, capsys):
    calls = []
    app = types.ModuleType("attitude_lab.viewer.app")
    app.PortInUseError = _PortInUse
    app.serve = lambda scenario, **kwargs: calls.append(kwargs)
    monkeypatch.setitem(sys.modules, "attitude_lab.viewer.app", app)
    assert run_cli(["view"], capsys)[0] == 0
    assert run_cli(["view", "--share"], capsys)[0] == 0
    assert not calls[0].get("share", False) and calls[1]["share"] is True


def test_invariant_view_max_tabs_per_address_is_passed_and_checked(monkeypatch, capsys):
    calls = []
    app = types.ModuleType("attitude_lab.viewer.app")
    app.PortInUseError = _PortInUse
    app.serve = lambda scenario, **kwargs: calls.append(kwargs)
    monkeypatch.setitem(sys.modules, "attitude_lab.viewer.app", app)
    assert run_cli(["view", "--max-tabs-per-address", "60"], capsys)[0] == 0
    assert calls[0]["max_tabs_per_address"] == 60
    for bad in ("0", "-3", "two", "1.5"):
        rc, _out, err = run_cli(["view", "--max-tabs-per-address", bad], capsys)
        assert rc == 2 and "--max-tabs-per-address" in err, err
    assert len(calls) == 1
