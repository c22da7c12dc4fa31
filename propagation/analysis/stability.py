"""Stability of torque-free spin and the Dzhanibekov flip, read out and predicted (issue 9 sec. 2).

Conventions (docs/conventions.md): ``omega_B`` body rates [rad/s], inertia ``(3, 3)`` [kg m^2] in
body axes, principal moments sorted ``I1 <= I2 <= I3`` with the proper principal axes of
:func:`propagation.core.dynamics.principal_axes`; SI units.

Definitions (Vincenzi sec. 3; Landau & Lifshitz, Mechanics, §37):

* ``T = 1/2 omega^T I omega``, ``|h| = |I omega|`` and the *effective inertia*
  ``D = |h|^2 / (2 T)``, which lies in ``[I1, I3]``. The polhode circles the major axis (I3)
  when ``D > I2``, the minor axis (I1) when ``D < I2``; ``D = I2`` is the separatrix.
* *Signed distance to the separatrix* (dimensionless, defined here)::

      s = (D - I2) / (I3 - I2)   if D >= I2   (major-axis family, s in (0, 1])
      s = (D - I2) / (I2 - I1)   if D <  I2   (minor-axis family, s in [-1, 0))

  ``s = 0`` on the separatrix, ``s = +1`` a pure spin about the major axis, ``s = -1`` a pure
  spin about the minor axis; each side is scaled by its own width so ``|s|`` reads as "how far
  from the separatrix, as a fraction of the way to the axis". The family is called
  ``separatrix`` when ``|D - I2| <= separatrix_rtol * (I3 - I1)``. The elliptic complement of
  the exact solution follows from ``D``: ``1 - m = (I3-I1)(D-I2) / ((I3-I2)(D-I1))`` (major),
  ``(I3-I1)(I2-D) / ((I2-I1)(I3-D))`` (minor), also reported.
* *Nutation angle*: the angle between ``h`` and the nearest principal axis of the family
  circled (``e3`` for the major family, ``e1`` for the minor; on the separatrix the nearest of
  the three). For an axisymmetric body the repeated moment's plane counts as one principal
  direction (every vector in it is a principal axis).
* *Rate period* ``4 K(m) / lambda`` and *flip period* ``2 K(m) / lambda``: the time between
  successive sign changes of the intermediate-axis rate ``w2 = a2 sn(u)``
  (:func:`propagation.methods.exact.flip_period`, whose docstring defines it). Near the separatrix
  this
  is the visible Dzhanibekov flip; far from it, the period of the small ``w2`` wobble.
  Per sample (a torqued run) the *osculating* periods, those of the torque-free motion through
  that sample, are computed in closed form (``scipy.special.ellipkm1``).
* *Measured flips* (:func:`measure_flips`): sign changes of the sampled ``w2``, each zero
  located by a cubic Hermite interpolant whose slopes ``w2_dot`` come from Euler's equations at
  the samples (so a 0.01 s output step locates crossings to ~1e-10 s); the measured period is
  the mean spacing ``(t_last - t_first) / (n - 1)``, and fewer than 3 crossings give a
  "not enough crossings" result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import (
    angular_momentum_B,
    euler_rhs,
    kinetic_energy,
    principal_axes,
    validate_inertia,
)
from attitude_lab.propagation.methods.exact import classify_motion
from numpy.typing import ArrayLike, NDArray
from scipy.special import ellipkm1, elliprf

__all__ = [
    "DEFAULT_AXISYM_RTOL",
    "DEFAULT_SEPARATRIX_RTOL",
    "FAMILY_MAJOR",
    "FAMILY_MINOR",
    "FAMILY_NAMES",
    "FAMILY_NONE",
    "FAMILY_SEPARATRIX",
    "MIN_CROSSINGS",
    "FlipMeasurement",
    "StabilityReadout",
    "body_kind",
    "effective_inertia",
    "measure_flips",
    "polhode_family",
    "predicted_flip_times",
    "stability_readout",
]

FAMILY_MINOR = -1
FAMILY_SEPARATRIX = 0
FAMILY_MAJOR = 1
#: Spherical body: every axis is principal, there is no family.
FAMILY_NONE = 2
FAMILY_NAMES = {
    FAMILY_MINOR: "minor",
    FAMILY_SEPARATRIX: "separatrix",
    FAMILY_MAJOR: "major",
    FAMILY_NONE: "none",
}
#: ``|D - I2| <= DEFAULT_SEPARATRIX_RTOL * (I3 - I1)`` counts as the separatrix.
DEFAULT_SEPARATRIX_RTOL = 1e-9
#: Two moments within this fraction of ``I3`` count as equal (axisymmetric / spherical).
DEFAULT_AXISYM_RTOL = 1e-9
#: Zero crossings needed to measure a flip period.
MIN_CROSSINGS = 3


def _rates(omega_B: ArrayLike, name: str = "omega_B") -> NDArray[np.float64]:
    try:
        arr = np.asarray(omega_B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (3,) or (N, 3) array of numbers") from exc
    if arr.ndim not in (1, 2) or arr.shape[-1] != 3 or arr.size == 0:
        raise ValueError(f"{name} must have shape (3,) or (N, 3); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got NaN or infinite components")
    return arr


def _times(t: ArrayLike, n: int) -> NDArray[np.float64]:
    tt = np.asarray(t, dtype=float)
    if tt.shape != (n,):
        raise ValueError(f"t must have shape ({n},) like omega_B; got shape {tt.shape}")
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0.0):
        raise ValueError("t must be finite and strictly increasing")
    return tt


def body_kind(moments: NDArray[np.float64], rtol: float = DEFAULT_AXISYM_RTOL) -> str:
    """``"triaxial"``, ``"oblate"``, ``"prolate"`` or ``"spherical"`` for sorted ``moments``
    (3,) [kg m^2]: two moments within ``rtol * I3`` count as equal."""
    i1, i2, i3 = (float(x) for x in moments)
    tol = rtol * i3
    if i3 - i1 <= tol:
        return "spherical"
    if i2 - i1 <= tol:
        return "oblate"
    if i3 - i2 <= tol:
        return "prolate"
    return "triaxial"


def effective_inertia(
    omega_B: ArrayLike, inertia_B: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``T (...)`` [J], ``|h| (...)`` [N m s] and ``D = |h|^2 / (2 T) (...)`` [kg m^2].

    ``omega_B (..., 3)`` [rad/s], ``inertia_B (3, 3)``. ``ValueError`` when ``T = 0`` anywhere
    (``D`` undefined for a body at rest).
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega = _rates(omega_B)
    T = kinetic_energy(omega, inertia)
    h = np.linalg.norm(angular_momentum_B(omega, inertia), axis=-1)
    if np.any(~(T > 0.0)):
        raise ValueError(
            "omega_B: kinetic energy T = 0 (zero rate); D = h^2/(2T) and the axis family "
            "are undefined for a body at rest"
        )
    return T, h, h * h / (2.0 * T)


# --------------------------------------------------------------------------------------------
# Predicted flips (closed form)
# --------------------------------------------------------------------------------------------


def _elliptic_phase(
    moments: NDArray[np.float64], w: NDArray[np.float64], K: float, flip: float
) -> tuple[float, float] | None:
    """``(u0, du/dt)`` of the Jacobi solution through principal rates ``w (3,)``, or ``None``.

    The solution of :mod:`propagation.methods.exact` (module docstring): major family
    ``w1 = a1 cn u, w2 = a2 sn u, w3 = s3 a3 dn u``, ``du/dt = s3 lambda``; minor family
    ``w1 = s1 a1 dn u, w2 = a2 sn u, w3 = a3 cn u``, ``du/dt = s1 lambda``; ``lambda = 2K / P``
    with ``P`` the flip period. ``u0 = sn R_F(cn^2, dn^2, 1)``, on the branch ``cn < 0``
    ``2K - ...``. The ``N_k`` sums have terms of one sign only, so the amplitudes carry no
    cancellation. (This phase is private in ``exact``; a public ``exact.flip_times`` would
    serve here.)
    """
    i1, i2, i3 = (float(x) for x in moments)
    w1, w2, w3 = (float(x) for x in w)
    i = np.array([i1, i2, i3])
    w_sq = np.array([w1, w2, w3]) ** 2
    n1 = float(np.sum(i * (i - i1) * w_sq))  # h^2 - 2T I1 >= 0
    n3 = float(np.sum(i * (i3 - i) * w_sq))  # 2T I3 - h^2 >= 0
    n2 = float(np.sum(i * (i - i2) * w_sq))
    lam = 2.0 * K / flip
    if n2 > 0.0:
        a1 = math.sqrt(n3 / (i1 * (i3 - i1)))
        a2 = math.sqrt(n3 / (i2 * (i3 - i2)))
        a3 = math.sqrt(n1 / (i3 * (i3 - i1)))
        s, c, d = w2 / a2, w1 / a1, abs(w3) / a3
        udot = math.copysign(lam, w3)
    else:
        a1 = math.sqrt(n3 / (i1 * (i3 - i1)))
        a2 = math.sqrt(n1 / (i2 * (i2 - i1)))
        a3 = math.sqrt(n1 / (i3 * (i3 - i1)))
        s, c, d = w2 / a2, w3 / a3, abs(w1) / a1
        udot = math.copysign(lam, w1)
    s = min(1.0, max(-1.0, s))
    u_abs = abs(s) * float(elliprf(c * c, d * d, 1.0))
    if c < 0.0:
        u_abs = 2.0 * K - u_abs
    u0 = math.copysign(u_abs, s)
    if not (math.isfinite(u0) and math.isfinite(udot) and udot != 0.0):
        return None
    return u0, udot


def predicted_flip_times(
    inertia_B: ArrayLike,
    omega0_B: ArrayLike,
    t_start: float,
    t_end: float,
    *,
    t0: float | None = None,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
) -> NDArray[np.float64]:
    """Predicted zero crossings ``(K,)`` [s] of the intermediate-axis rate in ``[t_start, t_end]``.

    Torque-free motion from ``omega0_B (3,)`` [rad/s] at ``t0`` (default ``t_start``) with
    ``inertia_B (3, 3)``: ``w2 = a2 sn(u0 + du/dt (t - t0))`` vanishes at ``u = 2 K j``, i.e.
    ``t_j = t0 + (2 K j - u0) / (du/dt)``, spaced by :func:`propagation.methods.exact.flip_period`
    (``K`` and the period come from :func:`propagation.methods.exact.classify_motion`). Empty where
    there is no flip: an axisymmetric or spherical body, a pure spin, the separatrix (at most
    one crossing, asymptotic approach to the intermediate axis). For marking flips on a plot.
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    w0 = _rates(omega0_B, "omega0_B")
    if w0.shape != (3,):
        raise ValueError(f"omega0_B must have shape (3,); got shape {w0.shape}")
    t_start, t_end = float(t_start), float(t_end)
    if not (math.isfinite(t_start) and math.isfinite(t_end) and t_end >= t_start):
        raise ValueError(f"need finite t_start <= t_end; got {t_start!r}, {t_end!r}")
    t_ref = t_start if t0 is None else float(t0)
    if not math.isfinite(t_ref):
        raise ValueError(f"t0 must be a finite time; got {t0!r}")
    return _flip_times(
        classify_motion(inertia, w0, axisym_rtol=axisym_rtol), inertia, w0, t_start, t_end, t_ref
    )


