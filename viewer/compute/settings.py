"""The viewer's settings: GUI values parsed and validated into a new :class:`Scenario`.

Everything here is pure (no viser, no session state): a GUI callback reads its controls
(:func:`viewer.panels.controls.read_changes`), and :func:`scenario_with` turns those changes into a
candidate scenario, refusing an unphysical or malformed value with a ``ValueError`` whose
message names the field and the rule it broke. Units are in the keys' names (degrees only at
this edge, SI inside).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from attitude_lab.propagation.core.conversions import EULER_SEQUENCES, dcm_to_euler, quat_to_dcm
from attitude_lab.propagation.scenarios.scenario import InitialAttitude, Scenario
from attitude_lab.viewer.compute.inertia import inertia_from_principal, principal_from_inertia
from attitude_lab.viewer.compute.labels import LABELS
from numpy.typing import NDArray

__all__ = [
    "APPLY_KEYS",
    "file_label",
    "format_number",
    "nice_ceil",
    "parse_number",
    "parse_tolerance",
    "parse_vector",
    "scenario_with",
]

#: Keyword names accepted by :meth:`viewer.tab.session.Session.apply` (units in the names).
APPLY_KEYS = (
    "principal_moments",  # (3,) kg m^2, with principal_axes_euler_deg (3,) deg (optional)
    "principal_axes_euler_deg",
    "inertia_B",  # (3, 3) kg m^2
    "rates_deg_s",  # (3,) deg/s
    "omega0_B",  # (3,) rad/s
    "euler_deg",  # (3,) deg of euler_sequence (body attitude q_BN)
    "euler_sequence",
    "q0",  # (4,) [x, y, z, w]
    "torque_B",  # (3,) N m
    "method",
    "rtol",
    "atol",
    "duration",
    "step",
    "dissipation",  # lambda [1/(N m s)] of [dissipation] rate (viewer.panels.lessons)
    "frequency_hz",  # Hz: options.frequency_hz of method "standard" (viewer.panels.reference)
)


def parse_vector(value: Any, labels: Sequence[str], *, finite: bool = True) -> NDArray[np.float64]:
    """``value`` as ``(len(labels),)`` (finite) floats; else a ``ValueError`` naming the fields.

    ``finite=False`` leaves NaN/inf to a caller that names the one offending field.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)  # e.g. a string: refused below with the fields' names
    if arr.shape != (len(labels),) or (finite and not np.all(np.isfinite(arr))):
        raise ValueError(f"{', '.join(labels)} must be {len(labels)} finite numbers")
    return arr


def scenario_with(base: Scenario, changes: dict[str, Any]) -> Scenario:
    """``base`` with the viewer's ``changes`` (keys of :data:`APPLY_KEYS`), validated.

    Raises ``ValueError`` (``ScenarioError`` or a refusal from
    :func:`viewer.compute.inertia.inertia_from_principal`) whose message names the field and the
    rule.
    An attitude edited in the GUI is the body attitude ``q_BN`` (any ``sensor_to_body`` of the
    file was already applied to ``base.q0``). Changing the method drops method-specific options.
    """
    unknown = sorted(set(changes) - set(APPLY_KEYS))
    if unknown:
        raise ValueError(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(APPLY_KEYS)}")
    fields: dict[str, Any] = {}
    if "principal_moments" in changes or "principal_axes_euler_deg" in changes:
        moments, angles = principal_from_inertia(base.inertia_B)
        if "principal_moments" in changes:
            moments = parse_vector(changes["principal_moments"], LABELS["moments"], finite=False)
        if "principal_axes_euler_deg" in changes:
            angles = parse_vector(changes["principal_axes_euler_deg"], LABELS["axes"])
        fields["inertia_B"] = inertia_from_principal(moments, angles)
    if "inertia_B" in changes:
        fields["inertia_B"] = np.asarray(changes["inertia_B"], dtype=float)
    if "rates_deg_s" in changes:
        fields["omega0_B"] = np.radians(parse_vector(changes["rates_deg_s"], LABELS["rates"]))
    if "omega0_B" in changes:
        fields["omega0_B"] = np.asarray(changes["omega0_B"], dtype=float)
    if "euler_deg" in changes or "euler_sequence" in changes:
        seq = changes.get("euler_sequence", "123")
        if seq not in EULER_SEQUENCES:
            raise ValueError(
                f"{LABELS['euler_sequence']}: unknown Euler sequence {seq!r}; "
                f"valid: {', '.join(EULER_SEQUENCES)}"
            )
        if "euler_deg" in changes:
            angles = parse_vector(changes["euler_deg"], LABELS["euler"])
        else:  # only the sequence changes: the same attitude, re-expressed
            angles = dcm_to_euler(quat_to_dcm(np.asarray(base.q0)), sequence=seq, degrees=True)
        fields["initial_attitude"] = InitialAttitude("euler", tuple(angles), euler_sequence=seq)
    if "q0" in changes:
        q = parse_vector(changes["q0"], LABELS["quat"])
        norm = float(np.linalg.norm(q))
        if norm < 1e-9:
            raise ValueError("qx, qy, qz, qw: the quaternion is zero and gives no attitude")
        fields["q0"] = q / norm
    if "torque_B" in changes:
        m = parse_vector(changes["torque_B"], LABELS["torque"])
        fields["torque_B"] = m if np.any(m) else None
    for name in ("method", "duration", "step", "rtol", "atol", "dissipation"):
        if name in changes:
            fields[name] = changes[name]
    if "method" in changes and changes["method"] != base.method and base.options:
        fields["options"] = {}
    if "frequency_hz" in changes:  # validated with the method by the scenario (options)
        options = dict(fields.get("options", base.options))
        fields["options"] = {**options, "frequency_hz": changes["frequency_hz"]}
    return base.replace(**fields) if fields else base


