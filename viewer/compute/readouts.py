"""The Physics and Conventions readouts at the playback time, flip markers and gimbal-lock shading.

Issue 9 secs. 2 and 5. The numerics are :mod:`propagation.analysis.stability` (axis family,
separatrix
distance, nutation, periods, predicted and measured flips; definitions in its docstring) and
:mod:`propagation.core.conversions` (``q -> DCM -> Euler -> q``); this module turns them into the
markdown the panel shows and the extra uPlot series the plots draw:

* :func:`compute_physics` runs once per trajectory in the tab's worker thread
  (:func:`viewer.compute.display.prepare_display`): what needs the whole run (the measured flips,
  the
  predicted flip times, the principal moments), in a :class:`PhysicsData` that holds no
  per-sample copies; :func:`physics_markdown` then evaluates the sample nearest the playback
  time in closed form (one state, well under a millisecond) and formats it.
* :func:`conventions_markdown` formats ``q_BN`` (xyzw, and viser's wxyz beside it), ``dcm_BN``
  and the Euler angles of the chosen sequence of the pose shown, with the round-trip error and
  the gimbal-lock indicator (:func:`gimbal_distance_deg`, threshold :data:`GIMBAL_WARN_DEG`).
* :func:`flip_marker_series` adds the predicted flip times to the ``omega_B`` plot as vertical
  dashed spikes, :func:`gimbal_zone_series` shades the Euler plot where the middle angle is
  within :data:`GIMBAL_WARN_DEG` of its singular value. Both are drawn on the cursor's scale
  (:data:`viewer.compute.plots.CURSOR_SCALE`, shown over ``[0.25, 1]``): 0 is below the visible
  range,
  1 is the top, so a ``0 -> 1 -> 0`` triplet is a vertical line and a run of ones filled down to
  0.25 is a band over the whole plot height.

The panel and the session's controller that show them are :mod:`viewer.panels.readouts`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.stability import (
    FAMILY_MAJOR,
    FAMILY_MINOR,
    FAMILY_NAMES,
    FAMILY_NONE,
    FAMILY_SEPARATRIX,
    measure_flips,
    predicted_flip_times,
    stability_readout,
)
from attitude_lab.propagation.core.conversions import (
    EULER_SEQUENCES,
    GIMBAL_LOCK_THRESHOLD,
    dcm_to_euler,
    euler_to_quat,
    quat_to_dcm,
    quat_to_euler,
)
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FLIP_MARKER_COLOR",
    "GIMBAL_FILL",
    "GIMBAL_WARN_DEG",
    "READOUT_INTERVAL_S",
    "TUMBLE_DISTANCE",
    "PhysicsData",
    "compute_physics",
    "conventions_markdown",
    "conventions_values",
    "flip_marker_series",
    "gimbal_distance_deg",
    "gimbal_zone_series",
    "physics_markdown",
    "shown_sample",
]

#: The middle Euler angle within this many degrees of its singular value is "near gimbal
#: lock": the Euler rates grow like ``1 / sin(distance)`` (about 5.8x the body rate at 10 deg)
#: and ``a1``, ``a3`` lose ``-log10 sin(distance)`` digits; warned in words, shaded on the plot.
GIMBAL_WARN_DEG = 10.0
#: ``|s|`` (the separatrix distance of propagation.analysis.stability) below this reads as
#: tumbling: the polhode runs next to the separatrix and the sign changes of the
#: intermediate-axis rate are the visible Dzhanibekov flips (farther out they are the small
#: wobble of ``w2``).
TUMBLE_DISTANCE = 0.25
#: Shortest interval between two readout updates while playing [s]. A class of 30 playing
#: tabs shares one loop thread: at 1 s the readouts cost a small share of it, at 0.25 s they
#: took a large share and slowed every tab's pose rate (benchmarks/bench_classroom.py and
#: bench_tick.py; figures in docs/benchmarks.md).
READOUT_INTERVAL_S = 1.0
#: Most samples of a run whose physics readout is evaluated in the worker (evenly spaced):
#: at most a thousand, about what one sample alone costs (the figures are closed forms).
READOUT_SAMPLES = 1000
#: Colour of the predicted-flip markers on the omega_B plot.
FLIP_MARKER_COLOR = "#9467bd"
#: Fill of the gimbal-lock band on the Euler plot (translucent red).
GIMBAL_FILL = "rgba(214, 39, 40, 0.18)"

_AXIS_NAMES = ("e1", "e2", "e3")


# ---- physics ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PhysicsData:
    """Per-trajectory part of the physics readout (built in the worker by :func:`compute_physics`).

    ``t (N,)`` [s] and ``rates (N, 3)`` [rad/s] are the trajectory's own arrays, not copies
    (for a dissipative run ``rates`` is its rigid rate ``I^-1 h_B``, computed once);
    ``inertia_B (3, 3)`` [kg m^2]. ``moments
    (3,)`` ``I1 <= I2 <= I3``; ``body`` "triaxial", "oblate", "prolate" or "spherical";
    ``predicted_flip_period_s`` (``propagation.methods.exact.flip_period`` of the first sample),
    ``measured_flip_period_s`` (nan unless measured), ``measured_message``, ``n_crossings``;
    ``flip_times (K,)`` the predicted flips [s] (conservative runs only); ``conservative``:
    torque-free and without internal dissipation, so the motion from ``t = 0`` is the closed
    form's (else the predictions are osculating: those of the torque-free motion through a
    sample).
    ``error``: why there is no readout (e.g. a body at rest at t = 0), else "".
    ``sampled (M,)``: indices into ``t`` of at most :data:`READOUT_SAMPLES` evenly spaced
    samples (the first and last included), ``sampled_t (M,)`` their times, and
    ``sampled_readout`` their
    :func:`propagation.analysis.stability.stability_readout`, evaluated at once in the worker, so
    the
    per-second readout of every tab only formats numbers (``None`` when some sample has no
    readout: then it is evaluated for the one sample shown).
    """

    t: NDArray[np.float64]
    rates: NDArray[np.float64]
    inertia_B: NDArray[np.float64]
    moments: NDArray[np.float64]
    body: str
    predicted_flip_period_s: float
    measured_flip_period_s: float
    measured_message: str
    n_crossings: int
    flip_times: NDArray[np.float64]
    conservative: bool
    error: str = ""
    sampled: NDArray[np.intp] | None = None
    sampled_readout: Any = None
    sampled_t: NDArray[np.float64] | None = None


def _no_physics(message: str) -> PhysicsData:
    empty = np.empty(0)
    return PhysicsData(
        empty, np.empty((0, 3)), np.full((3, 3), math.nan), np.full(3, math.nan), "unknown",
        math.nan, math.nan, "", 0, empty, True, message,
    )  # fmt: skip


def compute_physics(traj: Any, *, cancel: CancelToken | None = None) -> PhysicsData:
    """The per-trajectory physics of ``traj`` (a Trajectory or DissipatedTrajectory).

    What needs the whole run, once: the flips measured from the samples
    (:func:`propagation.analysis.stability.measure_flips`, with the torque at the samples), the
    predicted flip period and times from the first sample
    (:func:`propagation.analysis.stability.predicted_flip_times`, torque-free runs only) and the
    body's
    principal moments. The per-sample figures are evaluated for one sample at a time by
    :func:`physics_markdown` (a closed form, well under a millisecond), which keeps this step
    and the memory held per sample small. The same inputs as
    :func:`propagation.analysis.stability.stability_readout` of the trajectory. A body at rest at
    ``t = 0`` or any other refusal of the numerics gives a :class:`PhysicsData` whose ``error``
    says why, never an exception: the rest of the display still shows. ``cancel`` is checked
    before and after.
    """
    check_cancel(cancel)
    try:
        t = np.asarray(traj.t, dtype=float)
        # A dissipative run's frame rate is not the rigid rate its T and h belong to.
        rates = np.asarray(getattr(traj, "rigid_omega_B", traj.omega_B), dtype=float)
        inertia = np.asarray(traj.inertia_B, dtype=float)
        torque = getattr(traj, "torque_B", None)
        # Energy dissipation (propagation.methods.dissipation) changes the motion like a torque
        # does.
        dissipation = float(getattr(traj, "dissipation", 0.0) or 0.0)
        conservative = (torque is None or not np.any(torque)) and dissipation == 0.0
        first = stability_readout(omega_B=rates[0], inertia_B=inertia)
        measured = measure_flips(t, rates, inertia, torque_B=torque)
        flips = np.empty(0)
        # Sign changes of w2 are flips only next to the separatrix; farther out they are the
        # nutation of a spin about the major (minor) axis, and marking them would call a
        # stable spin a tumble (issue 20.2). s is constant in a conservative run.
        s0 = float(np.asarray(first.separatrix_distance).reshape(-1)[0])
        if (
            conservative
            and math.isfinite(first.predicted_flip_period_s)
            and abs(s0) < TUMBLE_DISTANCE
        ):
            flips = predicted_flip_times(inertia, rates[0], float(t[0]), float(t[-1]))
    except ValueError as exc:
        return _no_physics(str(exc))
    check_cancel(cancel)
    sampled = np.unique(np.linspace(0, t.shape[0] - 1, READOUT_SAMPLES).round().astype(np.intp))
    try:
        sampled_readout = stability_readout(
            omega_B=rates[sampled], inertia_B=inertia, measure=False, predict=False
        )
    except ValueError:  # e.g. T = 0 at some sample: that sample says so when it is shown
        sampled_readout = None
    check_cancel(cancel)
    return PhysicsData(
        sampled=sampled,
        sampled_readout=sampled_readout,
        sampled_t=t[sampled],
        t=t,
        rates=rates,
        inertia_B=inertia,
        moments=first.moments,
        body=first.body,
        predicted_flip_period_s=float(first.predicted_flip_period_s),
        measured_flip_period_s=float(measured.period_s),
        measured_message=measured.message,
        n_crossings=int(measured.n_crossings),
        flip_times=flips,
        conservative=bool(conservative),
    )


def _sample(t_grid: NDArray[np.float64], t: float) -> int:
    """Index of the sample nearest ``t`` (clamped to the run)."""
    n = int(t_grid.shape[0])
    k = int(np.searchsorted(t_grid, t))
    if k <= 0:
        return 0
    if k >= n:
        return n - 1
    return k if t_grid[k] - t < t - t_grid[k - 1] else k - 1


def shown_sample(data: PhysicsData, t: float) -> tuple[int, int | None]:
    """``(i, j)``: the index into ``data.t`` of the sample whose physics readout is shown at
    ``t``, and its index into the precomputed samples (``None`` when there are none)."""
    if data.sampled is not None and data.sampled_t is not None and data.sampled_readout is not None:
        j = _sample(data.sampled_t, t)
        return int(data.sampled[j]), j
    return _sample(data.t, t), None


def _physics_sample(data: PhysicsData, t: float) -> tuple[int, Any, int]:
    """``(i, readout, j)``: the sample ``i`` shown at ``t`` and its readout
    ``readout[j]``, from the precomputed samples when there are (else evaluated for ``i``
    alone, ``j = 0``); ``readout`` is the refusal's message when that sample has none."""
    i, j = shown_sample(data, t)
    if j is not None:
        return i, data.sampled_readout, j
    try:
        return i, stability_readout(omega_B=data.rates[i], inertia_B=data.inertia_B), 0
    except ValueError as exc:
        return i, str(exc), 0