def _flip_times(
    info: dict[str, Any],
    inertia: NDArray[np.float64],
    w0: NDArray[np.float64],
    t_start: float,
    t_end: float,
    t_ref: float,
) -> NDArray[np.float64]:
    """:func:`predicted_flip_times` given ``classify_motion``'s summary ``info``."""
    flip = float(info["flip_period_s"])
    if info["regime"] not in ("major-axis", "minor-axis") or not math.isfinite(flip):
        return np.empty(0)
    moments, axes = principal_axes(inertia)
    phase = _elliptic_phase(moments, axes.T @ w0, float(info["K"]), flip)
    if phase is None:
        return np.empty(0)
    u0, udot = phase
    two_k = 2.0 * float(info["K"])
    # u(t) = u0 + udot (t - t_ref); the j range covering [t_start, t_end] in either direction.
    u_a, u_b = (u0 + udot * (x - t_ref) for x in (t_start, t_end))
    j = np.arange(math.ceil(min(u_a, u_b) / two_k), math.floor(max(u_a, u_b) / two_k) + 1)
    times = np.sort(t_ref + (two_k * j - u0) / udot)
    return times[(times >= t_start) & (times <= t_end)]


# --------------------------------------------------------------------------------------------
# Measured flips (from samples)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FlipMeasurement:
    """Flips measured from a sampled trajectory (see :func:`measure_flips`).

    crossing_times : (K,) interpolated zero crossings of the intermediate-axis rate [s].
    n_crossings : ``K``.
    period_s : mean spacing ``(t_last - t_first) / (K - 1)`` [s]; ``nan`` unless ``ok``.
    spacing_spread_s : largest minus smallest spacing [s] (``nan`` unless ``ok``); small for
        torque-free motion, large when a torque changes the motion.
    ok : at least :data:`MIN_CROSSINGS` crossings were found.
    status : ``"ok"``, ``"not enough crossings"`` or ``"no intermediate axis"``.
    message : one sentence for the readout.
    """

    crossing_times: NDArray[np.float64]
    n_crossings: int
    period_s: float
    spacing_spread_s: float
    ok: bool
    status: str
    message: str


