"""Scenario files: a rigid body, its initial state and a propagation request, in TOML.

A scenario is everything :func:`propagation.dispatch.propagate` needs, written down in a
file a person can read and edit (or picked from the presets shipped in
``propagation/scenarios/presets/``). Loading validates every key and reports *every* problem found,
each
naming its key, in one :class:`ScenarioError`.

Conventions (docs/conventions.md): quaternions ``q_BN = [x, y, z, w]`` (scalar last, Hamilton);
``dcm`` is ``dcm_BN`` (inertial to body components); Euler angles follow
``C = Rk(a3) Rj(a2) Ri(a1)`` for sequence ``"ijk"`` and are given in degrees (``euler_deg``);
rates are body rates in rad/s (``rates``) or deg/s (``rates_deg_s``); SI units otherwise.

Schema (every key below; anything else is reported as an unknown key)::

    name = "..."                 # optional, defaults to the file stem / preset name
    description = "..."          # optional
    [body]                       # exactly one of inertia / principal_moments
    inertia = [[I11, I12, I13], [I12, I22, I23], [I13, I23, I33]]   # kg m^2, body axes
    principal_moments = [I1, I2, I3]                                # kg m^2
    principal_axes_euler_deg = [a1, a2, a3]  # optional, with principal_moments: attitude of
    principal_axes_sequence = "123"          #   the principal frame P relative to B (dcm_PB)
    [initial]                    # exactly one of quaternion / dcm / euler_deg
    quaternion = [x, y, z, w]    # q_BN, scalar last (unit norm within 1e-2; normalised)
    dcm = [[...], [...], [...]]  # dcm_BN, orthonormal within 1e-6
    euler_deg = [a1, a2, a3]     # degrees, sequence below
    euler_sequence = "123"       # only with euler_deg; any of the 12 sequences
    sensor_to_body = [[...], [...], [...]]   # optional C_sensor->body (Vincenzi sec. 3)
    rates = [wx, wy, wz]         # rad/s, body frame; or rates_deg_s = [...] (deg/s)
                                 #   (optional with [kinematics]: the profile's omega_B(0))
    [torque]
    body = [Mx, My, Mz]          # N m, constant, body frame (omit for torque-free)
    [propagation]
    method = "rk45"              # a key of propagation.methods.registry.METHODS (default "rk45")
    duration = 1000.0            # s, > 0
    step = 0.1                   # output interval, s, 0 < step <= duration
    rtol = 1e-12                 # optional; omitted = the method's documented default
    atol = 1e-12                 # optional
    epoch = "2000-01-01T12:00:00"  # optional: time 0, ISO 8601 UTC (a TOML datetime, naive or
                                 #   UTC, also works); default propagation.io.aem.DEFAULT_EPOCH
    [propagation.options]        # optional keywords of the method's run()
    [kinematics]                 # optional: a prescribed rate history omega_B(t)
    profile = "..."              # validated by
    propagation.scenarios.rate_profiles.profile_from_mapping
    [dissipation]                # optional: internal energy dissipation (quasi-rigid body)
    rate = 0.0                   # lambda [1/(N m s) = s/(kg m^2)], finite, >= 0; 0 = rigid
    [lesson]                     # optional: the lesson the viewer's Lesson panel shows
    title = "..."                # optional, one line
    text = '''...'''             # markdown: what to look at (required)
    question = "..."             # markdown (required)
    answer = '''...'''           # markdown (required)

With ``[dissipation] rate = lambda > 0`` the body is quasi-rigid
(:mod:`propagation.methods.dissipation`:
``omega = I^-1 h_B + lambda h_B x I^-1 h_B``, ``h_N`` fixed, ``dT/dt = -lambda |h x w|^2``),
integrated by the rigid body's compiled kernels (methods ``dop853``, ``rk45``) or scipy's
RK45 (``scipy-rk45``); other methods, a torque, ``[kinematics]`` and method options are refused with
the rule. ``initial.rates`` stays the body rate at time 0 (the initial momentum ``h_B0``
solves ``rates = I^-1 h + lambda h x I^-1 h``). The ``[lesson]`` table
(:mod:`propagation.scenarios.lessons`) lives in the scenario file itself rather than in a sibling
file,
so an uploaded or downloaded scenario keeps its lesson.

With ``sensor_to_body`` the attitude given is that of a sensor frame S, and the body attitude
is ``dcm_BN = C_sensor->body @ dcm_SN`` (Vincenzi sec. 3,
:func:`propagation.dispatch.initial_quaternion`). With ``[kinematics]`` the rates are
prescribed rather than integrated from Euler's equations (``rate_profiles.propagate_prescribed``
follows them with the scenario's method): ``initial.rates`` may be omitted and is then the
profile's ``omega_B(0)`` (given rates must agree with it), ``[torque]`` is refused, and the
profile's keys, the body (e.g. an axisymmetric profile needs an axisymmetric body), the method
and its options are checked at load time by ``propagation.scenarios.rate_profiles``.

Shipped presets (``propagation/scenarios/presets/*.toml``, each commented with its physics and
sources):
``seed_torque_free`` (the default, Vincenzi sec. 3), ``seed_constant_torque`` (section 4),
``dzhanibekov`` (with a ``[lesson]``), ``axisymmetric_spinner``, ``patera_table2_case3``
(Patera Table 2) and ``pure_coning`` (Patera sec. 5, eqs. 49-51); and the lesson presets
``lesson_*`` (each with a ``[lesson]``): spins about the major, intermediate and minor axes,
the two sides of the separatrix, prolate and oblate axisymmetric bodies, Explorer 1's
dissipation, and the constant-torque and coning cases of the two source documents.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import difflib
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import SimpleNamespace
from typing import Any, TypeGuard

import numpy as np
import tomli_w
from attitude_lab.propagation.core.conversions import EULER_SEQUENCES, euler_to_dcm, validate_dcm
from attitude_lab.propagation.core.dynamics import validate_inertia
from attitude_lab.propagation.core.limits import MAX_RTOL, CancelToken, WorkEstimate
from attitude_lab.propagation.core.quaternion import UNIT_NORM_TOL
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import (
    MAX_MAGNITUDE,
    MIN_TOLERANCE,
    estimate_work,
    initial_quaternion,
    magnitude_problems,
    method_options,
    run_problem,
)
from attitude_lab.propagation.io import toml_guard
from attitude_lab.propagation.io.aem import DEFAULT_EPOCH, CcsdsTime, parse_epoch
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.methods.dissipation import (
    dissipation_problems,
    estimate_dissipative_work,
)
from attitude_lab.propagation.methods.registry import METHODS
from attitude_lab.propagation.scenarios import rate_profiles
from attitude_lab.propagation.scenarios.lessons import LESSON_KEYS, Lesson, check_lesson
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_PRESET",
    "InitialAttitude",
    "Scenario",
    "ScenarioError",
    "check_number",
    "estimate_scenario_work",
    "is_number",
    "list_presets",
    "load_scenario",
    "load_scenario_text",
    "preset_text",
    "propagate_scenario",
    "type_name",
    "unknown_keys",
]

#: The app's default scenario: Vincenzi's torque-free case.
DEFAULT_PRESET = "seed_torque_free"

#: An initial quaternion whose norm differs from 1 by more than this is refused (a typo, or a
#: scalar-first quaternion with a scale); within it the quaternion is normalised.
QUATERNION_NORM_TOL = UNIT_NORM_TOL

_PRESET_PACKAGE = "attitude_lab.propagation.scenarios.presets"
_PRESET_NAME = re.compile(r"^[A-Za-z0-9_]+$")

# Allowed keys of each table (``None``: a table whose contents are checked elsewhere).
_SCHEMA: dict[str, Any] = {
    "name": "value",
    "description": "value",
    "body": {"inertia", "principal_moments", "principal_axes_euler_deg", "principal_axes_sequence"},
    "initial": {
        "quaternion",
        "dcm",
        "euler_deg",
        "euler_sequence",
        "sensor_to_body",
        "rates",
        "rates_deg_s",
    },
    "torque": {"body"},
    "propagation": {"method", "duration", "step", "rtol", "atol", "epoch", "options"},
    "kinematics": None,
    "dissipation": {"rate"},
    "lesson": set(LESSON_KEYS),
}

# Scenario field -> the TOML key a problem with it is reported under.
_FIELD_KEYS = {
    "name": "name",
    "description": "description",
    "inertia_B": "body.inertia",
    "q0": "initial.quaternion",
    "initial_attitude": "initial",
    "omega0_B": "initial.rates",
    "torque_B": "torque.body",
    "method": "propagation.method",
    "duration": "propagation.duration",
    "step": "propagation.step",
    "rtol": "propagation.rtol",
    "atol": "propagation.atol",
    "epoch": "propagation.epoch",
    "options": "propagation.options",
    "kinematics": "kinematics",
    "source": "source",
    "dissipation": "dissipation.rate",
    "lesson": "lesson",
}


class ScenarioError(ValueError):
    """A scenario that cannot be used, with every problem found.

    ``problems`` is a list of strings, each starting with the key it concerns, e.g.
    ``"body.inertia: must be positive definite; ..."`` or
    ``"propagation.step: must be > 0, got -1"``. ``source`` names the file or preset.
    """

    def __init__(self, problems: list[str], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        where = f" {source}" if source else ""
        n = len(self.problems)
        head = f"invalid scenario{where} ({n} problem{'s' if n != 1 else ''}):"
        super().__init__("\n  ".join([head, *self.problems]))


# --------------------------------------------------------------------------------------------
# Value checkers: each appends "key: rule, got value" to ``problems`` and returns None on error.
# --------------------------------------------------------------------------------------------


def _show(value: Any) -> str:
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 80 else text[:77] + "..."


def type_name(value: Any) -> str:
    """How a TOML value's type reads in a message ("a string", "a table", ...)."""
    return {str: "a string", bool: "a boolean", dict: "a table", list: "a list"}.get(
        type(value), type(value).__name__
    )


