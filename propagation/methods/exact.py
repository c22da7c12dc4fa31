"""Method ``"exact"``: torque-free rigid-body motion in closed form (Jacobi elliptic functions).

Conventions (docs/conventions.md): ``q = q_BN = [x, y, z, w]`` scalar last, Hamilton product,
``R(q)`` maps body to inertial components (``v_N = R(q) v_B``); ``omega_B`` body rates in body
components; SI units. The equations solved are Vincenzi sec. 1 ("Rotational dynamics" with
``M = 0``, "Quaternion kinematics" ``q_dot = 1/2 q ⊗ [omega_B, 0]``); their invariants are the
conserved ``T`` and ``|h|`` of Vincenzi sec. 3 and the constant ``h_N``.

Formulation
-----------
*Principal frame.* ``principal_axes`` gives moments ``I1 < I2 < I3`` (ascending, whatever order
the body tensor has) and the proper rotation ``axes`` with ``v_B = axes v_P``. The attitude of P
is ``q_PN = q_BN ⊗ q_BP`` with ``R(q_BP) = axes``, so ``q_BN = q_PN ⊗ q_BP^-1``.

*Rates* (Landau & Lifshitz, Mechanics, §37; Jacobi). With ``N_k = sum_i I_i (I_i - I_k) w_i^2
= h^2 - 2 T I_k`` (computed exactly in rational arithmetic from the float data, so the family and
``1 - m`` are decided and formed without cancellation):

- major-axis family ``N_2 > 0`` (``h^2 > 2 T I2``): ``w1 = a1 cn u``, ``w2 = a2 sn u``,
  ``w3 = s3 a3 dn u``; ``a1^2 = N3/(I1 (I3-I1))``, ``a2^2 = N3/(I2 (I3-I2))``,
  ``a3^2 = N1/(I3 (I3-I1))``, ``lambda^2 = (I3-I2) N1/(I1 I2 I3)``,
  ``m = (I2-I1) N3/((I3-I2) N1)``, ``1-m = (I3-I1) N2/((I3-I2) N1)``;
- minor-axis family ``N_2 < 0``: ``w1 = s1 a1 dn u``, ``w2 = a2 sn u``, ``w3 = a3 cn u``;
  ``a1^2 = N3/(I1 (I3-I1))``, ``a2^2 = N1/(I2 (I2-I1))``, ``a3^2 = N1/(I3 (I3-I1))``,
  ``lambda^2 = (I2-I1) N3/(I1 I2 I3)``, ``m = (I3-I2) N1/((I2-I1) N3)``,
  ``1-m = (I3-I1)(-N2)/((I2-I1) N3)``;
- separatrix ``N_2 = 0`` exactly (``m = 1``): ``w1 = s1 a1 sech u``, ``w2 = a2 tanh u``,
  ``w3 = s3 a3 sech u``.

``u = u0 + du/dt (t - t0)`` with ``du/dt = s3 lambda`` (major), ``s1 lambda`` (minor),
``s1 s3 lambda`` (separatrix), ``s_k`` the sign of the component that never vanishes. The
initial phase is ``u0 = sn R_F(cn^2, dn^2, 1)`` (Carlson), on the branch ``cn < 0`` ``2K - ...``.

*Elliptic functions.* ``sn, cn, dn`` are evaluated with the descending Landen transformation
(DLMF 22.7.1-3) written in the ratio ``sc = sn/cn``, which takes the complementary parameter
``1 - m`` itself (so ``1 - m = 1e-10`` carries no rounding of ``m``) and has no subtraction. The
argument is reduced modulo the half period ``2K`` (``sn, cn`` change sign, ``dn`` is even), then
folded into ``[0, K/2]`` with ``sn(K-v) = cd v``, ``cn(K-v) = k' sd v``, ``dn(K-v) = k' nd v``
(DLMF 22.4), so every function keeps its *relative* accuracy, also the small ``cn, dn`` while the
body dwells near the intermediate axis. ``scipy.special.ellipj`` is not used: it takes ``m``
(``1 - m`` then has only ``1e-16/(1-m)`` relative accuracy) and switches to a first-order
expansion for ``1 - m < 1e-9``.

*Attitude.* ``N'`` is the inertial frame whose z axis is ``h_N`` (constant). Let Q be the
principal frame relabelled cyclically ``(e2, e3, e1)`` (a proper rotation), so its third axis is
the minor axis e1. Then ``R_N'Q = R3(psi) R1(theta) R3(phi)`` (active elementary rotations) with
``cos theta = h1/|h|``, ``tan phi = h2/h3`` (fixed by ``h_B(t)``) and the precession ``psi``
about ``h_N``. From ``omega_Q = psi_dot h_Q/|h| + theta_dot R3(-phi) e1 + phi_dot e3`` one
finds ``psi_dot = (w_Q1 sin phi + w_Q2 cos phi)/sin theta``, i.e.

    psi_dot = |h| (I2 w2^2 + I3 w3^2)/(I2^2 w2^2 + I3^2 w3^2)
            = |h|/I3 + |h| (1/I2 - 1/I3) h2^2/(h2^2 + h3^2)

(the classical formula of L&L §37 with the pole moved from e3 to e1). The pole e1 is chosen
because then, in both families, ``h2^2/(h2^2 + h3^2) = kappa sn^2/(1 + nu sn^2)`` with
``nu >= 0``, so ``psi`` is a sum of positive terms, free of cancellation even for bodies that are
nearly axisymmetric (the pole e3 gives ``1/(1 + n sn^2)`` whose closed form ``u - n/3 sn^3 R_J``
loses ``log10(1+n)`` digits, and ``n`` is unbounded as ``I2 -> I3``):

    psi(t) - psi(t0) = |h| (t - t0)/I3 + C (J(u) - J(u0)) / (du/dt),
    J(u) = int_0^u sn^2/(1 + nu sn^2) du = 1/3 sn^3 R_J(cn^2, dn^2, 1, 1 + nu sn^2),  |u| <= K,

with ``nu = I1 N3/(I3 N1)``, ``C = |h| (I3-I1) N3/(I3^2 N1)`` (major) and
``nu = I1 (I3-I2)/(I3 (I2-I1))``, ``C = |h| (I3-I2)(I3-I1)/(I3^2 (I2-I1))`` (minor and
separatrix), Carlson's ``R_J`` being ``scipy.special.elliprj``. ``J`` is extended by its
half-period ``J(u + 2K) = J(u) + 2 J(K)``, ``J(K) = R_J(0, 1-m, 1, 1+nu)/3``; on the folded half
``J(K - v) = J(K) - (v - (1-m)/(1+nu) sn^3(v)/3 R_J(cn^2, dn^2, 1, cn^2 + (1-m)/(1+nu) sn^2))
/(1+nu)`` (again only positive terms). On the separatrix ``J`` is elementary for ``|u| > 1``:
``J = (u - atan(sqrt(nu) tanh u)/sqrt(nu))/(1 + nu)``. No quadrature and no integration: every
output sample is evaluated independently (any order of times, also before ``t0``), and ``q(t)``
is a continuous function of ``t`` (``phi`` and ``psi`` are unwrapped analytically), so its sign
does not depend on the sampling.

*Limits.* Two moments equal within ``axisym_rtol * I3`` (default ``1e-12``, a documented
relative tolerance): the axisymmetric solution ``q(t) = q_h(|h| t/I_T) ⊗ q0 ⊗ q_s(sigma t)``
(rotation about the fixed ``h_N`` at ``|h|/I_T`` composed with the body spin about the symmetry
axis ``e_s`` at ``sigma = (I_T - I_S) w_s/I_T``) and ``omega_B(t)`` turned by ``-sigma t`` about
``e_s``; that branch uses the mean of the two near-equal moments, so its error is about
``axisym_rtol * (angle turned)``. All three equal: ``omega`` constant,
``q(t) = q0 ⊗ exp(omega_B t/2)``. The same constant-rate solution is used for a pure spin about
a principal axis (at most one principal component of ``omega`` above ``1e-150 |omega|``).

Accuracy near the separatrix. ``1 - m`` is formed from the data with one rounding, and the
elliptic functions keep relative accuracy ~1e-15 down to ``1 - m = 1e-300``. What is lost as
``m -> 1`` is the conditioning of the *problem*: ``K ~ ln(4/sqrt(1-m))``, and a relative change
``delta`` of the initial data changes ``1-m`` by ``delta`` relative to ``1-m``, hence ``K`` by
``delta/(2(1-m))`` and each flip time by about ``2 delta/(lambda (1-m))``. With data rounded at
``1e-16`` the motion at ``1-m = 1e-6`` is determined to ~1e-10 rad per flip (~1e-6 at
``1-m = 1e-10``). The closed form reproduces the motion of the float data itself much better:
against a 30-32-digit Taylor integration (mpmath, offline) it agreed to 1e-13 rad over
1000 s (17 flips) at ``1-m = 1e-6``, 1.1e-14 rad over 200 s (two flips) at ``1-m = 1e-10`` and
3.5e-15 rad over 60 s on the separatrix; the folded ``J`` costs at most ``eps/(1-m)^(1/4)``.
An integrator's truncation errors get the amplification above (DOP853 at rtol 1e-13 is off by
5e-11 rad after one flip at ``1-m = 1e-6``, 5e-8 rad after 1000 s, and on the separatrix its
error grows as ``exp(lambda t)``). For a full inertia tensor the eigendecomposition perturbs
the data by ~1e-16 relative, with the same amplification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import principal_axes, validate_inertia, validate_vector
from attitude_lab.propagation.core.limits import (
    CancelToken,
    Cost,
    WorkInputs,
    check_cancel,
    check_max_steps,
    resolve_max_steps,
)
from attitude_lab.propagation.core.quaternion import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from attitude_lab.propagation.methods.base import MethodNotApplicable, MethodResult, Problem
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_AXISYM_RTOL",
    "classify_motion",
    "flip_period",
    "omega_period",
    "run",
    "torque_free_state",
]

#: Default relative tolerance (of ``I3``) under which two principal moments count as equal.
DEFAULT_AXISYM_RTOL = 1e-12

#: Principal rate components below this fraction of the largest count as zero (pure spin).
_TINY = 1e-150

#: Deepest Landen level: stop when the modulus is below this (its square is then < 1e-18).
_LANDEN_K_STOP = 1e-9

_NOT_APPLICABLE = (
    "method 'exact' is the torque-free closed form; this scenario has a torque: "
    "use 'rk45' or 'slewing'"
)


# --------------------------------------------------------------------------------------------
# Jacobi elliptic functions with the complementary parameter m1 = 1 - m
# --------------------------------------------------------------------------------------------


def _landen_levels(m1: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """AGM sequences ``a_n, b_n`` (``a_0 = 1``, ``b_0 = sqrt(m1)``), down to a negligible modulus.

    The Landen modulus of level ``n+1`` is ``k_{n+1} = (a_n - b_n)/(a_n + b_n)``; ``1 + k_{n+1}
    = a_n/a_{n+1}`` and ``1 - k_{n+1} = b_n/a_{n+1}`` (DLMF 22.7, 19.8). ``K = pi/(2 a_L)``.
    """
    a = [1.0]
    b = [math.sqrt(m1)]
    for _ in range(64):
        an, bn = a[-1], b[-1]
        k_next = (an - bn) / (an + bn)
        a.append(0.5 * (an + bn))
        b.append(math.sqrt(an * bn))
        if k_next < _LANDEN_K_STOP:
            break
    return np.array(a), np.array(b)


def _sncndn_folded(
    v: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``sn, cn, dn`` of ``v`` in ``[0, K/2]`` (shape kept), each to ~1e-15 relative accuracy.

    Descending Landen (DLMF 22.7.1-3) in the ratio ``t = sc = sn/cn``: from level ``n+1`` to
    ``n``, ``dn_n = (b_n t^2 + a_{n+1})/(a_n t^2 + a_{n+1})`` and
    ``t_n = t_{n+1} a_n/(a_{n+1} dn_{n+1})``; at the deepest level the functions are circular,
    ``t = tan(a_L v)``. On ``[0, K/2]`` the ratio stays finite and no step subtracts.
    """
    depth = a.shape[0] - 1
    t = np.tan(v * a[depth])
    dn = np.ones_like(t)
    for n in range(depth - 1, -1, -1):
        t2 = t * t
        dn_next = (b[n] * t2 + a[n + 1]) / (a[n] * t2 + a[n + 1])
        t = t * (a[n] / a[n + 1]) / dn
        dn = dn_next
    cn = 1.0 / np.sqrt(1.0 + t * t)
    return t * cn, cn, dn