def _hermite_roots(
    t0: NDArray, t1: NDArray, y0: NDArray, y1: NDArray, d0: NDArray, d1: NDArray
) -> NDArray[np.float64]:
    """A root of the cubic Hermite interpolant on each ``[t0, t1]`` with ``y0 y1 < 0``.

    Vectorised bisection on ``s in [0, 1]`` (the sign change brackets an odd number of roots;
    60 halvings reach the float resolution of ``s``); the bracket's midpoint is returned.
    """
    dt = t1 - t0
    m0, m1 = d0 * dt, d1 * dt

    def p(s: NDArray) -> NDArray:
        s2 = s * s
        s3 = s2 * s
        return (
            (2 * s3 - 3 * s2 + 1) * y0
            + (s3 - 2 * s2 + s) * m0
            + (-2 * s3 + 3 * s2) * y1
            + (s3 - s2) * m1
        )

    lo = np.zeros_like(y0)
    hi = np.ones_like(y0)
    p_lo = y0.copy()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p_mid = p(mid)
        left = np.sign(p_mid) == np.sign(p_lo)
        lo = np.where(left, mid, lo)
        p_lo = np.where(left, p_mid, p_lo)
        hi = np.where(left, hi, mid)
    return t0 + dt * 0.5 * (lo + hi)


