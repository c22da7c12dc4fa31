"""The ``attitude`` command: propagate scenarios, convert attitudes, run the viewer and sweeps.

Usage (``attitude --help`` and ``attitude SUBCOMMAND --help`` say more)::

    attitude propagate SCENARIO_OR_PRESET --out FILE.csv|FILE.npz|FILE.aem [--method M]
              [--duration S] [--step S] [--rtol R] [--atol A] [--max-steps N]
              [--euler-sequence 123] [--unwrap] [--ref-frame-a EME2000]
    attitude presets
    attitude convert (--quaternion X Y Z W | --dcm C11 C12 ... C33 | --euler A1 A2 A3)
              [--sequence 123] [--to-sequence 321] [--radians] [--json]
    attitude view [SCENARIO_OR_PRESET] [--host 127.0.0.1] [--port 8080] [--lecturer] [--share]
              [--max-tabs-per-address 32]
    attitude screenshot SCENARIO_OR_PRESET --time T --out shot.png [--width W] [--height H]
              [--view spacecraft|momentum|both|poinsot] [--caption]
    attitude export-html SCENARIO_OR_PRESET --out lesson.html [--fps 25] [--playback-s 20]
    attitude video SCENARIO_OR_PRESET --out run.mp4|run.gif [--fps 30] [--duration-s 20]
              [--speed X] [--view both|spacecraft|momentum|poinsot] [--width W] [--height H]
    attitude sweep SWEEP.toml --out results.parquet [--scheduler ADDRESS] [--workers N]
    attitude sweep-plot results.parquet --x PARAM [--y PARAM] [--color METRIC] --out map.png

Conventions (docs/conventions.md): quaternions ``q_BN = [x, y, z, w]`` scalar last; the DCM is
``dcm_BN`` (inertial to body components), given row by row; Euler sequence ``"ijk"`` means
``C = Rk(a3) Rj(a2) Ri(a1)``, angles in degrees unless ``--radians``. A ``.aem`` output is a
CCSDS Attitude Ephemeris Message (:func:`propagation.io.aem.write_aem`; docs/conventions.md,
section "CCSDS AEM"), its time 0 the scenario's ``[propagation] epoch``.

Every user error (unreadable or invalid scenario, unknown preset, bad output path, a method
that cannot do the scenario, a busy port, no browser, a run over its work limit) prints one
message starting with ``attitude: error:`` to stderr and exits with status 2; output files are
written atomically. Ctrl-C prints ``attitude: interrupted`` and exits with status 130.
The viewer, the screenshot tool and the sweeps are imported only by their subcommands, so
``attitude propagate`` never loads viser or dask. ``sweep`` and ``sweep-plot`` hand the
arguments after their name to :func:`cli.sweep.main_sweep` / :func:`cli.sweep.main_sweep_plot`
(their exit status: 0 done, 1 a sweep stopped part-way, 2 a user error).
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

# Shared with the sweep subcommands (cli.sweep): the one-line error format and arg types.
from attitude_lab.cli.args import CommandParser as _Parser
from attitude_lab.cli.args import bounded_int as _bounded_int
from attitude_lab.cli.args import (  # status 2: every user error
    dangling_symlink,
    parse_or_status,
    usage_error,
)
from attitude_lab.cli.args import number as _number
from attitude_lab.cli.args import positive_float as _positive_float
from attitude_lab.cli.args import whole_number as _whole_number

__all__ = ["main"]

EXIT_OK = 0
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention for Ctrl-C
#: The views of --view: viewer.scene.views.VIEWS, spelled out so that building the parser does not
#: import viser (tests/test_cli.py checks that the two agree).
VIEWS = ("both", "spacecraft", "momentum", "poinsot")
#: Largest --max-steps: propagation.core.limits.MAX_STEPS_LIMIT, spelled out so that building the
#: parser does not import the numerics (tests/test_errors.py checks that the two agree).
MAX_STEPS_LIMIT = 10**12


class CLIError(Exception):
    """A user error: printed as ``attitude: error: <message>``, exit status 2."""


def _error_text(exc: BaseException) -> str:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.scenarios.scenario import ScenarioError

    if isinstance(exc, ScenarioError):
        n = len(exc.problems)
        where = f" {exc.source}" if exc.source else ""
        head = f"invalid scenario{where} ({n} problem{'s' if n != 1 else ''}):"
        return "\n".join([head, *(f"  {p}" for p in exc.problems)])
    return str(exc)


def _load(spec: str) -> Any:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.scenarios.scenario import load_scenario

    return load_scenario(spec)


def _check_output(path_text: str, suffixes: tuple[str, ...], option: str) -> Path:
    """Refuse a bad output path before any work is done: suffix, directory, writability."""
    path = Path(path_text)
    if path.suffix.lower() not in suffixes:
        raise CLIError(f"{option} {path_text}: the file name must end in {' or '.join(suffixes)}")
    dangling = dangling_symlink(path_text, option)
    if dangling is not None:
        raise CLIError(dangling)
    if path.is_dir():
        raise CLIError(f"{option} {path_text}: is a directory, not a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise CLIError(f"{option} {path_text}: the directory {parent} does not exist")
    if not parent.is_dir():
        raise CLIError(f"{option} {path_text}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {path_text}: the directory {parent} is not writable")
    return path


def _check_sequence(sequence: str, option: str) -> str:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.core.conversions import EULER_SEQUENCES

    if sequence not in EULER_SEQUENCES:
        raise CLIError(
            f"{option} {sequence}: unknown Euler sequence; valid: {', '.join(EULER_SEQUENCES)}"
        )
    return sequence


# --------------------------------------------------------------------------------------------
# attitude propagate
# --------------------------------------------------------------------------------------------


def _fmt(x: Any) -> str:
    return f"{x:.6g}" if isinstance(x, float) else str(x)


def _write_aem(out: Path, traj: Any, scenario: Any, *, ref_frame_a: str) -> None:
    """The trajectory as a CCSDS AEM: ``q_BN`` unchanged as ``Q1 Q2 Q3 QC``, A = inertial."""
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.io.aem import write_run_aem

    try:
        write_run_aem(out, scenario, traj, ref_frame_a=ref_frame_a)
    except ValueError as exc:
        # Arguments come from the scenario (name, epoch) or --ref-frame-a: say which file.
        raise CLIError(f"--out {out}: cannot write the AEM: {exc}") from exc


def _cmd_propagate(args: argparse.Namespace) -> int:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.scenarios.scenario import propagate_scenario

    out = _check_output(args.out, (".csv", ".npz", ".aem"), "--out")
    sequence = _check_sequence(args.euler_sequence, "--euler-sequence")
    aem = out.suffix.lower() == ".aem"
    if args.ref_frame_a is not None and not aem:
        raise CLIError(f"--ref-frame-a: only used with an .aem output, not {out.suffix}")
    scenario = _load(args.scenario)
    overrides = {
        name: getattr(args, name)
        for name in ("method", "duration", "step", "rtol", "atol")
        if getattr(args, name) is not None
    }
    if overrides:
        scenario = scenario.replace(**overrides)
    # The kernels refuse at their work limit (max_steps) with a message naming it; a hopeless
    # request is refused at once by the estimate inside propagate.
    traj = propagate_scenario(scenario, max_steps=args.max_steps)
    if aem:
        _write_aem(out, traj, scenario, ref_frame_a=args.ref_frame_a or "EME2000")
    elif out.suffix.lower() == ".csv":
        traj.to_csv(out, sequence=sequence, unwrap=args.unwrap)
    else:
        traj.to_npz(out)

    d = traj.diagnostics
    lines = [
        f"scenario: {scenario.name} ({scenario.source})",
        f"method: {traj.method}; {len(traj)} samples, t = 0 .. {scenario.duration:g} s "
        f"every {scenario.step:g} s",
        f"percent variation T: {_fmt(d.get('percent_variation_T'))} %",
        f"percent variation |h|: {_fmt(d.get('percent_variation_h'))} %",
        f"max quaternion norm error: {_fmt(d.get('max_quat_norm_error'))}",
        f"h_N drift (relative): {_fmt(d.get('h_N_drift'))}",
        f"steps: {d.get('n_steps')}, function evaluations: {d.get('n_fev')}, "
        f"wall time: {_fmt(d.get('wall_time_s'))} s",
    ]
    notes = d.get("notes") or []
    lines += [f"note: {n}" for n in notes]
    lines.append(f"wrote: {out}")
    print("\n".join(lines))
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# attitude presets
# --------------------------------------------------------------------------------------------


def _cmd_presets(args: argparse.Namespace) -> int:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, list_presets

    presets = list_presets()
    width = max((len(n) for n, _ in presets), default=0)
    for name, description in presets:
        mark = " (default)" if name == DEFAULT_PRESET else ""
        print(f"{name:<{width}}  {description}{mark}")
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# attitude convert
# --------------------------------------------------------------------------------------------


def _cmd_convert(args: argparse.Namespace) -> int:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.core.conversions import (
        dcm_to_euler,
        dcm_to_quat,
        quat_to_dcm,
        validate_dcm,
    )
    from attitude_lab.propagation.dispatch import initial_quaternion
    from attitude_lab.propagation.scenarios.scenario import QUATERNION_NORM_TOL

    in_seq = _check_sequence(args.sequence, "--sequence")
    out_seq = _check_sequence(args.to_sequence or args.sequence, "--to-sequence")
    degrees = not args.radians
    unit = "rad" if args.radians else "deg"
    option, values = next(
        (f"--{name}", v)
        for name, v in (("quaternion", args.quaternion), ("dcm", args.dcm), ("euler", args.euler))
        if v is not None
    )
    if not all(math.isfinite(v) for v in values):
        raise CLIError(f"{option}: must be finite numbers, got {values}")
    if args.quaternion is not None:
        norm = math.sqrt(sum(v * v for v in args.quaternion))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise CLIError(
                "--quaternion: must be a unit quaternion x y z w (scalar last), "
                f"got norm {norm:.6g}"
            )
        q = initial_quaternion(q0=args.quaternion)
    elif args.dcm is not None:
        q = dcm_to_quat(validate_dcm(np.reshape(args.dcm, (3, 3)), name="--dcm"))
    else:
        q = initial_quaternion(euler0=args.euler, euler_sequence=in_seq, euler_degrees=degrees)
    dcm = quat_to_dcm(q)
    euler = dcm_to_euler(dcm, sequence=out_seq, degrees=degrees)
    if args.json:
        print(
            json.dumps(
                {
                    "quaternion": q.tolist(),
                    "dcm": dcm.tolist(),
                    "euler": euler.tolist(),
                    "euler_sequence": out_seq,
                    "euler_unit": unit,
                }
            )
        )
        return EXIT_OK
    rows = "\n".join("  [" + ", ".join(f"{v: .12f}" for v in row) + "]" for row in dcm)
    print(
        "quaternion q_BN [x, y, z, w]: ["
        + ", ".join(f"{v:.12f}" for v in q)
        + "]\n"
        + "dcm_BN (inertial to body components):\n"
        + rows
        + f"\nEuler angles, sequence {out_seq} [{unit}]: "
        + ", ".join(f"{v:.10f}" for v in euler)
    )
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# attitude view / attitude screenshot (viewer modules imported lazily)
# --------------------------------------------------------------------------------------------


def _import_optional(module: str, what: str) -> Any:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == module or module.startswith(exc.name + ".")):
            raise CLIError(f"{what} is not available in this build ({module} is missing)") from exc
        raise CLIError(
            f"{what} needs the Python package '{exc.name}', which is not installed"
        ) from exc


def _cmd_view(args: argparse.Namespace) -> int:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET

    link_file = args.lecturer_link_file
    if link_file is not None:
        if not args.lecturer:
            raise CLIError(f"--lecturer-link-file {link_file}: needs --lecturer")
        if link_file != "-" and os.path.lexists(link_file):
            raise CLIError(
                f"--lecturer-link-file {link_file}: already exists; the link is written only "
                "to a new file (remove it or name another)"
            )
        parent = Path(link_file).parent
        if link_file != "-" and not parent.is_dir():
            raise CLIError(
                f"--lecturer-link-file {link_file}: the directory {parent} does not exist"
            )
    scenario = _load(args.scenario or DEFAULT_PRESET)
    app = _import_optional("attitude_lab.viewer.app", "the viewer")
    busy = getattr(app, "PortInUseError", OSError)
    link_error = getattr(app, "LinkFileError", CLIError)
    try:
        extra: dict[str, Any] = {"allow_origins": args.allow_origin} if args.allow_origin else {}
        if args.lecturer:
            extra["lecturer"] = True
        if link_file is not None:
            extra["lecturer_link_file"] = link_file
        if args.share:
            extra["share"] = True
        if args.max_tabs_per_address is not None:
            extra["max_tabs_per_address"] = args.max_tabs_per_address
        app.serve(scenario, host=args.host, port=args.port, **extra)
    except KeyboardInterrupt:
        return EXIT_OK
    except link_error as exc:
        raise CLIError(str(exc)) from exc
    except (busy, OSError) as exc:
        detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        own_message = busy is not OSError and isinstance(exc, busy)  # viewer.app's says it all
        hint = ""
        if not own_message and getattr(exc, "errno", None) == errno.EADDRINUSE:
            hint = " (the port is in use: is another viewer running? choose another --port)"
        raise CLIError(f"cannot serve on {args.host}:{args.port}: {detail}{hint}") from exc
    return EXIT_OK


def _cmd_screenshot(args: argparse.Namespace) -> int:
    out = _check_output(args.out, (".png",), "--out")
    scenario = _load(args.scenario)
    if not (math.isfinite(args.time) and 0.0 <= args.time <= scenario.duration):
        raise CLIError(
            f"--time {args.time:g}: must be within the scenario's 0 .. {scenario.duration:g} s"
        )
    shot = _import_optional("attitude_lab.viewer.offline.screenshot", "the screenshot tool")
    try:
        path = shot.take_screenshot(
            scenario,
            time=args.time,
            out=out,
            width=args.width,
            height=args.height,
            view=args.view,
            # Passed only when asked for: keeps the call the same as before without them.
            **{flag: True for flag in ("caption", "verbose") if getattr(args, flag)},
        )
    except (RuntimeError, OSError) as exc:
        raise CLIError(f"screenshot failed: {exc}") from exc
    print(f"wrote: {path}")
    return EXIT_OK


def _cmd_export_html(args: argparse.Namespace) -> int:
    out = _check_output(args.out, (".html", ".htm"), "--out")
    scenario = _load(args.scenario)
    lesson = _import_optional("attitude_lab.viewer.offline.lesson_page", "the lesson page export")
    bar = _import_optional(
        "attitude_lab.viewer.offline.video", "the lesson page export"
    ).TextProgress("recording")
    try:
        page = lesson.export_lesson_page(
            scenario,
            out=out,
            fps=args.fps,
            playback_s=args.playback_s,
            view=args.view,
            hidden=args.hide or (),
            progress=bar,
        )
    except (RuntimeError, OSError) as exc:
        raise CLIError(f"export-html failed: {exc}") from exc
    finally:
        bar.close()
    print(
        f"wrote: {page.path} ({page.size_bytes / 1e6:.2f} MB; {page.frames} frames at "
        f"{page.fps:g} fps, {page.playback_s:g} s a pass, {page.speed:g}x real time)"
    )
    return EXIT_OK


def _cmd_video(args: argparse.Namespace) -> int:
    out = _check_output(args.out, (".mp4", ".gif"), "--out")
    if out.suffix.lower() == ".mp4":
        for option, value in (("--width", args.width), ("--height", args.height)):
            if value % 2:
                raise CLIError(f"{option} {value}: must be even for an .mp4 (H.264, 4:2:0)")
    scenario = _load(args.scenario)
    video = _import_optional("attitude_lab.viewer.offline.video", "the video export")
    bar = video.TextProgress("rendering")
    try:
        result = video.render_video(
            scenario,
            out=out,
            fps=args.fps,
            duration_s=args.duration_s,
            speed=args.speed,
            view=args.view,
            width=args.width,
            height=args.height,
            caption=args.caption,
            progress=bar,
            verbose=args.verbose,
        )
    except (RuntimeError, OSError) as exc:
        raise CLIError(f"video failed: {exc}") from exc
    finally:
        bar.close()
    print(
        f"wrote: {result.path} ({result.size_bytes / 1e6:.2f} MB; {result.frames} frames of "
        f"{result.width}x{result.height} at {result.fps:g} fps, {result.speed:g}x real time; "
        f"rendered in {result.render_s:.0f} s)"
    )
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# attitude sweep / attitude sweep-plot (cli.sweep, imported lazily: dask only here)
# --------------------------------------------------------------------------------------------

#: Subcommand -> the function of :mod:`cli.sweep` that takes the arguments after its name.
_SWEEP_COMMANDS = {"sweep": "main_sweep", "sweep-plot": "main_sweep_plot"}


def _run_sweeps(command: str, argv: Sequence[str]) -> int:
    sweeps_cli = _import_optional("attitude_lab.cli.sweep", f"attitude {command}")
    status: int = getattr(sweeps_cli, _SWEEP_COMMANDS[command])(list(argv))
    return status


def _cmd_sweeps(args: argparse.Namespace) -> int:
    return _run_sweeps(args.command, args.args)


# --------------------------------------------------------------------------------------------
# Parser and entry point
# --------------------------------------------------------------------------------------------


def _port(text: str) -> int:
    port = _whole_number(text)
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0 .. 65535, got {port}")
    return port


def _tab_count(text: str) -> int:
    try:
        count = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 1 <= count <= 100_000:
        raise argparse.ArgumentTypeError(f"must be 1 .. 100000, got {count}")
    return count


def _origin(text: str) -> str:
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.viewer.server.security import normalize_origin

    try:
        return normalize_origin(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--allow-origin: ")) from None


def _pixels(text: str) -> int:
    n = _whole_number(text)
    if not 16 <= n <= 4096:
        raise argparse.ArgumentTypeError(f"must be 16 .. 4096 pixels, got {n}")
    return n


# The options several subcommands share, written once so that their spelling, checks and
# help stay the same everywhere.
_SCENARIO_HELP = "a scenario .toml file or a preset name (see 'attitude presets')"


def _add_scenario_and_out(p: argparse.ArgumentParser, out_help: str) -> None:
    p.add_argument("scenario", metavar="SCENARIO_OR_PRESET", help=_SCENARIO_HELP)
    p.add_argument("--out", required=True, metavar="FILE", help=out_help)


def _add_positive(
    p: argparse.ArgumentParser,
    option: str,
    help: str,
    *,
    default: float | None = None,
    metavar: str | None = None,
) -> None:
    p.add_argument(option, type=_positive_float, default=default, metavar=metavar, help=help)


def _add_view(p: argparse.ArgumentParser, verb: str) -> None:
    p.add_argument(
        "--view",
        choices=VIEWS,
        default="both",
        help=f"which scene to {verb} (default both; poinsot: Poinsot's construction)",
    )


def _add_size(p: argparse.ArgumentParser) -> None:
    p.add_argument("--width", type=_pixels, default=1280, help="pixels (default 1280)")
    p.add_argument("--height", type=_pixels, default=720, help="pixels (default 720)")


def _add_caption_and_verbose(p: argparse.ArgumentParser, where: str) -> None:
    p.add_argument(
        "--caption",
        action="store_true",
        help=f"write the scenario, method, time, T and |h| {where}",
    )
    p.add_argument(
        "--verbose", action="store_true", help="also show the viser server's own messages"
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``attitude`` parser: propagate, presets, convert, view, screenshot, export-html,
    video, sweep, sweep-plot."""
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.methods.registry import METHODS

    parser = _Parser(
        prog="attitude",
        description="Spacecraft attitude propagation and a browser-based rigid-body rotation lab.",
        epilog="Quaternions are q_BN = [x, y, z, w] (scalar last); DCMs map inertial to body "
        "components; SI units, angles in degrees unless stated.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "propagate",
        help="propagate a scenario and write its time series (.csv, .npz or .aem)",
        description="Propagate a scenario and write t, q, omega, Euler angles, h and T to a "
        ".csv table, every array to a .npz archive, or q_BN to a CCSDS Attitude Ephemeris "
        "Message (.aem, KVN, ADM 2.0; time 0 is the scenario's [propagation] epoch), then "
        "print the diagnostics.",
    )
    _add_scenario_and_out(p, "output file, .csv, .npz or .aem (CCSDS AEM)")
    p.add_argument("--method", choices=list(METHODS), help="override the scenario's method")
    for option, metavar, what in (
        ("--duration", "S", "duration [s]"),
        ("--step", "S", "output step [s]"),
        ("--rtol", "R", "rtol"),
        ("--atol", "A", "atol"),
    ):
        _add_positive(p, option, f"override {what}", metavar=metavar)
    p.add_argument(
        "--max-steps",
        type=_bounded_int(MAX_STEPS_LIMIT),
        metavar="N",
        help="work limit: integrator steps / increments / evaluations, at most 1e12 (default: "
        "the method's, 20 million for rk45, about 4 s)",
    )
    p.add_argument(
        "--euler-sequence",
        default="123",
        metavar="SEQ",
        help="Euler sequence of the CSV's phi/theta/psi columns (default 123)",
    )
    p.add_argument(
        "--unwrap", action="store_true", help="unwrap the CSV's Euler angles (no 360 deg jumps)"
    )
    p.add_argument(
        "--ref-frame-a",
        type=str.upper,
        metavar="FRAME",
        help="the AEM's REF_FRAME_A, the inertial frame N of q_BN (default EME2000; e.g. ICRF)",
    )
    p.set_defaults(func=_cmd_propagate)

    p = sub.add_parser("presets", help="list the built-in scenarios")
    p.set_defaults(func=_cmd_presets)

    p = sub.add_parser(
        "convert",
        help="convert an attitude between quaternion, DCM and Euler angles",
        description="Print the quaternion q_BN, the DCM dcm_BN and the Euler angles of one "
        "attitude given as a quaternion, a DCM (9 numbers, row by row) or Euler angles.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--quaternion", nargs=4, type=_number, metavar=("X", "Y", "Z", "W"))
    g.add_argument("--dcm", nargs=9, type=_number, metavar="C", help="dcm_BN row by row")
    g.add_argument("--euler", nargs=3, type=_number, metavar=("A1", "A2", "A3"))
    p.add_argument("--sequence", default="123", help="Euler sequence of --euler (default 123)")
    p.add_argument(
        "--to-sequence", help="Euler sequence of the output angles (default: --sequence)"
    )
    p.add_argument("--radians", action="store_true", help="Euler angles in radians, not degrees")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser(
        "view",
        help="open the interactive viewer in the browser",
        description="Serve the interactive viewer (press Ctrl-C to stop). By default it "
        "listens on 127.0.0.1 (this computer only); use --host 0.0.0.0 to share it on your "
        "network.",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        metavar="SCENARIO_OR_PRESET",
        help=_SCENARIO_HELP + " (default: seed_torque_free)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; 0.0.0.0 shares on your network)",
    )
    p.add_argument("--port", type=_port, default=8080, help="port (default 8080)")
    p.add_argument(
        "--allow-origin",
        action="append",
        type=_origin,
        metavar="ORIGIN",
        help="also accept browser connections from pages at ORIGIN, e.g. "
        "https://lab.example.org (a reverse proxy); repeatable. By default only the "
        "server's own address is accepted",
    )
    p.add_argument(
        "--lecturer",
        action="store_true",
        help="print a one-time lecturer link: the tab that opens it can broadcast its "
        "scenario, time and view to students' tabs (see docs/cli.md, Lecturer broadcast)",
    )
    p.add_argument(
        "--lecturer-link-file",
        metavar="PATH",
        help="with --lecturer: write the link to PATH, a new file only you can read, instead "
        "of printing it; '-' prints it even when stdout is not a terminal (by default a "
        "redirected stdout gets the file's path, the file in your runtime directory)",
    )
    p.add_argument(
        "--share",
        action="store_true",
        help="open viser's public share tunnel: a URL on viser's share host that anyone on "
        "the internet can open (expires after 24 hours). Off by default; then a tab's "
        "request for one is refused",
    )
    p.add_argument(
        "--max-tabs-per-address",
        type=_tab_count,
        default=None,
        metavar="N",
        help="most tabs open at once from one client address, this computer's included "
        "(default 32; a class behind one NAT address shares it); one more gets HTTP 429 "
        "and a page saying so",
    )
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "screenshot",
        help="render the viewer at one time to a PNG (headless browser)",
    )
    p.add_argument("scenario", metavar="SCENARIO_OR_PRESET", help=_SCENARIO_HELP)
    p.add_argument("--time", type=_number, required=True, metavar="T", help="time [s]")
    p.add_argument("--out", required=True, metavar="FILE", help="output .png")
    _add_size(p)
    _add_view(p, "capture")
    _add_caption_and_verbose(p, "in the lower left corner")
    p.set_defaults(func=_cmd_screenshot)

    p = sub.add_parser(
        "export-html",
        help="write a standalone HTML lesson page that plays the animation offline",
        description="Record the scene (both views, the h_B path, a caption with the scenario, "
        "method, time, T and |h|) and its poses at the display rate into one self-contained "
        ".html file: it plays in a browser from file://, with no server and no network.",
    )
    _add_scenario_and_out(p, "output .html")
    _add_positive(p, "--fps", "frames per second (default 25)", default=25.0)
    _add_positive(
        p,
        "--playback-s",
        "wall-clock seconds one pass of the whole run takes (default 20)",
        default=20.0,
        metavar="S",
    )
    _add_view(p, "show")
    p.add_argument(
        "--hide",
        action="append",
        metavar="ELEMENT",
        help="leave a scene element out, e.g. separatrices or labels (repeatable)",
    )
    p.set_defaults(func=_cmd_export_html)

    p = sub.add_parser(
        "video",
        help="render the animation to an .mp4 or .gif (headless browser)",
        description="Render frames headless (the renderer of 'attitude screenshot') and encode "
        "them: .mp4 (H.264 through imageio-ffmpeg's bundled ffmpeg) or .gif (Pillow). Without "
        "--speed the video spans the whole run.",
    )
    _add_scenario_and_out(p, "output .mp4 or .gif")
    _add_positive(p, "--fps", "frames per second (default 30)", default=30.0)
    _add_positive(
        p, "--duration-s", "length of the video [s] (default 20)", default=20.0, metavar="S"
    )
    _add_positive(
        p,
        "--speed",
        "simulated seconds per video second (default: the whole run in --duration-s)",
        metavar="X",
    )
    _add_view(p, "render")
    _add_size(p)
    _add_caption_and_verbose(p, "on every frame")
    p.set_defaults(func=_cmd_video)

    # Listed here for 'attitude --help'; main() hands their arguments to cli.sweep unparsed,
    # so 'attitude sweep --help' is the sweeps parser's own help.
    for name, text in (
        ("sweep", "run a parameter sweep or Monte Carlo dispersion on Dask (Parquet results)"),
        ("sweep-plot", "draw a stability map or histogram of sweep results (PNG)"),
    ):
        p = sub.add_parser(name, help=text, add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)
        p.set_defaults(func=_cmd_sweeps)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``attitude`` command with ``argv`` (default ``sys.argv[1:]``); return the status."""
    # lazy: each subcommand imports only what it runs (start-up of `attitude`)
    from attitude_lab.propagation.methods.base import MethodNotApplicable
    from attitude_lab.propagation.scenarios.scenario import ScenarioError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _SWEEP_COMMANDS:
        # Exactly the arguments after the subcommand, options included, for cli.sweep.
        args = argparse.Namespace(command=argv[0], args=argv[1:], func=_cmd_sweeps)
    else:
        parsed = parse_or_status(build_parser(), argv)  # --help: 0; a usage error: 2, printed
        if isinstance(parsed, int):
            return parsed
        args = parsed
    try:
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C: no traceback; atomic writes removed their .part file
        print("attitude: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (CLIError, ScenarioError, MethodNotApplicable) as exc:
        message = _error_text(exc)
    except ValueError as exc:  # the project's rule: bad input raises ValueError naming it
        message = str(exc)
    except OSError as exc:  # e.g. the output disappeared or filled up while writing
        where = f" {exc.filename}" if exc.filename else ""
        message = f"cannot write{where}: {exc.strerror or exc}"
    return usage_error(message)


if __name__ == "__main__":
    raise SystemExit(main())