# --------------------------------------------------------------------------------------------
# Setting up the motion
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Motion:
    """Constants of one torque-free motion (internal; see the module docstring for symbols)."""

    regime: str  # spherical | pure-spin | oblate | prolate | major | minor | separatrix
    moments: NDArray[np.float64]  # (3,) ascending principal moments
    axes: NDArray[np.float64]  # (3, 3) principal axes as columns, body components
    omega_P: NDArray[np.float64]  # (3,) initial principal-frame rates
    h_norm: float
    # triaxial elliptic constants (zero where unused)
    m: float = 0.0
    m1: float = 1.0
    K: float = math.inf
    lam: float = 0.0  # |du/dt|
    udot: float = 0.0  # du/dt (signed)
    amp: tuple[float, float, float] = (0.0, 0.0, 0.0)
    signs: tuple[float, float, float] = (1.0, 1.0, 1.0)
    u0: float = 0.0
    nu: float = 0.0
    coef: float = 0.0  # C of psi
    J_K: float = 0.0
    landen_a: NDArray[np.float64] | None = None
    landen_b: NDArray[np.float64] | None = None


def _check_rtol(axisym_rtol: float) -> float:
    try:
        rtol = float(axisym_rtol)
    except (TypeError, ValueError) as exc:
        raise ValueError("axisym_rtol must be a number") from exc
    if not (math.isfinite(rtol) and 0.0 <= rtol <= 0.1):
        raise ValueError(f"axisym_rtol must be a number in [0, 0.1]; got {axisym_rtol!r}")
    return rtol