def _period(p: float) -> str:
    return f"{p:.7g} s" if math.isfinite(p) else "none (∞)"


def physics_markdown(data: PhysicsData | None, t: float) -> str:
    """Markdown of the physics readout at playback time ``t`` [s] (the sample nearest ``t``).

    ``T``, ``|h|``, ``D = h^2/2T`` against ``I1 <= I2 <= I3``, the axis family and the signed
    separatrix distance ``s`` (``propagation.analysis.stability``: 0 on the separatrix, +1 a pure
    spin
    about the major axis, -1 about the minor), the nutation angle (``h`` from the family's
    axis), the osculating rate period (that of the torque-free motion through the sample) and,
    for a triaxial body, the flip period predicted by ``propagation.methods.exact.flip_period``
    beside
    the one measured from the samples. The sample's figures are
    :func:`propagation.analysis.stability.stability_readout` of that one state.
    """
    if data is None:
        return "**Physics**: computing…"
    if data.error:
        return f"**Physics**: no readout ({data.error})."
    i, r, j = _physics_sample(data, float(t))
    header = f"**Physics** at t = {float(data.t[i]):.2f} s ({data.body} body)"
    if isinstance(r, str):
        return f"{header}\n- no readout at this sample ({r})"
    T, h = float(r.T[j]), float(r.h_norm[j])
    i1, i2, i3 = (float(x) for x in data.moments)
    fam = int(r.family[j])
    s = float(r.separatrix_distance[j])
    lines = [
        header,
        f"- T = {T:.7g} J, |h| = {h:.7g} N m s",
        # The principal moments sorted, named by rank: the panel's I1, I2, I3 boxes are the
        # moments as entered, in any order.
        f"- D = h²/2T = {float(r.D[j]):.7g} kg m² against the principal moments sorted, "
        f"I_min = {i1:.6g} (e1), I_mid = {i2:.6g} (e2), I_max = {i3:.6g} (e3)",
    ]
    tumbling = False
    if fam == FAMILY_NONE:
        lines.append("- family: none (spherical body: every axis is principal)")
    else:
        where = {
            FAMILY_MAJOR: "D > I_mid: h circles the major axis e3",
            FAMILY_MINOR: "D < I_mid: h circles the minor axis e1",
            FAMILY_SEPARATRIX: "D = I_mid: on the separatrix",
        }[fam]
        lines.append(f"- family: **{FAMILY_NAMES[fam]}** ({where})")
        lines.append(f"- separatrix distance s = {s:+.3e} (0: on it, ±1: pure major / minor spin)")
        axis = _AXIS_NAMES[int(r.nutation_axis[j])]
        lines.append(f"- nutation (h from {axis}): {math.degrees(float(r.nutation[j])):.3f}°")
        tumbling = abs(s) < TUMBLE_DISTANCE
    lines.append(f"- rate period: {_period(float(r.omega_period_s[j]))}")
    if data.body == "triaxial":
        lines.extend(_flip_lines(data, r, j, i, tumbling, fam))
    return "\n".join(lines)