def measure_flips(
    t: ArrayLike,
    omega_B: ArrayLike,
    inertia_B: ArrayLike,
    *,
    torque_B: ArrayLike | None = None,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
    min_crossings: int = MIN_CROSSINGS,
) -> FlipMeasurement:
    """Zero crossings of the intermediate-axis rate of a sampled trajectory, and their spacing.

    ``t (N,)`` [s] strictly increasing, ``omega_B (N, 3)`` [rad/s], ``inertia_B (3, 3)``,
    ``torque_B (N, 3)`` or ``(3,)`` [N m] (the torque at the samples; ``None``: torque-free).
    ``w2 = e2 . omega_B`` with ``e2`` the intermediate principal axis. Every sign change
    between samples ``i, i+1`` is located on the cubic Hermite interpolant of ``w2`` with the
    slopes ``e2 . omega_dot`` from Euler's equations (``propagation.core.dynamics.euler_rhs``);
    a sample exactly zero with opposite signs on either side is a crossing at that sample.
    The interpolation error is ``O(step^4)``; nothing but the samples is used.
    """
    omega = _rates(omega_B)
    if omega.ndim != 2:
        raise ValueError(f"omega_B must have shape (N, 3); got shape {omega.shape}")
    n = omega.shape[0]
    tt = _times(t, n)
    inertia = validate_inertia(inertia_B, name="inertia_B")
    count = int(min_crossings)
    if count < 2:
        raise ValueError(f"min_crossings must be an integer >= 2; got {min_crossings!r}")
    moments, axes = principal_axes(inertia)
    if body_kind(moments, float(axisym_rtol)) != "triaxial":
        return FlipMeasurement(
            np.empty(0),
            0,
            math.nan,
            math.nan,
            False,
            "no intermediate axis",
            "no flips: the body is axisymmetric or spherical (no intermediate axis)",
        )
    torque: NDArray[np.float64] = np.zeros(3)
    if torque_B is not None:
        torque = np.asarray(torque_B, dtype=float)
        if torque.shape not in ((3,), (n, 3)) or not np.all(np.isfinite(torque)):
            raise ValueError(f"torque_B must be finite with shape ({n}, 3) or (3,)")
    e2 = axes[:, 1]
    w2 = omega @ e2
    d2 = euler_rhs(omega, inertia, torque) @ e2  # e2 . omega_dot (Euler's equations)
    nz = np.flatnonzero(w2 != 0.0)
    a, b = nz[:-1], nz[1:]
    change = np.sign(w2[a]) != np.sign(w2[b])
    a, b = a[change], b[change]
    adjacent = b == a + 1
    times = np.empty(a.shape[0])
    ia, ib = a[adjacent], b[adjacent]
    times[adjacent] = _hermite_roots(tt[ia], tt[ib], w2[ia], w2[ib], d2[ia], d2[ib])
    # A run of exact zeros between opposite signs: its middle sample.
    times[~adjacent] = tt[(a[~adjacent] + b[~adjacent]) // 2]
    k = int(times.shape[0])
    span = float(tt[-1] - tt[0])
    if k < count:
        return FlipMeasurement(
            times,
            k,
            math.nan,
            math.nan,
            False,
            "not enough crossings",
            f"not enough crossings: {k} sign change(s) of the intermediate-axis rate in "
            f"{span:.4g} s; {count} are needed to measure a flip period",
        )
    spacing = np.diff(times)
    period = float((times[-1] - times[0]) / (k - 1))
    return FlipMeasurement(
        times,
        k,
        period,
        float(np.max(spacing) - np.min(spacing)),
        True,
        "ok",
        f"measured flip period {period:.6g} s from {k} crossings",
    )


# --------------------------------------------------------------------------------------------
# The readout
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StabilityReadout:
    """Stability figures of a state or a trajectory (``N`` samples; a state has ``N = 1``).

    body : ``"triaxial"``, ``"oblate"`` (``I1 = I2``), ``"prolate"`` (``I2 = I3``) or
        ``"spherical"``; moments : (3,) ``I1 <= I2 <= I3`` [kg m^2]; axes_B : (3, 3) columns.
    t : (N,) [s] (``0`` for a state).
    T : (N,) [J]; h_norm : (N,) [N m s]; D : (N,) ``h^2/(2T)`` [kg m^2].
    family : (N,) int, :data:`FAMILY_MINOR` / :data:`FAMILY_SEPARATRIX` / :data:`FAMILY_MAJOR`
        / :data:`FAMILY_NONE` (names in :data:`FAMILY_NAMES`).
    separatrix_distance : (N,) ``s`` in ``[-1, 1]`` (module docstring; ``nan`` spherical).
    one_minus_m : (N,) elliptic complement ``1 - m`` (``nan`` unless triaxial off the
        separatrix; ``0`` on it).
    nutation : (N,) [rad] angle of ``h`` from the nearest principal axis of its family;
        nutation_axis : (N,) int, 0/1/2 = e1/e2/e3 (for an axisymmetric body's repeated-moment
        plane, the index of the first of its two axes).
    omega_period_s, flip_period_s : (N,) osculating rate / flip periods [s] (``inf`` where
        there is none: separatrix, pure spin; flip ``inf`` also for axisymmetric bodies).
    predicted_omega_period_s, predicted_flip_period_s : from :mod:`propagation.methods.exact` at the
        first sample (:func:`~propagation.methods.exact.omega_period`,
        :func:`~propagation.methods.exact.flip_period`).
    predicted_flip_times : (K,) [s] over ``[t[0], t[-1]]`` when torque-free, else empty.
    measured : :class:`FlipMeasurement` (``None`` for a single state).
    torque_free : no non-zero torque sample was given.
    """

    body: str
    moments: NDArray[np.float64]
    axes_B: NDArray[np.float64]
    t: NDArray[np.float64]
    T: NDArray[np.float64]
    h_norm: NDArray[np.float64]
    D: NDArray[np.float64]
    family: NDArray[np.int64]
    separatrix_distance: NDArray[np.float64]
    one_minus_m: NDArray[np.float64]
    nutation: NDArray[np.float64]
    nutation_axis: NDArray[np.int64]
    omega_period_s: NDArray[np.float64]
    flip_period_s: NDArray[np.float64]
    predicted_omega_period_s: float
    predicted_flip_period_s: float
    predicted_flip_times: NDArray[np.float64]
    measured: FlipMeasurement | None
    torque_free: bool

    def __len__(self) -> int:
        return int(self.T.shape[0])

    def at(self, i: int) -> dict[str, Any]:
        """The readout at sample ``i`` as plain numbers and strings (for a text panel)."""
        fam = int(self.family[i])
        out: dict[str, Any] = {
            "t_s": float(self.t[i]),
            "T_J": float(self.T[i]),
            "h_Nms": float(self.h_norm[i]),
            "D_kgm2": float(self.D[i]),
            "moments_kgm2": [float(x) for x in self.moments],
            "family": FAMILY_NAMES[fam],
            "separatrix_distance": float(self.separatrix_distance[i]),
            "one_minus_m": float(self.one_minus_m[i]),
            "nutation_deg": math.degrees(float(self.nutation[i])),
            "nutation_axis": int(self.nutation_axis[i]) + 1,
            "omega_period_s": float(self.omega_period_s[i]),
            "flip_period_s": float(self.flip_period_s[i]),
            "predicted_flip_period_s": self.predicted_flip_period_s,
            "measured_flip_period_s": math.nan if self.measured is None else self.measured.period_s,
        }
        later = self.predicted_flip_times[self.predicted_flip_times > self.t[i]]
        out["next_flip_s"] = float(later[0]) if later.size else math.nan
        if self.measured is not None:
            out["measured_message"] = self.measured.message
        return out


def polhode_family(
    D: NDArray, moments: NDArray, kind: str, sep_rtol: float = DEFAULT_SEPARATRIX_RTOL
) -> tuple[NDArray, NDArray, NDArray]:
    """``family``, ``s`` and ``1 - m`` per sample (module docstring) of the effective inertia
    ``D`` (N,) [kg m^2], sorted ``moments`` (3,) and the body's :func:`body_kind`."""
    i1, i2, i3 = (float(x) for x in moments)
    if kind == "spherical":
        nan = np.full(D.shape, math.nan)
        return np.full(D.shape, FAMILY_NONE, dtype=np.int64), nan, nan
    dd = D - i2
    fam = np.where(dd > 0.0, FAMILY_MAJOR, FAMILY_MINOR).astype(np.int64)
    fam[np.abs(dd) <= sep_rtol * (i3 - i1)] = FAMILY_SEPARATRIX
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dd >= 0.0, dd / (i3 - i2), dd / (i2 - i1))
        s = np.where(fam == FAMILY_SEPARATRIX, 0.0, np.clip(s, -1.0, 1.0))
        if kind == "triaxial":
            m1 = np.where(
                dd > 0.0,
                (i3 - i1) * dd / ((i3 - i2) * (D - i1)),
                (i3 - i1) * (-dd) / ((i2 - i1) * (i3 - D)),
            )
            m1 = np.where(fam == FAMILY_SEPARATRIX, 0.0, m1)
        else:
            m1 = np.full(D.shape, math.nan)
    return fam, s, m1


