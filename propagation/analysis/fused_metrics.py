"""The sweep metrics of :mod:`propagation.analysis.metrics` from raw arrays, in fused passes.

:func:`propagation.analysis.metrics.trajectory_metrics` reduces a
:class:`~propagation.core.trajectory.Trajectory` through the whole stability readout
(:func:`~propagation.analysis.stability.stability_readout`: osculating periods, predicted flip
times and ``1 - m`` at every sample, which no metric column uses) and through the trajectory's
lazily derived series. :func:`array_metrics` computes the same columns from the arrays a
:func:`propagation.batch.propagate_many` reducer receives, without a Trajectory:

* one compiled pass over the samples (:func:`_series_pass`) for ``T_rel_error`` and
  ``h_rel_error`` (the very operations of :func:`propagation.core.derived.derived_series`, so
  the same floats), ``nutation_max_deg`` (triaxial bodies: the angle of ``h`` from the axis its
  family circles, :mod:`propagation.analysis.stability`'s definition; the largest found by
  comparing tangents, one ``atan2`` per run instead of three per sample) and the attitude errors
  (the operations of :func:`propagation.core.quaternion.rotation_angle_between`);
* the stability readout of the first and last samples only (``family``,
  ``separatrix_distance`` and their ``_final`` twins; ``flip_period_predicted_s``, the closed
  form :func:`propagation.methods.exact.flip_period` at the first sample);
* :func:`~propagation.analysis.stability.measure_flips` on the samples, only when a flip column
  is asked for.

A non-triaxial body (axisymmetric, spherical: its nutation is measured from a principal
*plane*) falls back to :func:`~propagation.analysis.metrics.trajectory_metrics` on a
Trajectory built from the arrays. tests/test_fused_metrics.py checks every column against
:func:`~propagation.analysis.metrics.trajectory_metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.metrics import (
    check_metric_names,
    trajectory_metrics,
)
from attitude_lab.propagation.analysis.stability import (
    DEFAULT_AXISYM_RTOL,
    DEFAULT_SEPARATRIX_RTOL,
    FAMILY_NAMES,
    MIN_CROSSINGS,
    body_kind,
    polhode_family,
)
from attitude_lab.propagation.core.dynamics import (
    angular_momentum_B,
    kinetic_energy,
    principal_axes,
)
from attitude_lab.propagation.core.jit import njit
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.methods.exact import classify_motion
from numpy.typing import NDArray

__all__ = ["array_metrics"]

_FLIPS = {"flip_period_measured_s", "flip_count"}
_ENDS = {
    "family",
    "family_final",
    "separatrix_distance",
    "separatrix_distance_final",
    "flip_period_predicted_s",
}
_ATTITUDE = {"attitude_error_max_deg", "attitude_error_final_deg"}


@njit(cache=True, nogil=True)
def _series_pass(
    q, omega, inertia, axes, moments, sep_tol, q_ref, has_ref, out
):  # pragma: no cover - compiled
    """``out`` (6,) = ``[max |T/T0 - 1|, max ||h|/|h0| - 1|, max nutation [rad], max attitude
    error [rad], last attitude error [rad], min T]`` over the samples (errors 0 without a
    reference).

    ``T`` and ``|h|`` as :func:`propagation.core.derived._derived` computes them; the nutation
    of a triaxial body as ``stability._nutation`` (``D = |h|^2 / (2T)`` against ``I2``; on the
    separatrix the nearest axis); the attitude error as ``quat_angle(q ⊗ q_ref^-1)``.
    """
    n = q.shape[0]
    i1, i2, i3 = moments[0], moments[1], moments[2]
    t0 = 0.0
    h0 = 0.0
    t_err = 0.0
    h_err = 0.0
    y_nut = 0.0  # the largest nutation so far is atan2(y_nut, a_nut): 0 to start
    a_nut = 1.0
    s_att = 0.0  # the largest attitude error so far is 2 atan2(s_att, w_att): 0 to start
    w_att = 1.0
    s_last = 0.0
    w_last = 1.0
    t_min = math.inf
    for i in range(n):
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
        hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
        hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
        energy = 0.5 * (wx * hx + wy * hy + wz * hz)
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if not energy > t_min:
            t_min = energy
        if not energy > 0.0:
            break  # T = 0 (or NaN): D is undefined, the caller refuses the run
        if i == 0:
            t0 = energy
            h0 = hn
        e = abs(energy / t0 - 1.0)
        if e > t_err:
            t_err = e
        e = abs(hn / h0 - 1.0)
        if e > h_err:
            h_err = e
        # h in the principal frame, h_P = (omega_B . axes[:, k]) I_k. The angle of h from
        # axis k is atan2(y_k, a_k), y_k = sqrt(|h|^2 - a_k^2), increasing in y_k / a_k: the
        # largest is found by comparing the ratios (cross-multiplied), one atan2 at the end.
        d = hn * hn / (2.0 * energy) - i2
        a_near = -1.0
        a_pick = 0.0
        for k in range(3):
            a = abs((wx * axes[0, k] + wy * axes[1, k] + wz * axes[2, k]) * moments[k])
            if a > a_near:
                a_near = a  # the nearest axis has the largest component
            if (k == 2 and d > 0.0) or (k == 0 and d <= 0.0):
                a_pick = a
        if abs(d) <= sep_tol * (i3 - i1):
            a_pick = a_near  # the separatrix: the nearest axis
        y_pick = math.sqrt(max(hn * hn - a_pick * a_pick, 0.0))
        if y_pick * a_nut > y_nut * a_pick:
            y_nut = y_pick
            a_nut = a_pick
        if has_ref:
            # q ⊗ conj(r): vec = qw rv' + rw' qv + qv x rv', w = qw rw' - qv . rv', rv' = -rv
            qx, qy, qz, qw = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
            rx, ry, rz, rw = -q_ref[i, 0], -q_ref[i, 1], -q_ref[i, 2], q_ref[i, 3]
            vx = (qw * rx + rw * qx) + (qy * rz - qz * ry)
            vy = (qw * ry + rw * qy) + (qz * rx - qx * rz)
            vz = (qw * rz + rw * qz) + (qx * ry - qy * rx)
            w = qw * rw - ((qx * rx + qy * ry) + qz * rz)
            s = math.sqrt((vx * vx + vy * vy) + vz * vz)
            # the angle 2 atan2(s, |w|) grows with s / |w|: compared cross-multiplied, one
            # atan2 for the largest and one for the last sample
            if s * w_att > s_att * abs(w):
                s_att = s
                w_att = abs(w)
            s_last = s
            w_last = abs(w)
    out[0] = t_err
    out[1] = h_err
    out[2] = math.atan2(y_nut, a_nut)
    out[3] = 2.0 * math.atan2(s_att, w_att)
    out[4] = 2.0 * math.atan2(s_last, w_last)
    out[5] = t_min


@njit(cache=True, nogil=True)
def _hermite_root(t0, t1, y0, y1, d0, d1):  # pragma: no cover - compiled
    """``stability._hermite_roots`` for one bracket: 60 bisections of the cubic Hermite
    interpolant on ``[t0, t1]`` (``y0 y1 < 0``), the bracket's midpoint."""
    dt = t1 - t0
    m0 = d0 * dt
    m1 = d1 * dt
    lo = 0.0
    hi = 1.0
    p_lo = y0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        s2 = mid * mid
        s3 = s2 * mid
        p_mid = (
            (2 * s3 - 3 * s2 + 1) * y0
            + (s3 - 2 * s2 + mid) * m0
            + (-2 * s3 + 3 * s2) * y1
            + (s3 - s2) * m1
        )
        if np.sign(p_mid) == np.sign(p_lo):
            lo = mid
            p_lo = p_mid
        else:
            hi = mid
    return t0 + dt * 0.5 * (lo + hi)