def _flip_lines(data: PhysicsData, r: Any, j: int, i: int, tumbling: bool, fam: int) -> list[str]:
    """The flip part of the physics readout at sample ``i`` (readout row ``j``)."""
    if not tumbling:
        axis = "major axis e3" if fam == FAMILY_MAJOR else "minor axis e1"
        if fam == FAMILY_NONE:
            return []
        return [
            f"- no flips: the motion circles the {axis} (|s| >= {TUMBLE_DISTANCE:g}; the sign "
            "changes of ω₂ are its nutation, a flip needs the separatrix's neighbourhood)"
        ]
    lines = [
        "- **tumbling** next to the separatrix: the body flips over each time ω₂ "
        "(about the intermediate axis e2) changes sign"
    ]
    pred = data.predicted_flip_period_s
    meas = data.measured_flip_period_s
    if data.conservative:
        lines.append(f"- flip period predicted: {_period(pred)} (torque-free from t = 0)")
        if math.isfinite(meas):
            rel = abs(meas / pred - 1.0) if math.isfinite(pred) and pred > 0 else math.nan
            lines.append(
                f"- flip period measured: {meas:.7g} s ({data.n_crossings} sign changes of ω₂, "
                f"relative difference {rel:.1e})"
            )
        elif data.measured_message:
            lines.append(f"- flip period measured: {data.measured_message}")
        later = data.flip_times[data.flip_times > float(data.t[i])]
        if later.size:
            lines.append(f"- next predicted flip: t = {float(later[0]):.2f} s (marked on ω_B)")
        return lines
    # A torque or dissipation changes T and h: the closed form only describes the torque-free
    # motion through the state at hand (osculating), so it is no prediction to compare with.
    lines.append(
        f"- osculating flip period at t: {_period(float(r.flip_period_s[j]))} (the torque-free "
        "motion through this state; the run has a torque or dissipation, so it predicts nothing)"
    )
    if math.isfinite(meas):
        lines.append(
            f"- flip period measured: {meas:.7g} s ({data.n_crossings} sign changes of ω₂)"
        )
    elif data.measured_message:
        lines.append(f"- flip period measured: {data.measured_message}")
    return lines
    return "\n".join(lines)