def _nutation(h_P: NDArray, fam: NDArray, kind: str) -> tuple[NDArray, NDArray]:
    """Angle of ``h`` from the nearest principal direction of its family, and that axis."""
    a = np.abs(h_P)
    hn = np.linalg.norm(h_P, axis=-1)
    # Angle from each principal axis: atan2(|h x e_k|, |h . e_k|) (accurate near 0).
    ang = np.stack(
        [np.arctan2(np.sqrt(np.maximum(hn**2 - a[:, k] ** 2, 0.0)), a[:, k]) for k in range(3)], -1
    )
    if kind == "spherical":
        return np.zeros(hn.shape), np.zeros(hn.shape, dtype=np.int64)
    if kind == "oblate":  # {e1, e2} is one principal plane
        plane = np.arctan2(a[:, 2], np.hypot(a[:, 0], a[:, 1]))
        ang = np.stack([plane, plane, ang[:, 2]], -1)
    elif kind == "prolate":  # {e2, e3} is one principal plane
        plane = np.arctan2(a[:, 0], np.hypot(a[:, 1], a[:, 2]))
        ang = np.stack([ang[:, 0], plane, plane], -1)
    axis = np.where(fam == FAMILY_MAJOR, 2, np.where(fam == FAMILY_MINOR, 0, -1))
    nearest = np.argmin(ang, axis=-1)
    axis = np.where(axis < 0, nearest, axis).astype(np.int64)
    if kind == "oblate":
        axis = np.where(axis == 1, 0, axis)
    elif kind == "prolate":
        axis = np.where(axis == 2, 1, axis)
    return np.take_along_axis(ang, axis[:, None], -1)[:, 0], axis