def _rekey(message: str, key: str) -> str:
    """``"key must be ..."`` (a ValueError from a lower layer) -> ``"key: must be ..."``."""
    if message.startswith(key):
        rest = message[len(key) :]
        if rest[:1] in (".", "["):  # already names a sub-key, e.g. "kinematics.theta_deg: ..."
            return message
        rest = rest.removeprefix("()").lstrip()  # validate_dcm writes "name()" for one matrix
        if rest.startswith(":"):
            rest = rest[1:].lstrip()
        return f"{key}: {rest}"
    return f"{key}: {message}"


def is_number(x: Any) -> bool:
    """True for an int or float (numpy's too), never for a boolean."""
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(
        x, bool | np.bool_
    )


def _numeric_array(value: Any) -> NDArray[np.float64] | None:
    """``value`` as a float array if it is a (nested) list/array of numbers only, else None."""
    if isinstance(value, np.ndarray):
        return value.astype(float) if value.dtype.kind in "iuf" else None
    if is_number(value):
        return np.asarray(float(value))
    if isinstance(value, list | tuple):
        parts = [_numeric_array(v) for v in value]
        if any(p is None for p in parts):
            return None
        try:
            return np.array(parts, dtype=float)
        except ValueError:  # ragged nesting
            return None
    return None


def check_number(
    value: Any, key: str, problems: list[str], *, positive: bool = False
) -> float | None:
    """``value`` as a finite float (> 0 if ``positive``), else a problem naming ``key``."""
    if not is_number(value):
        problems.append(f"{key}: must be a number, got {type_name(value)} {_show(value)}")
        return None
    x = float(value)
    if not math.isfinite(x):
        problems.append(f"{key}: must be finite, got {_show(value)}")
        return None
    if positive and x <= 0.0:
        problems.append(f"{key}: must be > 0, got {_show(value)}")
        return None
    return x


def _array(
    value: Any, key: str, shape: tuple[int, ...], problems: list[str]
) -> NDArray[np.float64] | None:
    what = f"a list of {shape[0]} numbers" if len(shape) == 1 else "a 3x3 matrix (3 lists of 3)"
    arr = _numeric_array(value)
    if arr is None:
        problems.append(f"{key}: must be {what}, got {type_name(value)} {_show(value)}")
        return None
    if arr.shape != shape:
        problems.append(f"{key}: must be {what}, got shape {arr.shape}: {_show(value)}")
        return None
    if not np.all(np.isfinite(arr)):
        problems.append(f"{key}: must be finite numbers, got {_show(value)}")
        return None
    return arr


def _string(value: Any, key: str, problems: list[str]) -> str | None:
    if not isinstance(value, str):
        problems.append(f"{key}: must be a string, got {type_name(value)} {_show(value)}")
        return None
    return value


def _sequence(value: Any, key: str, problems: list[str]) -> str | None:
    if is_number(value):
        problems.append(f'{key}: must be a string such as "123" (in quotes), got {_show(value)}')
        return None
    seq = _string(value, key, problems)
    if seq is not None and seq not in EULER_SEQUENCES:
        problems.append(
            f"{key}: unknown Euler sequence {seq!r}; valid: {', '.join(EULER_SEQUENCES)}"
        )
        return None
    return seq


def _inertia(value: NDArray[np.float64], key: str, problems: list[str]) -> NDArray | None:
    try:
        return validate_inertia(value, name=key)
    except ValueError as exc:
        problems.append(_rekey(str(exc), key))
        return None


def _rotation(value: Any, key: str, problems: list[str]) -> NDArray[np.float64] | None:
    arr = _array(value, key, (3, 3), problems)
    if arr is None:
        return None
    try:
        return validate_dcm(arr, name=key)
    except ValueError as exc:
        problems.append(_rekey(str(exc), key))
        return None


def _non_finite_paths(value: Any, key: str) -> list[str]:
    """Keys of the NaN/inf numbers nested in a free-form table (options, kinematics)."""
    if isinstance(value, Mapping):
        return [p for k, v in value.items() for p in _non_finite_paths(v, f"{key}.{k}")]
    if isinstance(value, list | tuple):
        return [p for i, v in enumerate(value) for p in _non_finite_paths(v, f"{key}[{i}]")]
    if isinstance(value, float) and not math.isfinite(value):
        return [f"{key}: must be finite, got {value!r}"]
    return []