def _sign(x: float) -> float:
    return -1.0 if x < 0.0 else 1.0


def _analyse(inertia_B: ArrayLike, omega0_B: ArrayLike, axisym_rtol: float) -> _Motion:
    """Classify the motion and compute its constants (exact rationals where it matters)."""
    # scipy.special is a heavy import only the closed form needs: off the rk45 path (start-up)
    from scipy.special import elliprf, elliprj

    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega0 = validate_vector(omega0_B, name="omega0_B")
    rtol = _check_rtol(axisym_rtol)
    moments, axes = principal_axes(inertia)
    w = axes.T @ omega0
    i1, i2, i3 = (float(x) for x in moments)
    h_norm = float(np.linalg.norm(moments * w))

    def simple(regime: str, **elliptic: Any) -> _Motion:
        # Regimes with closed-form circular motion need only the shared constants; the
        # triaxial ones add their elliptic constants.
        return _Motion(
            regime=regime, moments=moments, axes=axes, omega_P=w, h_norm=h_norm, **elliptic
        )

    tol = rtol * i3
    if i3 - i1 <= tol:
        return simple("spherical")
    if i2 - i1 <= tol:
        return simple("oblate")
    if i3 - i2 <= tol:
        return simple("prolate")
    # Components below _TINY |omega| count as zero: their squares would underflow, and the motion
    # is then a pure spin to within that size for longer than any physical run.
    if np.count_nonzero(np.abs(w) > _TINY * float(np.max(np.abs(w)))) <= 1:
        return simple("pure-spin")

    # N_k = h^2 - 2 T I_k, exactly for the float data (family and 1-m without cancellation).
    fi = [Fraction(x) for x in (i1, i2, i3)]
    fw2 = [Fraction(float(x)) ** 2 for x in w]
    n1, n2, n3 = (sum(fi[i] * (fi[i] - fi[k]) * fw2[i] for i in range(3)) for k in range(3))
    n3 = -n3  # N3 := 2 T (I3 - D) >= 0
    d21, d31, d32 = fi[1] - fi[0], fi[2] - fi[0], fi[2] - fi[1]
    s1, s3 = _sign(float(w[0])), _sign(float(w[2]))
    if n2 > 0:
        regime = "major"
        amp2 = (n3 / (fi[0] * d31), n3 / (fi[1] * d32), n1 / (fi[2] * d31))
        lam2 = d32 * n1 / (fi[0] * fi[1] * fi[2])
        m_f, m1_f = d21 * n3 / (d32 * n1), d31 * n2 / (d32 * n1)
        nu_f = fi[0] * n3 / (fi[2] * n1)
        coef_f = d31 * n3 / (fi[2] ** 2 * n1)
        signs = (1.0, 1.0, s3)
        udot_sign = s3
    else:
        regime = "minor" if n2 < 0 else "separatrix"
        amp2 = (n3 / (fi[0] * d31), n1 / (fi[1] * d21), n1 / (fi[2] * d31))
        lam2 = d21 * n3 / (fi[0] * fi[1] * fi[2])
        m_f, m1_f = d32 * n1 / (d21 * n3), d31 * (-n2) / (d21 * n3)
        nu_f = fi[0] * d32 / (fi[2] * d21)
        coef_f = d32 * d31 / (fi[2] ** 2 * d21)
        if regime == "minor":
            signs = (s1, 1.0, 1.0)
            udot_sign = s1
        else:
            signs = (s1, 1.0, s3)
            udot_sign = s1 * s3
    m1 = float(m1_f)
    if regime != "separatrix" and m1 == 0.0:  # 1-m below the smallest float: the separatrix
        regime = "separatrix"
        signs = (s1, 1.0, s3)
        udot_sign = s1 * s3
    amp = (math.sqrt(float(amp2[0])), math.sqrt(float(amp2[1])), math.sqrt(float(amp2[2])))
    lam = math.sqrt(float(lam2))
    nu = float(nu_f)
    coef = h_norm * float(coef_f)
    # Phase: (s, c, d) = (sn u0, cn u0, dn u0) read off the initial rates.
    with np.errstate(divide="ignore", invalid="ignore"):
        wa = np.asarray(w) / np.asarray(amp)
    if regime == "major":
        s, c, d = float(wa[1]), float(wa[0]), abs(float(wa[2]))
    elif regime == "minor":
        s, c, d = float(wa[1]), float(wa[2]), abs(float(wa[0]))
    else:
        s, c, d = float(wa[1]), abs(float(wa[0])), abs(float(wa[2]))
    s = float(np.clip(s, -1.0, 1.0))
    u_abs = abs(s) * float(elliprf(c * c, d * d, 1.0))
    if not all(math.isfinite(x) for x in (s, c, d, lam, nu, coef, u_abs)) or lam == 0.0:
        return simple("pure-spin")  # safety net; _TINY should prevent this

    def triaxial(u: float, **more: Any) -> _Motion:
        # The elliptic constants of both triaxial cases; u = |u0|, its sign that of sn u0.
        return simple(
            regime,
            lam=lam,
            udot=udot_sign * lam,
            amp=amp,
            signs=signs,
            u0=math.copysign(u, s),
            nu=nu,
            coef=coef,
            **more,
        )

    if regime == "separatrix":
        return triaxial(u_abs, m=1.0, m1=0.0)
    la, lb = _landen_levels(m1)
    k_half = math.pi / (2.0 * la[-1])
    if c < 0.0:
        u_abs = 2.0 * k_half - u_abs
    return triaxial(
        u_abs,
        m=float(m_f),
        m1=m1,
        K=k_half,
        J_K=float(elliprj(0.0, m1, 1.0, 1.0 + nu)) / 3.0,
        landen_a=la,
        landen_b=lb,
    )


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------