# ---- conventions -----------------------------------------------------------------------------


def _check_sequence(sequence: str) -> str:
    if sequence not in EULER_SEQUENCES:
        raise ValueError(
            f"euler_sequence must be one of {', '.join(EULER_SEQUENCES)}; got {sequence!r}"
        )
    return sequence


def gimbal_distance_deg(a2_deg: ArrayLike, sequence: str) -> NDArray[np.float64]:
    """Distance [deg] ``(...)`` of the middle angle ``a2_deg (...)`` from its singular value.

    Tait-Bryan sequences (three distinct axes) lock at ``a2 = ±90`` deg: ``90 - |a2|``; proper
    Euler sequences (first axis repeated) at ``a2 = 0`` or ``180``: ``min(|a2|, |180 - a2|)``.
    ``a2`` in the ranges of :func:`propagation.core.conversions.dcm_to_euler` (docs/conventions.md).
    """
    seq = _check_sequence(sequence)
    a2 = np.asarray(a2_deg, dtype=float)
    if seq[0] == seq[2]:
        return np.minimum(np.abs(a2), np.abs(180.0 - a2))
    return 90.0 - np.abs(a2)


def conventions_values(q: ArrayLike, sequence: str) -> dict[str, Any]:
    """What the conventions readout shows for one attitude ``q_BN (4,)`` (xyzw, normalised here).

    ``q_xyzw``, ``q_wxyz`` (4,); ``dcm_BN`` (3, 3) ``= C(q)``; ``euler_deg`` (3,) of
    ``sequence``; ``roundtrip_rad``: the rotation angle between ``q`` and
    ``euler_to_quat(dcm_to_euler(quat_to_dcm(q)))``; ``gimbal_deg``: the middle angle's
    distance from its singular value; ``singular``: that value in words; ``locked``:
    conversions' lock rule applies (distance below ``GIMBAL_LOCK_THRESHOLD`` rad).
    """
    seq = _check_sequence(sequence)
    qq = np.asarray(q, dtype=float)
    if qq.shape != (4,) or not np.all(np.isfinite(qq)) or not np.linalg.norm(qq) > 0.0:
        raise ValueError(f"q must be a finite non-zero quaternion of shape (4,); got {qq!r}")
    qq = qq / np.linalg.norm(qq)
    dcm = quat_to_dcm(qq)
    euler = dcm_to_euler(dcm, sequence=seq, degrees=True)
    back = euler_to_quat(euler, sequence=seq, degrees=True)
    dist = float(gimbal_distance_deg(euler[1], seq))
    proper = seq[0] == seq[2]
    if proper:
        singular = "0°" if euler[1] < 90.0 else "180°"
    else:
        singular = "+90°" if euler[1] >= 0.0 else "−90°"
    return {
        "q_xyzw": qq,
        "q_wxyz": np.array([qq[3], qq[0], qq[1], qq[2]]),
        "dcm_BN": dcm,
        "euler_deg": euler,
        "roundtrip_rad": float(rotation_angle_between(qq, back)),
        "gimbal_deg": dist,
        "singular": singular,
        "locked": math.sin(math.radians(dist)) < GIMBAL_LOCK_THRESHOLD,
        "proper": proper,
    }


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(x):+.6f}" for x in v) + "]"