def _plain(value: Any) -> Any:
    """A deep copy of a free-form table with numpy scalars/arrays turned into Python values."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _check_options(value: Any, problems: list[str]) -> dict[str, Any] | None:
    key = "propagation.options"
    if not isinstance(value, Mapping):
        problems.append(f"{key}: must be a table of method keywords, got {type_name(value)}")
        return None
    bad = _non_finite_paths(value, key)
    problems.extend(bad)
    return None if bad else _plain(value)


def _check_kinematics(
    value: Any,
    problems: list[str],
    *,
    inertia: NDArray[np.float64] | None = None,
    method: Any = None,
    options: Any = None,
) -> tuple[dict[str, Any] | None, Any]:
    """Check ``[kinematics]``; return ``(mapping, profile)`` (``profile`` None if unavailable).

    The table needs a string ``profile``; its other keys are checked by
    :func:`propagation.scenarios.rate_profiles.profile_from_mapping`, and then also the body
    (``inertia``: e.g. an axisymmetric profile needs an axisymmetric body), the
    method and its options (``rate_profiles.PRESCRIBED_METHODS``).
    """
    key = "kinematics"
    if not isinstance(value, Mapping):
        problems.append(f"{key}: must be a table ([kinematics] with a profile key)")
        return None, None
    n_before = len(problems)
    if "profile" not in value:
        problems.append(f"{key}.profile: required (the name of a prescribed rate profile)")
    else:
        _string(value["profile"], f"{key}.profile", problems)
    problems.extend(_non_finite_paths(value, key))
    if len(problems) > n_before:
        return None, None
    mapping = _plain(value)
    try:
        profile = rate_profiles.profile_from_mapping(dict(mapping), where=key)
        if inertia is not None and hasattr(profile, "with_inertia"):
            profile = profile.with_inertia(inertia)
    except (ValueError, TypeError) as exc:
        problems.append(_rekey(str(exc), key))
        return None, None
    allowed = rate_profiles.PRESCRIBED_METHODS
    if isinstance(method, str) and method in METHODS:
        if method not in allowed:
            problems.append(
                f"propagation.method: {method!r} cannot follow a prescribed rate history "
                f"([kinematics]); choose one of: {', '.join(allowed)}"
            )
        elif isinstance(options, Mapping):
            for name in sorted(set(options) - set(allowed[method])):
                problems.append(
                    f"propagation.options.{name}: not an option of method {method!r} for a "
                    f"prescribed rate history (accepted: {', '.join(sorted(allowed[method]))})"
                )
    return mapping, profile


def _profile_rates(profile: Any) -> NDArray[np.float64] | None:
    """The profile's ``omega_B`` (3,) at the epoch ``t = 0`` [rad/s], if it can say."""
    omega_fn = getattr(profile, "omega_B", None)
    if not callable(omega_fn):
        return None
    w = np.asarray(omega_fn(np.array([0.0])), dtype=float).reshape(-1)
    return w if w.shape == (3,) and np.all(np.isfinite(w)) else None


# --------------------------------------------------------------------------------------------
# The initial attitude as given, and the scenario
# --------------------------------------------------------------------------------------------


def _tuplify(arr: Any) -> Any:
    a = np.asarray(arr, dtype=float)
    return tuple(float(x) for x in a) if a.ndim == 1 else tuple(_tuplify(r) for r in a)


# Attitude kind -> (its key in [initial], the shape of its values).
_ATTITUDE_KEYS = {
    "quaternion": ("initial.quaternion", (4,)),
    "dcm": ("initial.dcm", (3, 3)),
    "euler": ("initial.euler_deg", (3,)),
}


@dataclass(frozen=True)
class InitialAttitude:
    """The initial attitude exactly as the file gave it, kept so a scenario file round-trips.

    kind : ``"quaternion"`` (values ``[x, y, z, w]`` of ``q_BN``), ``"dcm"`` (values the 3x3
        ``dcm_BN``) or ``"euler"`` (values ``[a1, a2, a3]`` in degrees of ``euler_sequence``).
    sensor_to_body : optional 3x3 ``C_sensor->body``; the attitude given is then the sensor
        frame's (Vincenzi sec. 3).
    Values are stored as (nested) tuples of floats.
    """

    kind: str
    values: tuple
    euler_sequence: str = "123"
    sensor_to_body: tuple | None = None

    def __post_init__(self) -> None:
        if self.kind not in _ATTITUDE_KEYS:
            raise ScenarioError([f"initial: unknown attitude kind {self.kind!r}"])
        # Only what storing needs (numbers, not nested unevenly); the values' rules (shape,
        # unit norm, orthonormality, ...) are checked once, by _check, where the Scenario is
        # validated.
        problems: list[str] = []
        given = [(self.values, *_ATTITUDE_KEYS[self.kind])]
        if self.sensor_to_body is not None:
            given.append((self.sensor_to_body, "initial.sensor_to_body", (3, 3)))
        for value, key, shape in given:
            arr = _numeric_array(value)
            if arr is None or arr.ndim == 0:
                _array(value, key, shape, problems)  # reports it: not a list of numbers
        if problems:
            raise ScenarioError(problems)
        object.__setattr__(self, "values", _tuplify(self.values))
        if self.sensor_to_body is not None:
            object.__setattr__(self, "sensor_to_body", _tuplify(self.sensor_to_body))

    @classmethod
    def from_quaternion(cls, q: ArrayLike) -> InitialAttitude:
        """The spec of a plain ``q_BN`` (what :meth:`Scenario.replace` uses for a new ``q0``)."""
        return cls("quaternion", _tuplify(q))

    def quaternion(self) -> NDArray[np.float64]:
        """The body attitude ``q_BN`` (4,) this spec describes (``ScenarioError`` if invalid)."""
        problems: list[str] = []
        q = self.check(problems)
        if q is None:
            raise ScenarioError(problems)
        return q

    def check(self, problems: list[str]) -> NDArray[np.float64] | None:
        """``q_BN`` (4,) of this spec, or None with what is wrong appended to ``problems``."""
        n_before = len(problems)
        q0 = dcm0 = euler0 = c_bs = None
        if self.kind == "quaternion":
            q0 = _array(list(self.values), "initial.quaternion", (4,), problems)
            if q0 is not None and float(np.max(np.abs(q0))) > MAX_MAGNITUDE:
                problems.append(
                    "initial.quaternion: components too large (largest "
                    f"{float(np.max(np.abs(q0))):.3g}): the norm overflows a float; must be a "
                    "unit quaternion [x, y, z, w] (scalar last)"
                )
            elif q0 is not None:
                norm = float(np.linalg.norm(q0))
                if abs(norm - 1.0) > QUATERNION_NORM_TOL:
                    problems.append(
                        f"initial.quaternion: must be a unit quaternion [x, y, z, w] (scalar "
                        f"last), got norm {norm:.6g}"
                    )
        elif self.kind == "dcm":
            dcm0 = _rotation([list(r) for r in self.values], "initial.dcm", problems)
        else:
            euler0 = _array(list(self.values), "initial.euler_deg", (3,), problems)
            _sequence(self.euler_sequence, "initial.euler_sequence", problems)
        if self.sensor_to_body is not None:
            c_bs = _rotation(
                [list(r) for r in self.sensor_to_body], "initial.sensor_to_body", problems
            )
        if len(problems) > n_before:
            return None
        try:
            return initial_quaternion(
                q0=q0,
                dcm0=dcm0,
                euler0=euler0,
                euler_sequence=self.euler_sequence,
                euler_degrees=True,
                sensor_to_body=c_bs,
            )
        except ValueError as exc:
            problems.append(_rekey(str(exc), "initial"))
            return None

    def to_table(self) -> dict[str, Any]:
        """The ``[initial]`` keys of this spec (without the rates)."""
        key = {"quaternion": "quaternion", "dcm": "dcm", "euler": "euler_deg"}[self.kind]
        table: dict[str, Any] = {key: _plain(self.values)}
        if self.kind == "euler":
            table["euler_sequence"] = self.euler_sequence
        if self.sensor_to_body is not None:
            table["sensor_to_body"] = _plain(self.sensor_to_body)
        return table