def _osculating_periods(
    T: NDArray, h: NDArray, moments: NDArray, fam: NDArray, m1: NDArray, kind: str, w_P: NDArray
) -> tuple[NDArray, NDArray]:
    """Rate and flip periods of the torque-free motion through each sample (closed form).

    Triaxial: ``lambda^2 = (I3-I2)(h^2 - 2T I1)/(I1 I2 I3)`` (major) or
    ``(I2-I1)(2T I3 - h^2)/(I1 I2 I3)`` (minor), ``P = 4 K / lambda`` with
    ``K = ellipkm1(1 - m)``. Axisymmetric: ``2 pi I_t / |(I_s - I_t) w_s|``.
    """
    i1, i2, i3 = (float(x) for x in moments)
    inf = np.full(T.shape, math.inf)
    if kind == "spherical":
        return inf, inf.copy()
    if kind in ("oblate", "prolate"):
        k_s = 2 if kind == "oblate" else 0
        i_s = float(moments[k_s])
        i_t = 0.5 * (float(np.sum(moments)) - i_s)
        w_s = w_P[:, k_s]
        w_t = np.sqrt(np.maximum(np.sum(w_P**2, -1) - w_s**2, 0.0))
        rate = np.abs((i_s - i_t) * w_s / i_t)
        with np.errstate(divide="ignore"):
            period = np.where((rate > 0.0) & (w_t > 0.0), 2.0 * math.pi / rate, math.inf)
        return period, inf
    w_sq = w_P**2
    ii = moments[None, :]
    n1 = np.sum(ii * (ii - i1) * w_sq, -1)
    n3 = np.sum(ii * (i3 - ii) * w_sq, -1)
    lam2 = np.where(fam == FAMILY_MAJOR, (i3 - i2) * n1, (i2 - i1) * n3) / (i1 * i2 * i3)
    pure = np.sum(np.abs(w_P) > 1e-150 * np.max(np.abs(w_P), -1, keepdims=True), -1) <= 1
    ok = (fam != FAMILY_SEPARATRIX) & (lam2 > 0.0) & (m1 > 0.0) & ~pure
    with np.errstate(divide="ignore", invalid="ignore"):
        k = ellipkm1(np.where(ok, m1, 0.5))
        omega_p = np.where(ok, 4.0 * k / np.sqrt(np.where(ok, lam2, 1.0)), math.inf)
    return omega_p, 0.5 * omega_p