def conventions_markdown(q: ArrayLike, sequence: str, t: float) -> str:
    """Markdown of the conventions readout of the pose ``q_BN (4,)`` shown at time ``t`` [s]."""
    v = conventions_values(q, sequence)
    seq = _check_sequence(sequence)
    a1, a2, a3 = (float(x) for x in v["euler_deg"])
    dcm = v["dcm_BN"]
    rows = "\n".join("  " + _vec(r) for r in dcm)  # indented: part of the list item
    dist = v["gimbal_deg"]
    if v["locked"]:
        gimbal = (
            f"⚠️ **Gimbal lock** ({seq}): a2 = {a2:.4f}° is at its singular value "
            f"{v['singular']}; only a1 ± a3 is defined, so a3 = 0 by convention."
        )
    elif dist <= GIMBAL_WARN_DEG:
        gimbal = (
            f"⚠️ **Near gimbal lock** ({seq}): a2 = {a2:.4f}° is {dist:.3f}° from its singular "
            f"value {v['singular']} (warning below {GIMBAL_WARN_DEG:g}°): a1 and a3 are "
            f"ill-conditioned, their rates grow like 1/sin({dist:.2f}°) = "
            f"{1.0 / math.sin(math.radians(dist)):.1f}x."
        )
    else:
        gimbal = (
            f"Gimbal lock ({seq}): a2 = {a2:.4f}° is {dist:.3f}° from its singular value "
            f"{v['singular']}: far from lock."
        )
    return "\n".join(
        [
            f"**Conventions** at t = {float(t):.2f} s",
            f"- q_BN (xyzw) = {_vec(v['q_xyzw'])}",
            f"- wxyz (viser) = {_vec(v['q_wxyz'])}",
            "- dcm_BN = C(q) = R(q)ᵀ (inertial → body):",
            "",
            "  ```",
            rows,
            "  ```",
            "",
            f"- Euler {seq} [deg]: a1 = {a1:.4f}, a2 = {a2:.4f}, a3 = {a3:.4f}",
            f"- round trip q → DCM → Euler → q: {v['roundtrip_rad']:.1e} rad",
            f"- {gimbal}",
        ]
    )