#: Longest number text a GUI box accepts (a longer one is a typo or an attack on ``float()``).
MAX_NUMBER_CHARS = 40


def _check_ascii_number(text: str, shown: Any, label: str) -> None:
    """``ValueError`` naming the field unless ``text`` is written in ASCII without ``_``.

    Python's ``float()`` also reads full-width or Arabic-Indic digits and ``1_000``: what the
    box shows would then differ from what was meant, so such text is refused instead.
    """
    if len(text) > MAX_NUMBER_CHARS:
        raise ValueError(f"{label}: {len(text)} characters is too long for a number")
    if not text.isascii() or "_" in text:
        raise ValueError(
            f"{label}: {shown!r} is not a number in ASCII digits 0-9 (without '_'); "
            "write e.g. 12.5, -3 or 1e-3"
        )


def parse_number(value: Any, label: str) -> float:
    """A GUI field's number: a float, or text such as ``12.5``, ``-3``, ``1e-3`` or ``2.5E+4``.

    ``ValueError`` naming the field when the text is not a number (viser's own number boxes
    blank such text silently, and drop the ``e`` of scientific notation).
    """
    if isinstance(value, str):
        text = value.strip().replace("\u2212", "-")  # a typographic minus sign
        _check_ascii_number(text, value, label)
        try:
            out = float(text)
        except ValueError:
            raise ValueError(
                f"{label}: {value!r} is not a number (write e.g. 12.5, -3 or 1e-3)"
            ) from None
    else:
        out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{label} must be a finite number; got {value!r}")
    return out


def parse_tolerance(text: str, label: str) -> float | None:
    """A GUI tolerance text: empty (the method's default) or a positive number."""
    text = text.strip()
    if not text or text.lower() == "default":
        return None
    _check_ascii_number(text, text, label)
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"{label} must be a number such as 1e-12, or empty for the default"
        ) from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{label} must be > 0 (or empty for the method's default); got {text}")
    return value


def format_number(value: float) -> str:
    """Text shown in a GUI number field: short, exact enough to read back (``1e-12``, ``0.1``)."""
    short = f"{float(value):.10g}"
    return short if float(short) == float(value) else repr(float(value))


def nice_ceil(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k that is >= ``value`` > 0 (a round slider limit)."""
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"value must be a positive finite number; got {value!r}")
    exp = math.floor(math.log10(value))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        limit = m * 10.0**exp
        if limit >= value * (1 - 1e-12):
            return float(f"{limit:.12g}")
    return 10.0 ** (exp + 1)


def file_label(scenario: Scenario) -> str:
    """The name a loaded scenario is shown under: its file's name, else its own name."""
    source = getattr(scenario, "source", None)
    if source:
        name = str(source).replace("\\", "/").rsplit("/", 1)[-1]
        if name and not name.startswith("<"):
            return name
    return scenario.name