def stability_readout(
    traj: Any = None,
    *,
    omega_B: ArrayLike | None = None,
    inertia_B: ArrayLike | None = None,
    t: ArrayLike | None = None,
    torque_B: ArrayLike | None = None,
    separatrix_rtol: float = DEFAULT_SEPARATRIX_RTOL,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
    measure: bool = True,
    predict: bool = True,
) -> StabilityReadout:
    """The stability readout of a state or a trajectory (module docstring for the definitions).

    Give a :class:`~propagation.core.trajectory.Trajectory` (``t``, ``omega_B``, ``inertia_B``,
    ``torque_B``; for a :class:`~propagation.methods.dissipation.DissipatedTrajectory` the rigid
    rate
    ``I^-1 h_B``, whose ``T`` and ``h`` are the run's), or ``omega_B (3,)`` (a state) /
    ``(N, 3)`` [rad/s] with ``inertia_B (3, 3)`` [kg m^2], optional ``t (N,)`` [s] and
    ``torque_B (N, 3)`` / ``(3,)`` [N m].
    ``separatrix_rtol``: ``|D - I2| <= separatrix_rtol (I3 - I1)`` is the separatrix;
    ``axisym_rtol``: moments equal within this fraction of ``I3``; ``measure``: measure flips
    from the samples (trajectories only); ``predict``: the predicted periods and flip times
    (``nan`` and none when False: the per-sample figures alone, without the first sample's
    exact analysis). Predicted periods and flip times use the first sample (torque-free
    motion); flip times are given only for a torque-free run.
    ``ValueError`` for wrong shapes, non-finite values, a non-physical inertia, a non-increasing
    ``t`` and ``T = 0`` at any sample.
    """
    if traj is not None:
        if any(x is not None for x in (omega_B, inertia_B, t)):
            raise ValueError("give a trajectory or the arrays omega_B, inertia_B, t, not both")
        try:
            omega_B, inertia_B, t = traj.omega_B, traj.inertia_B, traj.t
        except AttributeError as exc:
            raise ValueError(
                "traj must have the attributes t, omega_B and inertia_B (a Trajectory)"
            ) from exc
        torque_B = getattr(traj, "torque_B", None)
        # A dissipative run's frame rate is not the rigid rate its T and h belong to.
        omega_B = getattr(traj, "rigid_omega_B", omega_B)
    if omega_B is None or inertia_B is None:
        raise ValueError("omega_B and inertia_B are required")
    sep_rtol = float(separatrix_rtol)
    if not (math.isfinite(sep_rtol) and 0.0 <= sep_rtol < 1.0):
        raise ValueError(f"separatrix_rtol must be a number in [0, 1); got {separatrix_rtol!r}")
    ax_rtol = float(axisym_rtol)
    if not (math.isfinite(ax_rtol) and 0.0 <= ax_rtol <= 0.1):
        raise ValueError(f"axisym_rtol must be a number in [0, 0.1]; got {axisym_rtol!r}")
    omega = _rates(omega_B)
    single = omega.ndim == 1
    omega = np.atleast_2d(omega)
    n = omega.shape[0]
    tt = (
        np.zeros(1)
        if (t is None and single)
        else (np.arange(n, dtype=float) if t is None else _times(np.atleast_1d(t), n))
    )
    inertia = validate_inertia(inertia_B, name="inertia_B")
    T, h, D = effective_inertia(omega, inertia)
    moments, axes = principal_axes(inertia)
    kind = body_kind(moments, ax_rtol)
    fam, s, m1 = polhode_family(D, moments, kind, sep_rtol)
    w_P = omega @ axes
    h_P = w_P * moments
    nut, nut_axis = _nutation(h_P, fam, kind)
    omega_p, flip_p = _osculating_periods(T, h, moments, fam, m1, kind, w_P)

    torque_free = True
    if torque_B is not None:
        torque = np.asarray(torque_B, dtype=float)
        if torque.shape not in ((3,), (n, 3)) or not np.all(np.isfinite(torque)):
            raise ValueError(f"torque_B must be finite with shape ({n}, 3) or (3,)")
        torque_free = not np.any(torque)
    # classify_motion's periods are those of exact.omega_period / exact.flip_period (one
    # analysis instead of three; tests/test_stability.py checks the equality).
    pred_omega = pred_flip = math.nan
    if predict:
        info = classify_motion(inertia, omega[0], axisym_rtol=ax_rtol)
        pred_omega = float(info["omega_period_s"])
        pred_flip = float(info["flip_period_s"])
    flips = np.empty(0)
    if predict and torque_free and math.isfinite(pred_flip):
        flips = _flip_times(info, inertia, omega[0], float(tt[0]), float(tt[-1]), float(tt[0]))
    measured = None
    if measure and not single and n >= 2:
        measured = measure_flips(tt, omega, inertia, torque_B=torque_B, axisym_rtol=ax_rtol)
    return StabilityReadout(
        body=kind,
        moments=moments,
        axes_B=axes,
        t=tt,
        T=T,
        h_norm=h,
        D=D,
        family=fam,
        separatrix_distance=s,
        one_minus_m=m1,
        nutation=nut,
        nutation_axis=nut_axis,
        omega_period_s=omega_p,
        flip_period_s=flip_p,
        predicted_omega_period_s=pred_omega,
        predicted_flip_period_s=pred_flip,
        predicted_flip_times=flips,
        measured=measured,
        torque_free=bool(torque_free),
    )