# ---- plot series -----------------------------------------------------------------------------


def flip_marker_series(
    x: NDArray[np.float64], ys: Sequence[NDArray[np.float64]], flip_times: ArrayLike
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """``(x', ys' + [marker])``: a vertical spike at each flip time in ``[x[0], x[-1]]``.

    ``x (M,)`` increasing, each ``ys`` ``(M,)``. Three samples ``(f, f, f)`` are inserted per
    flip time ``f`` (uPlot accepts repeated x in aligned mode); the series take their linearly
    interpolated value there, so their lines are unchanged; ``marker`` (for the cursor scale)
    is 1 at the middle sample of each triplet and 0 elsewhere (below the visible range).
    """
    x = np.asarray(x, dtype=float)
    f = np.asarray(flip_times, dtype=float).ravel()
    f = np.sort(f[(f >= x[0]) & (f <= x[-1])]) if x.size else f[:0]
    ins = np.repeat(f, 3)
    order = np.argsort(np.concatenate([x, ins]), kind="stable")
    x_new = np.concatenate([x, ins])[order]
    out = [
        np.concatenate([np.asarray(y, float), np.repeat(np.interp(f, x, y), 3)])[order] for y in ys
    ]
    flag = np.zeros(ins.shape[0])
    flag[1::3] = 1.0
    out.append(np.concatenate([np.zeros(x.shape[0]), flag])[order])
    return x_new, out


def gimbal_zone_series(
    q: ArrayLike, sequence: str, *, threshold_deg: float = GIMBAL_WARN_DEG
) -> NDArray[np.float64]:
    """``(M,)`` 1 where the attitude ``q_BN (M, 4)`` is within ``threshold_deg`` of gimbal lock
    for ``sequence`` (middle angle's distance from its singular value), else 0."""
    thr = float(threshold_deg)
    if not (math.isfinite(thr) and 0.0 < thr <= 90.0):
        raise ValueError(f"threshold_deg must be a number in (0, 90]; got {threshold_deg!r}")
    qq = np.asarray(q, dtype=float)
    if qq.shape[0] == 0:
        return np.zeros(0)
    a2 = quat_to_euler(qq, sequence=_check_sequence(sequence), degrees=True)[..., 1]
    return (gimbal_distance_deg(a2, sequence) <= thr).astype(float)