@njit(cache=True, nogil=True)
def _flip_pass(t, omega, inertia, inv_inertia, torque, e2, times):  # pragma: no cover - compiled
    """Zero crossings of ``w2 = e2 . omega_B`` into ``times``; returns their number.

    :func:`propagation.analysis.stability.measure_flips` in one pass: every sign change
    between successive non-zero samples; adjacent samples are bracketed by the cubic Hermite
    interpolant with slopes ``e2 . omega_dot`` (Euler's equations), a run of exact zeros
    gives its middle sample.
    """
    k = 0
    prev = -1
    y_prev = 0.0
    d_prev = 0.0
    for i in range(t.shape[0]):
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        y = wx * e2[0] + wy * e2[1] + wz * e2[2]
        if y == 0.0:
            continue
        hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
        hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
        hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
        rx = torque[0] - (wy * hz - wz * hy)
        ry = torque[1] - (wz * hx - wx * hz)
        rz = torque[2] - (wx * hy - wy * hx)
        ax = inv_inertia[0, 0] * rx + inv_inertia[0, 1] * ry + inv_inertia[0, 2] * rz
        ay = inv_inertia[1, 0] * rx + inv_inertia[1, 1] * ry + inv_inertia[1, 2] * rz
        az = inv_inertia[2, 0] * rx + inv_inertia[2, 1] * ry + inv_inertia[2, 2] * rz
        d = ax * e2[0] + ay * e2[1] + az * e2[2]
        if prev >= 0 and (y > 0.0) != (y_prev > 0.0):
            if i == prev + 1:
                times[k] = _hermite_root(t[prev], t[i], y_prev, y, d_prev, d)
            else:
                times[k] = t[(prev + i) // 2]
            k += 1
        prev = i
        y_prev = y
        d_prev = d
    return k


def array_metrics(
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    omega_B: NDArray[np.float64],
    inertia_B: NDArray[np.float64],
    *,
    torque_B: NDArray[np.float64] | None = None,
    names: Iterable[str] | None = None,
    reference_q: NDArray[np.float64] | None = None,
    diagnostics: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The metric columns ``names`` (default all) of a finished run, from its arrays.

    ``t`` (N,) [s], ``q`` (N, 4) unit and sign-continuous, ``omega_B`` (N, 3) [rad/s],
    ``inertia_B`` (3, 3) [kg m^2], ``torque_B`` ``None`` or a constant (3,) [N m];
    ``reference_q`` (N, 4) the reference run's attitudes on the same times (the attitude
    errors are ``nan`` without it); ``diagnostics`` supplies ``wall_time_s`` and ``n_steps``.
    Returns what :func:`propagation.analysis.metrics.trajectory_metrics` returns for the same
    run (module docstring). ``ValueError`` as it raises (a body at rest: ``T = 0``).
    """
    cols = check_metric_names(names)
    wanted = set(cols)
    diag = dict(diagnostics or {})
    moments, axes = principal_axes(inertia_B)
    triaxial = body_kind(moments, DEFAULT_AXISYM_RTOL) == "triaxial"
    if not triaxial:
        traj = Trajectory(
            t=t, q=q, omega_B=omega_B, inertia_B=inertia_B, method="", diagnostics=diag,
            torque_B=torque_B,
        )  # fmt: skip
        ref = None
        if reference_q is not None:
            ref = Trajectory(t=t, q=reference_q, omega_B=omega_B, inertia_B=inertia_B, method="")
        return trajectory_metrics(traj, names=cols, reference=ref)
    out: dict[str, Any] = {}
    series = np.zeros(6)
    has_ref = reference_q is not None
    if has_ref and np.asarray(reference_q).shape != q.shape:
        raise ValueError("reference: must be sampled at the same times as the run")
    _series_pass(
        np.ascontiguousarray(q),
        np.ascontiguousarray(omega_B),
        np.ascontiguousarray(inertia_B, dtype=np.float64),
        np.ascontiguousarray(axes),
        np.ascontiguousarray(moments),
        DEFAULT_SEPARATRIX_RTOL,
        np.ascontiguousarray(reference_q if has_ref else q),
        has_ref,
        series,
    )
    if not series[5] > 0.0:  # the readout's refusal (also NaN)
        raise ValueError(
            "omega_B: kinetic energy T = 0 (zero rate); D = h^2/(2T) and the axis family "
            "are undefined for a body at rest"
        )
    if wanted & _ENDS:
        # The stability readout's own operations on the first and last samples only.
        ends = omega_B[[0, -1]]
        energy = kinetic_energy(ends, inertia_B)
        h = np.linalg.norm(angular_momentum_B(ends, inertia_B), axis=-1)
        fam, dist, _ = polhode_family(
            h * h / (2.0 * energy), moments, "triaxial", DEFAULT_SEPARATRIX_RTOL
        )
        out["family"] = FAMILY_NAMES[int(fam[0])]
        out["family_final"] = FAMILY_NAMES[int(fam[-1])]
        out["separatrix_distance"] = float(dist[0])
        out["separatrix_distance_final"] = float(dist[-1])
    if "flip_period_predicted_s" in wanted:
        info = classify_motion(inertia_B, omega_B[0], axisym_rtol=DEFAULT_AXISYM_RTOL)
        out["flip_period_predicted_s"] = float(info["flip_period_s"])
    if "nutation_max_deg" in wanted:
        out["nutation_max_deg"] = math.degrees(float(series[2]))
    if wanted & _FLIPS:
        inertia = np.ascontiguousarray(inertia_B, dtype=np.float64)
        times = np.empty(t.shape[0])
        k = _flip_pass(
            np.ascontiguousarray(t),
            np.ascontiguousarray(omega_B),
            inertia,
            np.linalg.inv(inertia),
            np.zeros(3) if torque_B is None else np.asarray(torque_B, dtype=np.float64),
            np.ascontiguousarray(axes[:, 1]),
            times,
        )
        period = (times[k - 1] - times[0]) / (k - 1) if k >= MIN_CROSSINGS else math.nan
        out["flip_period_measured_s"] = float(period)
        out["flip_count"] = int(k)
    if "omega_final_rad_s" in wanted:
        out["omega_final_rad_s"] = float(np.linalg.norm(omega_B[-1]))
    out["T_rel_error"] = float(series[0])
    out["h_rel_error"] = float(series[1])
    out["attitude_error_max_deg"] = math.degrees(float(series[3])) if has_ref else math.nan
    out["attitude_error_final_deg"] = math.degrees(float(series[4])) if has_ref else math.nan
    out["wall_time_s"] = float(diag.get("wall_time_s", math.nan))
    out["n_steps"] = int(diag.get("n_steps", -1))
    return {k: out[k] for k in cols}