def _elliptic_phase(
    mo: _Motion, u: NDArray[np.float64]
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """``sn u, cn u, dn u, J(u)``, and the half-period index ``j2`` and ``sn`` of the reduced
    argument ``r2 = u - 2K j2`` in ``[-K, K)`` (for the unwrapped ``phi``), shapes of ``u``."""
    # scipy.special is a heavy import only the closed form needs: off the rk45 path (start-up)
    from scipy.special import elliprj

    big_k = mo.K
    j2 = np.floor((u + big_k) / (2.0 * big_k))
    r2 = u - (2.0 * big_k) * j2
    sgn = np.where(r2 < 0.0, -1.0, 1.0)
    x = np.abs(r2)
    far = x > 0.5 * big_k
    v = np.where(far, big_k - x, x)
    if mo.landen_a is None or mo.landen_b is None:  # only the separatrix has no Landen levels
        raise RuntimeError(f"no Landen levels for the {mo.regime!r} regime")
    s, c, d = _sncndn_folded(v, mo.landen_a, mo.landen_b)
    kp = math.sqrt(mo.m1)
    sn_x = np.where(far, c / d, s)
    cn_x = np.where(far, kp * s / d, c)
    dn_x = np.where(far, kp / d, d)
    g = mo.m1 / (1.0 + mo.nu)
    s2, c2 = s * s, c * c
    p = np.where(far, c2 + g * s2, 1.0 + mo.nu * s2)
    rj = elliprj(c2, d * d, 1.0, p) * (s2 * s) / 3.0
    j_x = np.where(far, mo.J_K - (v - g * rj) / (1.0 + mo.nu), rj)
    parity = 1.0 - 2.0 * np.mod(j2, 2.0)
    sn_r2 = sgn * sn_x
    return parity * sn_r2, parity * cn_x, dn_x, 2.0 * mo.J_K * j2 + sgn * j_x, j2, sn_r2, cn_x


def _separatrix_phase(mo: _Motion, u: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``tanh u, sech u, J(u)`` on the separatrix (``m = 1``)."""
    # scipy.special is a heavy import only the closed form needs: off the rk45 path (start-up)
    from scipy.special import elliprj

    au = np.abs(u)
    e = np.exp(-2.0 * au)
    th = np.sign(u) * (1.0 - e) / (1.0 + e)
    sech = 2.0 * np.sqrt(e) / (1.0 + e)
    small = au <= 1.0
    ths = np.where(small, th, 0.0)
    sechs = np.where(small, sech, 1.0)
    j_small = elliprj(sechs**2, sechs**2, 1.0, 1.0 + mo.nu * ths**2) * ths**3 / 3.0
    rnu = math.sqrt(mo.nu)
    j_big = np.sign(u) * (au - np.arctan(rnu * np.abs(th)) / rnu) / (1.0 + mo.nu)
    return th, sech, np.where(small, j_small, j_big)


def _triaxial_angles(
    mo: _Motion, tau: NDArray[np.float64]
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Principal rates ``(N, 3)`` and the angles ``theta, phi, dpsi`` ``(N,)`` at ``t0 + tau``."""
    u = mo.u0 + mo.udot * tau
    a1, a2, a3 = mo.amp
    s1, _, s3 = mo.signs
    i1, i2, i3 = mo.moments
    if mo.regime == "separatrix":
        sn, sech, jj = _separatrix_phase(mo, u)
        ju0 = _separatrix_phase(mo, np.array([mo.u0]))[2][0]
        w1, w2, w3 = s1 * a1 * sech, a2 * sn, s3 * a3 * sech
    else:
        sn, cn, dn, jj, j2, sn_r2, cn_r2 = _elliptic_phase(mo, u)
        ju0 = _elliptic_phase(mo, np.array([mo.u0]))[3][0]
        if mo.regime == "major":
            w1, w2, w3 = a1 * cn, a2 * sn, s3 * a3 * dn
        else:
            w1, w2, w3 = s1 * a1 * dn, a2 * sn, a3 * cn
    h1, h2, h3 = i1 * w1, i2 * w2, i3 * w3
    theta = np.arctan2(np.hypot(h2, h3), h1)
    if mo.regime == "minor":
        # h3 = I3 a3 cn changes sign: unwrap with the half-period index (cn(r2) >= 0).
        phi = np.pi * j2 + np.arctan2(i2 * a2 * sn_r2, i3 * a3 * cn_r2)
    elif s3 > 0.0:
        phi = np.arctan2(h2, h3)
    else:  # h3 < 0 throughout: keep phi continuous around pi
        phi = np.pi - np.arctan2(h2, -h3)
    dpsi = mo.h_norm * tau / i3 + mo.coef * (jj - ju0) / mo.udot
    return np.stack([w1, w2, w3], axis=-1), theta, phi, dpsi


def _euler313_quat(psi: NDArray, theta: NDArray, phi: NDArray) -> NDArray[np.float64]:
    """``qz(psi) ⊗ qx(theta) ⊗ qz(phi)``, i.e. ``R = R3(psi) R1(theta) R3(phi)``, ``(N, 4)``."""
    ch, sh = np.cos(0.5 * theta), np.sin(0.5 * theta)
    dif, summ = 0.5 * (psi - phi), 0.5 * (psi + phi)
    return np.stack([sh * np.cos(dif), sh * np.sin(dif), ch * np.sin(summ), ch * np.cos(summ)], -1)


def _constant_rate(q0: NDArray, omega_B: NDArray, tau: NDArray) -> NDArray[np.float64]:
    """``q0 ⊗ exp(omega_B tau / 2)`` for a constant body rate, ``(N, 4)``."""
    rate = float(np.linalg.norm(omega_B))
    if rate == 0.0:
        return np.broadcast_to(q0, tau.shape + (4,)).copy()
    half = 0.5 * rate * tau
    step = np.concatenate([np.sin(half)[:, None] * (omega_B / rate), np.cos(half)[:, None]], -1)
    return quat_multiply(q0, step)


def _axisymmetric(
    mo: _Motion, tau: NDArray, q0: NDArray, omega0: NDArray, inertia: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axisymmetric top: precession about ``h_N`` at ``|h|/I_T`` composed with the body spin
    ``sigma = (I_T - I_S) w_s / I_T`` about the symmetry axis ``e_s``; ``omega_B`` turns by
    ``-sigma t`` about ``e_s``."""
    n = tau.shape[0]
    k_s = 2 if mo.regime == "oblate" else 0
    i_s = float(mo.moments[k_s])
    i_t = 0.5 * (float(np.sum(mo.moments)) - i_s)  # mean of the two (near-)equal moments
    e_s = mo.axes[:, k_s]
    w_s = float(e_s @ omega0)
    sigma = (i_t - i_s) * w_s / i_t
    h_B = inertia @ omega0
    h_norm = float(np.linalg.norm(h_B))
    if h_norm == 0.0:
        return np.broadcast_to(q0, (n, 4)).copy(), np.zeros((n, 3))
    h_hat_N = quat_rotate(q0, h_B / h_norm)
    q = quat_multiply(
        quat_multiply(quat_from_axis_angle(h_hat_N, h_norm * tau / i_t), q0),
        quat_from_axis_angle(e_s, sigma * tau),
    )
    ang = -sigma * tau  # Rodrigues rotation of omega0 about e_s
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    omega = omega0 * c + np.cross(e_s, omega0) * s + (1.0 - c) * (e_s * w_s)
    return q, omega


#: Samples per evaluation chunk: the ~40 temporaries of a chunk stay in cache (2-6x faster
#: at 1e6 samples than one pass over the whole array).
_CHUNK = 16384
#: Samples per cancel check in :func:`run` (a multiple of ``_CHUNK``: the same evaluation
#: chunks as one pass; ~40 ms of work).
_RUN_CHUNK = 4 * _CHUNK


def _triaxial(
    mo: _Motion, tau: NDArray, q0: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``q_BN = c0 ⊗ e(psi, theta, phi) ⊗ q_BQ^-1`` with ``c0 = q0 ⊗ q_BQ ⊗ e0^-1``."""
    # scipy.spatial imports scipy.linalg: loaded by the triaxial closed form only, so that an
    # rk45 run leaves it unimported (start-up, tests/test_startup.py)
    from scipy.spatial.transform import Rotation

    _, theta0, phi0, _ = _triaxial_angles(mo, np.zeros(1))
    q_bq = Rotation.from_matrix(mo.axes[:, [1, 2, 0]]).as_quat()  # Q = (e2, e3, e1): proper
    e0 = _euler313_quat(np.zeros(1), theta0, phi0)[0]
    c0 = quat_multiply(quat_multiply(q0, q_bq), quat_conjugate(e0))
    # q is linear in e: one 4x4 matrix (columns: images of the basis quaternions).
    mat = quat_multiply(quat_multiply(c0, np.eye(4)), quat_conjugate(q_bq)).T
    four_pi = 4.0 * np.pi
    n = tau.shape[0]
    q = np.empty((n, 4))
    omega = np.empty((n, 3))
    for start in range(0, n, _CHUNK):
        sl = slice(start, start + _CHUNK)
        omega_P, theta, phi, dpsi = _triaxial_angles(mo, tau[sl])
        # e has period 4 pi in psi and in phi. Reducing both first keeps (psi -+ phi)/2
        # consistent to ~eps (h_N then stays fixed to ~1e-15 rather than eps * psi); the
        # reduction error is a common shift of psi, i.e. a rotation about h_N.
        e = _euler313_quat(np.remainder(dpsi, four_pi), theta, np.remainder(phi, four_pi))
        q[sl] = e @ mat.T
        omega[sl] = omega_P @ mo.axes.T
    return q, omega


def _evaluate(
    mo: _Motion,
    tau: NDArray[np.float64],
    q0: NDArray[np.float64],
    omega0: NDArray[np.float64],
    inertia: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``q (N, 4)``, ``omega_B (N, 3)`` at ``t0 + tau`` for the analysed motion ``mo``."""
    if mo.regime in ("spherical", "pure-spin"):
        return _constant_rate(q0, omega0, tau), np.broadcast_to(omega0, tau.shape + (3,)).copy()
    if mo.regime in ("oblate", "prolate"):
        return _axisymmetric(mo, tau, q0, omega0, inertia)
    return _triaxial(mo, tau, q0)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def torque_free_state(
    t: ArrayLike,
    q0: ArrayLike,
    omega0_B: ArrayLike,
    inertia_B: ArrayLike,
    *,
    t0: float = 0.0,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closed-form torque-free attitude and rates at the times ``t``.

    Parameters
    ----------
    t : (N,) times [s], finite, in any order (also before ``t0``); a scalar counts as (1,).
    q0 : (4,) ``q_BN`` at ``t0``, scalar last (normalised here).
    omega0_B : (3,) body rates at ``t0`` [rad/s].
    inertia_B : (3, 3) inertia [kg m^2] (products of inertia allowed) or (3,) principal moments.
    t0 : epoch of ``q0`` and ``omega0_B`` [s].
    axisym_rtol : two principal moments within ``axisym_rtol * I3`` count as equal (then the
        axisymmetric or spherical closed form is used); in ``[0, 0.1]``.

    Returns
    -------
    q : (N, 4) unit ``q_BN``, a continuous function of ``t`` (same sign whatever the sampling).
    omega_B : (N, 3) body rates [rad/s].
    """
    tt = np.asarray(t, dtype=float)
    if tt.ndim > 1:
        raise ValueError(f"t must be a 1-D array of times; got shape {tt.shape}")
    tt = np.atleast_1d(tt)
    if not np.all(np.isfinite(tt)):
        raise ValueError("t must be finite")
    if not math.isfinite(float(t0)):
        raise ValueError(f"t0 must be a finite time; got {t0!r}")
    q_init = quat_normalize(validate_vector(q0, name="q0", size=4), name="q0")
    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega0 = validate_vector(omega0_B, name="omega0_B")
    mo = _analyse(inertia, omega0, axisym_rtol)
    return _evaluate(mo, tt - float(t0), q_init, omega0, inertia)


def classify_motion(
    inertia_B: ArrayLike, omega0_B: ArrayLike, *, axisym_rtol: float = DEFAULT_AXISYM_RTOL
) -> dict[str, Any]:
    """What kind of torque-free motion ``omega0_B`` starts, as a dict of strings and floats.

    ``inertia_B`` (3, 3) [kg m^2] or (3,) principal moments; ``omega0_B`` (3,) body rates [rad/s].

    ``regime``: ``"spherical"`` (three equal moments), ``"axisymmetric-oblate"`` (``I1 = I2``,
    symmetry axis = major axis), ``"axisymmetric-prolate"`` (``I2 = I3``), ``"pure-spin"``
    (rates along one principal axis of a triaxial body), ``"major-axis"`` (``h^2 > 2 T I2``),
    ``"minor-axis"`` (``h^2 < 2 T I2``), ``"separatrix"`` (``h^2 = 2 T I2`` exactly in the float
    data). Also ``m`` and ``one_minus_m`` (elliptic parameter; nan outside the triaxial
    regimes), ``K`` [-], ``omega_period_s`` and ``flip_period_s`` (see :func:`omega_period`,
    :func:`flip_period`), ``moments`` (ascending principal moments, list).
    """
    return _summary(_analyse(inertia_B, omega0_B, axisym_rtol))


def _summary(mo: _Motion) -> dict[str, Any]:
    names = {
        "oblate": "axisymmetric-oblate",
        "prolate": "axisymmetric-prolate",
        "major": "major-axis",
        "minor": "minor-axis",
    }
    triaxial = mo.regime in ("major", "minor", "separatrix")
    return {
        "regime": names.get(mo.regime, mo.regime),
        "m": mo.m if triaxial else math.nan,
        "one_minus_m": mo.m1 if triaxial else math.nan,
        "K": mo.K if triaxial else math.nan,
        "omega_period_s": _omega_period(mo),
        "flip_period_s": _flip_period(mo),
        "moments": [float(x) for x in mo.moments],
    }


def _omega_period(mo: _Motion) -> float:
    if mo.regime in ("major", "minor"):
        return 4.0 * mo.K / mo.lam
    if mo.regime in ("oblate", "prolate"):
        k_s = 2 if mo.regime == "oblate" else 0
        i_s = float(mo.moments[k_s])
        i_t = 0.5 * float(np.sum(mo.moments) - i_s)
        w = mo.omega_P
        w_s = float(w[k_s])
        w_t = float(np.hypot(*np.delete(w, k_s)))
        rate = abs((i_s - i_t) * w_s / i_t)
        return 2.0 * math.pi / rate if (rate > 0.0 and w_t > 0.0) else math.inf
    return math.inf


def _flip_period(mo: _Motion) -> float:
    return 2.0 * mo.K / mo.lam if mo.regime in ("major", "minor") else math.inf


def omega_period(
    inertia_B: ArrayLike, omega0_B: ArrayLike, *, axisym_rtol: float = DEFAULT_AXISYM_RTOL
) -> float:
    """Period [s] of ``omega_B(t)``: the least ``P > 0`` with ``omega_B(t + P) = omega_B(t)``.

    ``inertia_B`` (3, 3) [kg m^2] or (3,) principal moments; ``omega0_B`` (3,) body rates [rad/s].

    Triaxial body off the separatrix: ``P = 4 K(m) / lambda`` (Landau & Lifshitz §37, with
    ``lambda`` and ``m`` of the family, module docstring); in ``P`` the polhode is traced once
    and the body makes two Dzhanibekov flips (see :func:`flip_period`). Axisymmetric body:
    ``P = 2 pi I_T / |(I_S - I_T) w_s|``, the period of the body-cone motion. ``inf`` where
    ``omega_B`` is constant or never returns: spherical body, pure spin about a principal axis
    (also the transverse pure spin of an axisymmetric body), and on the separatrix, where the
    motion tends asymptotically to the intermediate-axis spin (infinite period).
    """
    return _omega_period(_analyse(inertia_B, omega0_B, axisym_rtol))


def flip_period(
    inertia_B: ArrayLike, omega0_B: ArrayLike, *, axisym_rtol: float = DEFAULT_AXISYM_RTOL
) -> float:
    """Time [s] between two successive Dzhanibekov flips: ``2 K(m) / lambda = omega_period / 2``.

    ``inertia_B`` (3, 3) [kg m^2] or (3,) principal moments; ``omega0_B`` (3,) body rates [rad/s].

    A flip is a sign change of the intermediate-axis rate ``w2 = a2 sn u`` (zeros at
    ``u = 0, 2K, 4K, ...``); the body flips over and back once per :func:`omega_period`. For a
    spin near the minor or major axis the same number is the time between successive
    reversals of ``w2`` (no visible flip). ``inf`` where there is no intermediate axis
    (axisymmetric or spherical body), for pure spins and on the separatrix.
    """
    return _flip_period(_analyse(inertia_B, omega0_B, axisym_rtol))


def run(
    problem: Problem,
    *,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """The ``"exact"`` method (contract of :mod:`propagation.methods.base`): closed form, no steps.

    ``axisym_rtol``: see :func:`torque_free_state`. ``rtol``/``atol`` are accepted so a caller
    that passes tolerances to every method need not special-case this one; they are ignored (a
    closed form has no tolerance) and a note says so. ``max_steps`` bounds the closed-form
    evaluations (one per sample; ``None``: :data:`~propagation.core.limits.DEFAULT_MAX_STEPS`);
    ``cancel`` is checked between chunks of :data:`_RUN_CHUNK` samples. Raises
    :class:`MethodNotApplicable` when the problem has a torque.
    """
    if not problem.torque_free:
        raise MethodNotApplicable(_NOT_APPLICABLE)
    limit = resolve_max_steps(max_steps)
    check_max_steps("exact", "closed-form evaluations (one per sample)", problem.t.shape[0], limit)
    check_cancel(cancel)
    mo = _analyse(problem.inertia_B, problem.omega0_B, axisym_rtol)
    tau = problem.t - problem.t[0]
    q = np.empty((tau.shape[0], 4))
    omega = np.empty((tau.shape[0], 3))
    for start in range(0, tau.shape[0], _RUN_CHUNK):
        check_cancel(cancel)
        sl = slice(start, start + _RUN_CHUNK)
        q[sl], omega[sl] = _evaluate(mo, tau[sl], problem.q0, problem.omega0_B, problem.inertia_B)
    info = _summary(mo)
    notes = [f"closed form, regime {info['regime']}"]
    if mo.regime in ("major", "minor", "separatrix"):
        notes.append(f"Jacobi elliptic solution, m = {mo.m:.17g}, 1-m = {mo.m1:.3e}")
    if rtol is not None or atol is not None:
        notes.append("rtol/atol ignored: the closed form has no tolerance")
    extra: dict[str, Any] = {
        "exact_regime": info["regime"],
        "elliptic_m": info["m"],
        "elliptic_one_minus_m": info["one_minus_m"],
        "omega_period_s": info["omega_period_s"],
        "flip_period_s": info["flip_period_s"],
    }
    return MethodResult(
        q=q, omega_B=omega, n_steps=int(tau.shape[0]), n_fev=0, notes=notes, extra=extra
    )


#: CPU seconds per closed-form sample (bench_limits.py).
SECONDS_PER_SAMPLE = 0.6e-6


def cost(inputs: WorkInputs) -> Cost:
    """Cost model of ``"exact"``: one closed-form evaluation per output sample."""
    return Cost(
        inputs.n_float,
        inputs.n_float * SECONDS_PER_SAMPLE,
        f"exact: {inputs.samples} closed-form evaluations (one per sample)",
    )