def _readonly(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.array(arr, dtype=float, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False, kw_only=True)
class Scenario:
    """A validated scenario (build it with :func:`load_scenario` or :meth:`replace`).

    name, description : labels.
    inertia_B : (3, 3) physical inertia tensor [kg m^2], body axes (read-only array).
    q0 : (4,) unit initial ``q_BN``, scalar last, already converted from the file's attitude
        (including ``sensor_to_body``). Omit it to derive it from ``initial_attitude``.
    initial_attitude : :class:`InitialAttitude`, the attitude as given (omit it to store ``q0``
        as a plain quaternion).
    omega0_B : (3,) initial body rates [rad/s]. Required without ``kinematics``; with it,
        the profile's ``omega_B(0)`` (omit it to have it filled in; a given value must agree).
    torque_B : (3,) constant body torque [N m], or ``None`` (torque-free).
    method : a key of :data:`propagation.methods.registry.METHODS`.
    duration, step : output span and interval [s].
    rtol, atol : tolerances, ``None`` = the method's default.
    epoch : time 0 as a UTC time tag ``YYYY-MM-DDThh:mm:ss[.d...]`` (the AEM's epoch), stored
        in that canonical form; a ``datetime`` (naive = UTC, or UTC-aware) is accepted too.
    options : further keywords of the method's ``run`` (``[propagation.options]``).
    kinematics : ``None``, or the ``[kinematics]`` table of a prescribed rate history.
    source : where it came from: a file path, ``"preset:NAME"`` or ``"<string>"``.
    dissipation : ``lambda >= 0`` [1/(N m s)] of ``[dissipation] rate``; 0 = rigid body.
    lesson : ``None``, or the :class:`~propagation.scenarios.lessons.Lesson` of ``[lesson]``.

    Construction validates everything (``ScenarioError`` listing every problem). Equality
    compares content field by field and ignores ``source``.
    """

    name: str
    description: str = ""
    inertia_B: NDArray[np.float64]
    # As inputs q0, initial_attitude and omega0_B may be left out (None: derived from one
    # another or from the [kinematics] profile); a constructed Scenario always holds all three,
    # so they are typed as validated (scipy's habit: no Optional after validation).
    q0: NDArray[np.float64] = None  # type: ignore[assignment]
    initial_attitude: InitialAttitude = None  # type: ignore[assignment]
    omega0_B: NDArray[np.float64] = None  # type: ignore[assignment]
    torque_B: NDArray[np.float64] | None = None
    method: str = "rk45"
    duration: float
    step: float
    rtol: float | None = None
    atol: float | None = None
    epoch: str = DEFAULT_EPOCH
    options: dict[str, Any] = field(default_factory=dict)
    kinematics: dict[str, Any] | None = None
    source: str = "<string>"
    dissipation: float = 0.0
    lesson: Lesson | None = None

    def __post_init__(self) -> None:
        problems: list[str] = []
        values = _validate_fields(self, problems)
        if problems:
            raise ScenarioError(problems, self.source)
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @classmethod
    def from_checked(cls, fields: Mapping[str, Any]) -> Scenario:
        """A Scenario of ``fields`` that :func:`_validate_fields` has just checked and
        normalised (the loader's path: its values are not checked a second time)."""
        obj = object.__new__(cls)
        for f in dataclasses.fields(cls):
            if f.name in fields:
                value = fields[f.name]
            elif f.default_factory is not dataclasses.MISSING:
                value = f.default_factory()
            else:
                value = f.default
            object.__setattr__(obj, f.name, value)
        return obj

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        for f in dataclasses.fields(self):
            if f.name == "source":
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def replace(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` applied and re-validated (``ScenarioError`` if invalid).

        A new ``q0`` without a new ``initial_attitude`` is stored as a plain quaternion; a new
        ``initial_attitude`` without ``q0`` recomputes ``q0``. For a ``[kinematics]`` scenario
        ``omega0_B`` is re-derived from the profile unless given.
        """
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ScenarioError(
                [
                    f"{k}: not a scenario field (fields: {', '.join(sorted(names))})"
                    for k in unknown
                ],
                self.source,
            )
        if changes.get("kinematics", self.kinematics) is not None and "omega0_B" not in changes:
            changes["omega0_B"] = None  # prescribed: re-derived from the (new) profile and body
        if "q0" in changes and "initial_attitude" not in changes:
            changes["initial_attitude"] = None
        elif "initial_attitude" in changes and "q0" not in changes:
            changes["q0"] = None
        return dataclasses.replace(self, **changes)

    def time_grid(self) -> NDArray[np.float64]:
        """(N,) output times ``0, step, ..., duration`` [s]
        (:func:`propagation.methods.base.time_grid`)."""
        return time_grid(duration=self.duration, step=self.step)

    def to_problem(self) -> Problem:
        """The :class:`~propagation.methods.base.Problem` of this scenario (Euler's equations).

        For a ``[kinematics]`` scenario the prescribed profile is not part of the Problem; use
        :func:`propagate_scenario`.
        """
        torque = None if self.torque_B is None or not np.any(self.torque_B) else self.torque_B
        return Problem(
            self.time_grid(),
            np.array(self.q0),
            np.array(self.omega0_B),
            np.array(self.inertia_B),
            None if torque is None else np.array(torque),
        )

    def to_toml(self) -> str:
        """The scenario as TOML text that :func:`load_scenario_text` reads back to an equal one.

        The inertia is written as ``principal_moments`` when the tensor is diagonal, else as the
        full matrix; rates in rad/s; the initial attitude as it was given.
        """
        doc: dict[str, Any] = {"name": self.name}
        if self.description:
            doc["description"] = self.description
        inertia = np.asarray(self.inertia_B)
        if np.count_nonzero(inertia - np.diag(np.diag(inertia))) == 0:
            doc["body"] = {"principal_moments": [float(x) for x in np.diag(inertia)]}
        else:
            doc["body"] = {"inertia": inertia.tolist()}
        initial = self.initial_attitude.to_table()
        if self.kinematics is None:  # prescribed rates come from the profile
            initial["rates"] = [float(x) for x in self.omega0_B]
        doc["initial"] = initial
        if self.torque_B is not None:
            doc["torque"] = {"body": [float(x) for x in self.torque_B]}
        prop: dict[str, Any] = {
            "method": self.method,
            "duration": float(self.duration),
            "step": float(self.step),
        }
        for name in ("rtol", "atol"):
            if getattr(self, name) is not None:
                prop[name] = float(getattr(self, name))
        if self.epoch != DEFAULT_EPOCH:
            prop["epoch"] = self.epoch
        if self.options:
            prop["options"] = _plain(self.options)
        doc["propagation"] = prop
        if self.kinematics is not None:
            doc["kinematics"] = _plain(self.kinematics)
        if self.dissipation:
            doc["dissipation"] = {"rate": float(self.dissipation)}
        if self.lesson is not None:
            doc["lesson"] = self.lesson.to_table()
        header = f"# Attitude Lab scenario {self.name!r} (TOML; schema in docs/scenarios.md)\n"
        return header + tomli_w.dumps(doc)


def _check_epoch(value: Any, problems: list[str]) -> str | None:
    """``propagation.epoch``: a UTC time tag (string or datetime) in its canonical text form."""
    key = "propagation.epoch"
    if isinstance(value, CcsdsTime) and value.time_system == "UTC":
        return value.format()
    if isinstance(value, dt.datetime):
        offset = value.utcoffset()
        if offset is not None and offset != dt.timedelta(0):
            problems.append(
                f"{key}: must be in UTC (no offset, or Z), got {value.isoformat()} "
                f"(offset {offset})"
            )
            return None
        value = value.replace(tzinfo=None).isoformat()
    elif isinstance(value, dt.date | dt.time):
        problems.append(
            f"{key}: must be a date and a time of day in UTC, YYYY-MM-DDThh:mm:ss, got "
            f"{value.isoformat()}"
        )
        return None
    if not isinstance(value, str):
        problems.append(
            f"{key}: must be a UTC time YYYY-MM-DDThh:mm:ss[.d...], got {type_name(value)} "
            f"{_show(value)}"
        )
        return None
    try:
        return parse_epoch(value).format()
    except ValueError as exc:
        problems.append(f"{key}: {exc} (ISO 8601 UTC, e.g. {DEFAULT_EPOCH!r})")
        return None


def _check_method_options(method: str, options: Mapping[str, Any], problems: list[str]) -> None:
    """Report ``[propagation.options]`` keys that the method's ``run`` does not take.

    The options are those of :func:`propagation.dispatch.method_options` (reflection on the
    method's ``run`` signature, the one place they are known).
    """
    try:
        accepted = method_options(method)
    except ValueError:
        return  # an unavailable method is reported where it is run
    if accepted is None:
        return
    # Tolerances have their own keys in [propagation]; steer them there.
    allowed = sorted(accepted - set(TOLS))
    for name in sorted(set(options) - set(allowed)):
        problems.append(
            f"propagation.options.{name}: not an option of method {method!r}; "
            f"its options are: {', '.join(allowed) or 'none'}"
            + (" (set rtol/atol in [propagation] itself)" if name in TOLS else "")
        )


TOLS = ("rtol", "atol")


def _check_run(
    *,
    method: Any,
    duration: Any,
    step: Any,
    rtol: Any,
    atol: Any,
    options: Any,
    problems: list[str],
    missing_ok: bool = False,
) -> dict[str, Any]:
    """Checks of the [propagation] values; returns the normalised ones.

    ``missing_ok``: a ``None`` duration/step was already reported as missing by the loader.
    """
    out: dict[str, Any] = {}
    m = _string(method, "propagation.method", problems)
    if m is not None and m not in METHODS:
        problems.append(
            f"propagation.method: unknown method {m!r}; choose one of: {', '.join(METHODS)}"
        )
    d = s = None
    if not (missing_ok and duration is None):
        d = check_number(duration, "propagation.duration", problems, positive=True)
    if not (missing_ok and step is None):
        s = check_number(step, "propagation.step", problems, positive=True)
    if d is not None and s is not None:
        if s > d:
            problems.append(f"propagation.step: must be <= duration ({d:g} s), got {s:g}")
        else:
            try:
                time_grid(duration=d, step=s)
            except ValueError as exc:
                problems.append(_rekey(str(exc), "propagation.step"))
    if d is not None:
        out["duration"] = d
    if s is not None:
        out["step"] = s
    for name, value in (("rtol", rtol), ("atol", atol)):
        if value is not None:
            x = check_number(value, f"propagation.{name}", problems, positive=True)
            if x is not None and x < MIN_TOLERANCE:
                problems.append(
                    f"propagation.{name}: must be >= {MIN_TOLERANCE:g} (a smaller tolerance "
                    f"overflows the integrators' error norms), got {_show(value)}"
                )
            elif x is not None and name == "rtol" and x > MAX_RTOL:
                problems.append(
                    f"propagation.rtol: must be in [{MIN_TOLERANCE:g}, {MAX_RTOL:g}] (a relative "
                    f"error per step), got {x:g}"
                )
            elif x is not None:
                out[name] = x
    opts = _check_options(options, problems)
    if opts is not None:
        out["options"] = opts
    return out


def _validate_fields(
    s: Any,
    problems: list[str],
    *,
    keys: Mapping[str, str] = _FIELD_KEYS,
    reported: frozenset[str] = frozenset(),
) -> dict[str, Any]:
    """Check every field of a Scenario; return the normalised values.

    The one place where scenario values are checked: :class:`Scenario`'s constructor calls it
    on itself, and the file loader (:func:`_parse`) on the values it read (``s`` then is any
    object with the fields as attributes), after checking only the file's structure.
    ``keys`` names the key a problem with each field is reported under (a file may give the
    inertia as ``body.principal_moments``, the rates as ``initial.rates_deg_s``).
    ``reported``: fields whose problem the loader already reported (a missing or doubly
    given key); they are neither checked nor reported as missing again.
    """
    out: dict[str, Any] = {}
    key = keys
    name = _string(s.name, key["name"], problems)
    if name is not None and not name.strip():
        problems.append("name: must not be empty")
    _string(s.description, key["description"], problems)
    _string(s.source, key["source"], problems)

    inertia = None
    if "inertia_B" not in reported:
        raw = _numeric_array(s.inertia_B)
        moments = raw.ndim == 1 if raw is not None else key["inertia_B"].endswith("moments")
        if moments:  # principal moments (3,), given for convenience
            inertia = _array(s.inertia_B, key["inertia_B"], (3,), problems)
            inertia = None if inertia is None else np.diag(inertia)
        else:
            inertia = _array(s.inertia_B, key["inertia_B"], (3, 3), problems)
    if inertia is not None:
        inertia = _inertia(inertia, key["inertia_B"], problems)
    if inertia is not None:
        out["inertia_B"] = _readonly(inertia)

    spec = s.initial_attitude
    if "initial_attitude" in reported:
        spec = None
    elif spec is not None and not isinstance(spec, InitialAttitude):
        problems.append(f"initial: must be an InitialAttitude, got {type_name(spec)}")
    elif spec is None:
        q = _array(s.q0, key["q0"], (4,), problems) if s.q0 is not None else None
        if s.q0 is None:
            problems.append("initial: give q0 or initial_attitude")
        elif q is not None:
            spec = InitialAttitude.from_quaternion(q)
            out["initial_attitude"] = spec
    if isinstance(spec, InitialAttitude):
        q_spec = spec.check(problems)
        if q_spec is not None:
            if s.q0 is not None and s.initial_attitude is not None:
                q_given = _array(s.q0, key["q0"], (4,), problems)
                if q_given is not None and abs(abs(float(q_given @ q_spec)) - 1.0) > 1e-9:
                    problems.append("initial: q0 does not match the initial attitude given")
            out["q0"] = _readonly(q_spec)

    omega = None
    if s.omega0_B is not None and "omega0_B" not in reported:
        omega = _array(s.omega0_B, key["omega0_B"], (3,), problems)
    if s.torque_B is not None:
        torque = _array(s.torque_B, key["torque_B"], (3,), problems)
        if torque is not None:
            out["torque_B"] = _readonly(torque)
    out.update(
        _check_run(
            method=s.method,
            duration=s.duration,
            step=s.step,
            rtol=s.rtol,
            atol=s.atol,
            options=s.options,
            problems=problems,
            missing_ok=bool(reported & {"duration", "step"}),
        )
    )
    epoch = _check_epoch(s.epoch, problems)
    if epoch is not None:
        out["epoch"] = epoch
    if s.kinematics is None and out.get("options") and s.method in METHODS:
        _check_method_options(s.method, out["options"], problems)
    kinematics, omega = _check_motion(
        s.kinematics,
        omega,
        rates_given=s.omega0_B is not None or "omega0_B" in reported,
        torque_given=s.torque_B is not None,
        inertia=inertia,
        method=s.method,
        options=s.options,
        problems=problems,
    )
    if kinematics is not None:
        out["kinematics"] = kinematics
    if omega is not None and inertia is not None and "duration" in out:
        torque = out.get("torque_B")
        for field_name, message in magnitude_problems(inertia, omega, torque, out["duration"]):
            problems.append(f"{key[field_name]}: {message}")
    if omega is not None:
        out["omega0_B"] = _readonly(omega)
    lam = check_number(s.dissipation, key["dissipation"], problems)
    if lam is not None and lam < 0.0:
        problems.append(
            f"{key['dissipation']}: must be >= 0 [1/(N m s)] (dT/dt = -lambda |h x w|^2 must "
            f"not pump energy in), got {_show(s.dissipation)}"
        )
    elif lam is not None:
        out["dissipation"] = lam
        problems.extend(
            f"{key['dissipation']}: {p}"
            for p in dissipation_problems(
                lam,
                method=s.method,
                torque_given=s.torque_B is not None and bool(np.any(out.get("torque_B", 1.0))),
                prescribed=s.kinematics is not None,
                options=s.options if isinstance(s.options, Mapping) else None,
            )
        )
    if s.lesson is not None:
        lesson = check_lesson(s.lesson, problems, key=key["lesson"])
        if lesson is not None:
            out["lesson"] = lesson
    return out


def _check_motion(
    kinematics: Any,
    omega: NDArray[np.float64] | None,
    *,
    rates_given: bool,
    torque_given: bool,
    inertia: NDArray[np.float64] | None,
    method: Any,
    options: Any,
    problems: list[str],
) -> tuple[dict[str, Any] | None, NDArray[np.float64] | None]:
    """Rates versus ``[kinematics]``: returns ``(kinematics mapping, omega0_B)``.

    Without kinematics the rates are required. With kinematics they are the profile's
    ``omega_B(0)``: omitted rates are filled in from it (zeros if the profile cannot say),
    given rates must agree with it, and a torque is refused (the rates are not integrated).
    """
    if kinematics is None:
        if not rates_given:
            problems.append("initial.rates: required (body rates [wx, wy, wz] in rad/s)")
        return None, omega
    mapping, profile = _check_kinematics(
        kinematics, problems, inertia=inertia, method=method, options=options
    )
    if torque_given:
        problems.append(
            "torque.body: not used with [kinematics] (the rates are prescribed, not "
            "integrated from Euler's equations); remove one of them"
        )
    w_profile = None if profile is None else _profile_rates(profile)
    if not rates_given:
        return mapping, np.zeros(3) if w_profile is None and mapping is not None else w_profile
    if omega is not None and w_profile is not None:
        scale = max(1.0, float(np.linalg.norm(w_profile)))
        if float(np.max(np.abs(omega - w_profile))) > 1e-9 * scale:
            problems.append(
                "initial.rates: must match the [kinematics] profile's omega_B(0) = "
                f"{np.array2string(w_profile, precision=9)} rad/s (or be omitted)"
            )
    return mapping, omega


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def unknown_keys(
    table: Mapping[str, Any], allowed: set[str] | Mapping[str, Any], prefix: str
) -> list[str]:
    """One problem per key of ``table`` not in ``allowed``, with a "did you mean" hint."""
    out = []
    for k in table:
        if k not in allowed:
            close = difflib.get_close_matches(k, sorted(allowed), n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            out.append(f"{prefix}{k}: unknown key{hint}; allowed: {', '.join(sorted(allowed))}")
    return out


def _table(doc: Mapping[str, Any], name: str, problems: list[str]) -> dict[str, Any]:
    value = doc.get(name, {})
    if not isinstance(value, Mapping):
        problems.append(
            f"{name}: must be a table ([{name}]), got {type_name(value)} {_show(value)}"
        )
        return {}
    allowed = _SCHEMA[name]
    if allowed is not None:
        problems.extend(unknown_keys(value, allowed, f"{name}."))
    return dict(value)


def _parse(doc: Mapping[str, Any], source: str, default_name: str) -> Scenario:
    """Check a parsed TOML document and build the Scenario (``ScenarioError`` otherwise).

    Here only the file's structure is checked: unknown keys, missing tables, alternative keys
    given both or neither, the keys that exist only in files (``principal_axes_*``). Every
    value then goes, under the key the file gave it, to :func:`_validate_fields`, the one
    place where scenario values are checked, and the Scenario is built from the values it
    checked (:meth:`Scenario.from_checked`), so nothing is checked twice.
    """
    problems: list[str] = []
    problems.extend(unknown_keys(doc, set(_SCHEMA), ""))
    body = _table(doc, "body", problems)
    initial = _table(doc, "initial", problems)
    torque = _table(doc, "torque", problems)
    prop = _table(doc, "propagation", problems)
    dissipation_table = _table(doc, "dissipation", problems)
    if "dissipation" in doc and "rate" not in dissipation_table:
        problems.append("dissipation.rate: required in [dissipation] (lambda [1/(N m s)], >= 0)")
    lesson = None
    if "lesson" in doc:
        # Unknown keys are reported by _table; the values by _validate_fields (check_lesson).
        lesson_table = _table(doc, "lesson", problems)
        lesson = {k: v for k, v in lesson_table.items() if k in LESSON_KEYS}
    for table_name in ("body", "initial", "propagation"):
        if table_name not in doc:
            problems.append(f"{table_name}: missing table [{table_name}]")
    keys = dict(_FIELD_KEYS)  # field -> the key this file gave it under
    reported: set[str] = set()  # fields whose (structural) problem is reported above

    # [body]: exactly one of inertia / principal_moments.
    inertia: Any = None
    given = [k for k in ("inertia", "principal_moments") if k in body]
    if len(given) != 1:
        if "body" in doc:
            which = "both" if given else "neither"
            problems.append(
                f"body: give exactly one of body.inertia (3x3) or body.principal_moments (3), "
                f"got {which}"
            )
        reported.add("inertia_B")
    else:
        keys["inertia_B"] = f"body.{given[0]}"
        inertia = body[given[0]]
    has_axes = "principal_axes_euler_deg" in body or "principal_axes_sequence" in body
    if has_axes and "principal_moments" not in body:
        problems.append(
            "body.principal_axes_euler_deg: only used with body.principal_moments "
            "(an inertia matrix already contains its axes)"
        )
    elif has_axes:
        angles = _array(
            body.get("principal_axes_euler_deg", [0.0, 0.0, 0.0]),
            "body.principal_axes_euler_deg",
            (3,),
            problems,
        )
        seq = _sequence(
            body.get("principal_axes_sequence", "123"), "body.principal_axes_sequence", problems
        )
        moments = _numeric_array(inertia)
        if angles is not None and seq is not None and _finite_vector(moments):
            # The tensor in body axes; its rules (positive, triangle inequality) do not depend
            # on the axes, so _validate_fields checks it for the moments' key. Moments that
            # are not 3 finite numbers are passed on as given, to be reported as given.
            dcm_PB = euler_to_dcm(angles, sequence=seq, degrees=True)  # v_P = dcm_PB v_B
            tensor = dcm_PB.T @ np.diag(moments) @ dcm_PB
            inertia = 0.5 * (tensor + tensor.T)

    # [initial]: exactly one attitude, optional sensor_to_body, rates.
    spec = None
    kinds = [k for k in ("quaternion", "dcm", "euler_deg") if k in initial]
    if len(kinds) != 1:
        if "initial" in doc:
            which = ", ".join(f"initial.{k}" for k in kinds) if kinds else "none"
            problems.append(
                "initial: give exactly one of initial.quaternion, initial.dcm or "
                f"initial.euler_deg, got {which}"
            )
        reported.add("initial_attitude")
    if "euler_sequence" in initial and "euler_deg" not in initial:
        problems.append("initial.euler_sequence: only used with initial.euler_deg")
    if len(kinds) == 1:
        kind = kinds[0]
        try:
            spec = InitialAttitude(
                "euler" if kind == "euler_deg" else kind,
                initial[kind],
                euler_sequence=initial.get("euler_sequence", "123"),  # checked with euler_deg
                sensor_to_body=initial.get("sensor_to_body"),
            )
        except ScenarioError as exc:  # not numbers: nothing to check further
            problems.extend(exc.problems)
            reported.add("initial_attitude")

    omega: Any = None
    if "initial" not in doc:
        reported.add("omega0_B")
    if "rates" in initial and "rates_deg_s" in initial:
        problems.append("initial: give initial.rates (rad/s) or initial.rates_deg_s, not both")
        reported.add("omega0_B")
    elif "rates" in initial:
        omega = initial["rates"]
    elif "rates_deg_s" in initial:
        keys["omega0_B"] = "initial.rates_deg_s"
        omega = initial["rates_deg_s"]
        w = _numeric_array(omega)
        if _finite_vector(w):  # else reported as given (in deg/s) by _validate_fields
            omega = np.deg2rad(w)

    # [propagation]
    duration = prop.get("duration")
    step = prop.get("step")
    if "propagation" not in doc:
        reported.update(("duration", "step"))
    else:
        for k, v in (("duration", duration), ("step", step)):
            if v is None:
                problems.append(f"propagation.{k}: required (seconds)")
                reported.add(k)

    fields: dict[str, Any] = {
        "name": doc.get("name", default_name),
        "description": doc.get("description", ""),
        "inertia_B": inertia,
        "initial_attitude": spec,
        "omega0_B": omega,
        "torque_B": torque.get("body"),
        "method": prop.get("method", "rk45"),
        "duration": duration,
        "step": step,
        "rtol": prop.get("rtol"),
        "atol": prop.get("atol"),
        "epoch": prop.get("epoch", DEFAULT_EPOCH),
        "options": prop.get("options", {}),
        "kinematics": doc.get("kinematics"),
        "source": source,
        "dissipation": dissipation_table.get("rate", 0.0),
        "lesson": lesson,
    }
    values = _validate_fields(
        SimpleNamespace(q0=None, **fields), problems, keys=keys, reported=frozenset(reported)
    )
    if problems:
        raise ScenarioError(problems, source)
    return Scenario.from_checked({**fields, **values})


def _finite_vector(arr: NDArray[np.float64] | None) -> TypeGuard[NDArray[np.float64]]:
    """True for a (3,) array of finite numbers."""
    return arr is not None and arr.shape == (3,) and bool(np.all(np.isfinite(arr)))


def load_scenario_text(text: str, *, source: str = "<string>", name: str | None = None) -> Scenario:
    """Parse and validate scenario TOML ``text`` (e.g. an uploaded file's contents).

    ``name`` is the default for a file without a ``name`` key (else the stem of ``source``, or
    ``"scenario"``). Raises :class:`ScenarioError` listing every problem.
    """
    if not isinstance(text, str):
        raise ScenarioError([f"file: expected TOML text, got {type_name(text)}"], source)
    try:
        doc = toml_guard.loads(text, what="scenario file")
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"toml: not valid TOML: {exc}"], source) from None
    except toml_guard.TomlRefused as exc:  # before parsing: tomllib is quadratic in depth
        raise ScenarioError([str(exc)], source) from None
    if name is None:
        stem = Path(source).stem if not source.startswith("<") else ""
        name = stem.removeprefix("preset:") or "scenario"
    try:
        return _parse(doc, source, name)
    except RecursionError:
        raise ScenarioError([_TOO_DEEP], source) from None


_TOO_DEEP = "toml: nested too deeply (arrays or tables inside each other beyond the parser's limit)"


def preset_text(name: str) -> str:
    """The TOML text of preset ``name`` (``ScenarioError`` for an unknown preset)."""
    names = [n for n, _ in list_presets()]
    if not isinstance(name, str) or not _PRESET_NAME.match(name) or name not in names:
        raise ScenarioError(
            [f"preset: unknown preset {name!r}; available: {', '.join(names)}"], f"preset:{name}"
        )
    return resources.files(_PRESET_PACKAGE).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def load_scenario(path_or_preset: str | os.PathLike[str]) -> Scenario:
    """Load a scenario from a ``.toml`` file or by preset name (see :func:`list_presets`).

    An existing file wins; an argument that looks like a path (a ``.toml`` suffix or a
    directory separator) but does not exist is a missing-file error; an existing directory, a
    FIFO or a device is refused as such (unless a directory has a preset's name); anything
    else is looked up as a preset. Raises :class:`ScenarioError` (a ``ValueError``) listing
    every problem.
    """
    text_arg = os.fspath(path_or_preset)
    path = Path(text_arg)
    looks_like_path = path.suffix.lower() == ".toml" or os.sep in text_arg or "/" in text_arg
    is_preset = _PRESET_NAME.match(text_arg) is not None and text_arg in dict(list_presets())
    exists = path.exists() and not (is_preset and path.is_dir())  # a folder named like a preset
    if exists or looks_like_path or isinstance(path_or_preset, os.PathLike):
        try:
            text = toml_guard.read_text(path, what="scenario file")
        except toml_guard.TomlRefused as exc:
            raise ScenarioError([str(exc)], text_arg) from None
        except (OSError, UnicodeDecodeError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise ScenarioError([f"file: cannot read {text_arg}: {reason}"], text_arg) from None
        return load_scenario_text(text, source=text_arg, name=path.stem)
    source = f"preset:{text_arg}"
    return load_scenario_text(preset_text(text_arg), source=source, name=text_arg)


def list_presets() -> list[tuple[str, str]]:
    """``[(name, description), ...]`` of the presets shipped in ``propagation/scenarios/presets/``.

    The default preset (:data:`DEFAULT_PRESET`) comes first, the rest alphabetically.
    """
    root = resources.files(_PRESET_PACKAGE)
    out = []
    for entry in root.iterdir():
        if entry.name.endswith(".toml") and _PRESET_NAME.match(entry.name[:-5]):
            try:
                doc = toml_guard.loads(entry.read_text(encoding="utf-8"), what="preset file")
                description = str(doc.get("description", ""))
            except (tomllib.TOMLDecodeError, toml_guard.TomlRefused):
                description = "(unreadable preset file)"
            out.append((entry.name[:-5], description))
    out.sort(key=lambda item: (item[0] != DEFAULT_PRESET, item[0]))
    return out


# --------------------------------------------------------------------------------------------
# Propagation
# --------------------------------------------------------------------------------------------


def propagate_scenario(
    scenario: Scenario,
    *,
    cancel: CancelToken | None = None,
    max_steps: int | None = None,
    estimate: WorkEstimate | None = None,
    **overrides: Any,
) -> Trajectory:
    """Propagate ``scenario`` (with field ``overrides``, e.g. ``duration=10.0``, re-validated).

    ``max_steps`` (work limit, ``None``: the method's default) and ``cancel`` (a token with
    ``is_set()``) as in :func:`propagation.dispatch.propagate`; :func:`estimate_scenario_work`
    predicts the work beforehand; ``estimate``, when the caller has computed it already for
    this very scenario (with the overrides), is passed along to
    :func:`propagation.dispatch.run_problem` instead of being computed again.

    Without ``[kinematics]``: Euler's equations and quaternion kinematics (Vincenzi sec. 1)
    through :func:`propagation.dispatch.run_problem` on :meth:`Scenario.to_problem` (the
    scenario was validated when it was built) with the scenario's method and tolerances.
    With ``[kinematics]``: the prescribed rate history of
    ``propagation.scenarios.rate_profiles.profile_from_mapping`` through
    ``propagation.scenarios.rate_profiles.propagate_prescribed`` (Patera's experiments); given
    tolerances are passed in ``options`` there. Raises ``ValueError`` (:class:`ScenarioError`
    for a bad override, :class:`~propagation.methods.base.MethodNotApplicable` when the method
    cannot do the scenario).
    """
    s = scenario.replace(**overrides) if overrides else scenario
    if s.kinematics is None:
        # A Scenario is valid by construction: its Problem needs no second validation.
        return run_problem(
            s.to_problem(),
            method=s.method,
            rtol=s.rtol,
            atol=s.atol,
            options=s.options,
            max_steps=max_steps,
            cancel=cancel,
            dissipation=s.dissipation,
            estimate=estimate,
        )
    profile = rate_profiles.profile_from_mapping(dict(s.kinematics), where="kinematics")
    options = dict(s.options)
    for name in ("rtol", "atol"):
        if getattr(s, name) is not None:
            options[name] = getattr(s, name)
    return rate_profiles.propagate_prescribed(
        profile,
        t=s.time_grid(),
        q0=np.array(s.q0),
        inertia_B=np.array(s.inertia_B),
        method=s.method,
        options=options,
        max_steps=max_steps,
        cancel=cancel,
    )


def estimate_scenario_work(scenario: Scenario) -> WorkEstimate:
    """Predicted work of :func:`propagate_scenario` on ``scenario``, without running it.

    :func:`propagation.dispatch.estimate_work` on the scenario's body, rates, torque, duration,
    step, method, tolerances and options. For a ``[kinematics]`` scenario
    :func:`propagation.scenarios.rate_profiles.estimate_prescribed_work`, the rate being the
    profile's largest on a coarse grid (1001 times).
    """
    s = scenario
    omega = np.asarray(s.omega0_B, dtype=float)
    if s.dissipation > 0.0:
        return estimate_dissipative_work(
            omega0_B=omega,
            duration=s.duration,
            step=s.step,
            method=s.method,
            rtol=s.rtol,
            atol=s.atol,
        )
    if s.kinematics is not None:
        profile = rate_profiles.profile_from_mapping(dict(s.kinematics), where="kinematics")
        if hasattr(profile, "with_inertia") and not getattr(profile, "complete", True):
            profile = profile.with_inertia(np.array(s.inertia_B))
        coarse = np.linspace(0.0, float(s.duration), 1001)
        with np.errstate(all="ignore"):
            rates = np.linalg.norm(np.asarray(profile.omega_B(coarse), dtype=float), axis=-1)
        return rate_profiles.estimate_prescribed_work(
            inertia_B=np.array(s.inertia_B),
            omega0_B=np.array([float(np.max(rates)), 0.0, 0.0]),
            duration=s.duration,
            step=s.step,
            method=s.method,
            rtol=s.rtol,
            atol=s.atol,
            options=s.options,
        )
    return estimate_work(
        inertia_B=np.array(s.inertia_B),
        omega0_B=omega,
        torque_B=None if s.torque_B is None else np.array(s.torque_B),
        duration=s.duration,
        step=s.step,
        method=s.method,
        rtol=s.rtol,
        atol=s.atol,
        options=s.options,
    )
