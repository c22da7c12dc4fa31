"""Poinsot's construction of torque-free motion, in the inertial frame (issue 9, section 1).

Conventions (docs/conventions.md): ``q_BN = [x, y, z, w]`` scalar last, ``R(q)`` maps body to
inertial components (``v_N = R(q) v_B``); ``omega_B`` body rates [rad/s]; inertia ``(3, 3)``
[kg m^2] in body axes; SI units.

Geometry (Vincenzi sec. 3; Landau & Lifshitz, Mechanics, §37):

* The *Poinsot ellipsoid* ``omega^T I omega = 2 T`` is fixed in the body, centred at the fixed
  point, with semi-axes ``sqrt(2 T / I_i)`` along the principal axes. Posed by ``q_BN`` its
  points are ``R(q) x_B``.
* The *invariable plane* ``x . n = d`` with ``n = h_N / |h|`` and ``d = 2 T / |h|``: since
  ``omega . h = omega^T I omega = 2 T``, the tip of ``omega_N`` lies on it.
* The *contact point* ``omega_N = R(q) omega_B`` lies on both; the ellipsoid's outward normal
  there is the gradient ``2 I omega`` (body), i.e. ``h`` (inertial ``h_N``), the plane's normal:
  the plane is tangent to the ellipsoid at ``omega_N``.
* *Rolling without slipping*: the material point of the body at ``omega_N`` has velocity
  ``omega_N x omega_N = 0`` (it lies on the instantaneous axis), while the contact point itself
  moves along the herpolhode.
* The *polhode* is the contact point's path on the ellipsoid in body axes (``omega_B`` over the
  run); the *herpolhode* its path on the plane in inertial axes (``omega_N`` over the run).
* Axisymmetric body (moments ``I_t, I_t, I_s``): ``omega`` keeps a constant angle ``beta`` from
  the symmetry axis ``e_s``, ``tan beta = |omega_t| / |omega_s|`` (the *body cone*), and a
  constant angle ``gamma`` from ``h`` (the *space cone*); ``h`` makes ``theta`` with ``e_s``,
  ``tan theta = I_t |omega_t| / (I_s |omega_s|)``, and ``gamma = |beta - theta|`` because
  ``e_s``, ``h`` and ``omega`` are coplanar. Prolate (``I_s < I_t``): ``theta > beta``, the
  cones touch from outside (the body cone rolls on the outside of the space cone). Oblate
  (``I_s > I_t``): ``theta < beta``, the space cone lies inside the body cone, which rolls
  around it with its inner surface. The herpolhode is then a circle of radius
  ``|omega| sin gamma`` about the plane's centre ``d n``.
* Under a torque ``h_N`` and ``T`` change: the plane moves (per sample ``n(t), d(t)``) and the
  ellipsoid scales by ``sqrt(T(t) / T(t0))`` (it is ``omega^T I omega = 2 T`` at every instant).

Everything is pure numpy; meshes are ``(vertices (V, 3) float, faces (F, 3) int64)`` triangle
lists, the ellipsoid closed and wound counter-clockwise seen from outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.polhode import polhode_curve, unit_sphere_mesh
from attitude_lab.propagation.core.conversions import quat_to_dcm
from attitude_lab.propagation.core.dynamics import (
    angular_momentum_B,
    kinetic_energy,
    principal_axes,
    validate_inertia,
)
from attitude_lab.propagation.core.quaternion import quat_rotate
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_AXISYM_RTOL",
    "DEFAULT_PLANE_RTOL",
    "ConeGeometry",
    "PoinsotGeometry",
    "axisymmetric_axis",
    "cone_half_angles",
    "cone_mesh",
    "contact_point",
    "invariable_plane",
    "plane_disc_mesh",
    "plane_frames",
    "plane_grid_lines",
    "poinsot_ellipsoid_mesh",
    "poinsot_geometry",
    "poinsot_semi_axes",
    "pose_ellipsoid",
    "pose_plane",
]

#: Two principal moments within this fraction of ``I3`` count as equal (axisymmetric body).
DEFAULT_AXISYM_RTOL = 1e-9
#: The plane "moves" when its normal turns or its distance changes by more than this (rad, or
#: relative) over the run; torque-free integrator drift is far below it.
DEFAULT_PLANE_RTOL = 1e-6


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------


def _series(arr: ArrayLike, name: str, width: int) -> NDArray[np.float64]:
    """``arr`` as a finite ``(N, width)`` float array (a single ``(width,)`` row becomes N=1)."""
    try:
        out = np.asarray(arr, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, {width}) array of numbers") from exc
    if out.ndim == 1:
        out = out[None, :]
    if out.ndim != 2 or out.shape[1] != width or out.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, {width}); got shape {np.shape(arr)}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite; got NaN or infinite components")
    return out


def _unit_quats(q: ArrayLike, name: str = "q_BN") -> NDArray[np.float64]:
    out = _series(q, name, 4)
    norm = np.linalg.norm(out, axis=-1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-6)
    if bad.size:
        raise ValueError(
            f"{name} must be unit quaternions [x, y, z, w]; sample {int(bad[0])} has norm "
            f"{norm[bad[0]]:.9g}"
        )
    return out / norm[:, None]


def _positive_energy(T: NDArray[np.float64], name: str = "omega_B") -> None:
    bad = np.flatnonzero(~(T > 0.0))
    if bad.size:
        raise ValueError(
            f"{name}: kinetic energy T = {float(T[bad[0]]):.3g} J at sample {int(bad[0])} (zero "
            "rate); Poinsot's ellipsoid omega^T I omega = 2T needs T > 0"
        )


def _count(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _positive_float(value: Any, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return v


# --------------------------------------------------------------------------------------------
# Ellipsoid
# --------------------------------------------------------------------------------------------


def poinsot_semi_axes(
    inertia_B: ArrayLike, T: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Principal moments ``(3,)`` ascending, axes ``(3, 3)`` and semi-axes ``(..., 3)`` [rad/s].

    The Poinsot ellipsoid ``omega^T I omega = 2 T`` has semi-axis ``sqrt(2 T / I_k)`` along
    ``axes[:, k]`` (body components; ``axes`` proper, from
    :func:`propagation.core.dynamics.principal_axes`). ``T`` [J] is a scalar or ``(...)``, each > 0.
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    energy = np.asarray(T, dtype=float)
    if not np.all(np.isfinite(energy)) or np.any(energy <= 0.0):
        raise ValueError("T must be a positive finite kinetic energy [J] (T = 0: zero rate)")
    moments, axes = principal_axes(inertia)
    return moments, axes, np.sqrt(2.0 * energy[..., None] / moments)


def poinsot_ellipsoid_mesh(
    inertia_B: ArrayLike, T: float, *, n_lat: int = 24, n_lon: int = 48
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Mesh of the Poinsot ellipsoid ``omega^T I omega = 2 T`` in body axes [rad/s].

    Returns ``vertices (V, 3)`` (``V = 2 + (n_lat - 1) n_lon``; every vertex ``x`` satisfies
    ``x^T inertia_B x = 2 T``) and ``faces (F, 3)`` int64 (``F = 2 n_lon (n_lat - 1)``), closed
    and outward-wound; the mesh poles are on the I3 axis. Pose it with ``R(q_BN)``
    (:func:`pose_ellipsoid`). ``ValueError`` for a non-physical inertia, ``T <= 0`` (a body at
    rest has no ellipsoid) or ``n_lat < 2``, ``n_lon < 3``.
    """
    n_lat = _count(n_lat, "n_lat", 2)
    n_lon = _count(n_lon, "n_lon", 3)
    _, axes, semi = poinsot_semi_axes(inertia_B, T)
    unit, faces = unit_sphere_mesh(n_lat, n_lon)
    # x_B = axes @ (semi * unit); axes is proper, so the winding stays outward.
    return (unit * semi) @ axes.T, faces


# --------------------------------------------------------------------------------------------
# Contact point, plane
# --------------------------------------------------------------------------------------------


def contact_point(q_BN: ArrayLike, omega_B: ArrayLike) -> NDArray[np.float64]:
    """The contact point ``omega_N = R(q) omega_B`` [rad/s], ``(..., 4), (..., 3) -> (..., 3)``.

    ``q_BN`` must be unit (not checked here: a hot path; :func:`poinsot_geometry` checks).
    """
    return quat_rotate(q_BN, omega_B)


def invariable_plane(
    q_BN: ArrayLike, omega_B: ArrayLike, inertia_B: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit normal ``n = h_N / |h|`` ``(..., 3)`` and distance ``d = 2 T / |h|`` ``(...)``.

    The plane is ``x . n = d`` [rad/s], ``d`` measured from the ellipsoid's centre (the fixed
    point). ``q_BN (..., 4)`` unit, ``omega_B (..., 3)``, ``inertia_B (3, 3)``. ``ValueError``
    when ``|h| = 0`` (no plane: the body is at rest).
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    h_B = angular_momentum_B(omega_B, inertia)
    h = np.linalg.norm(h_B, axis=-1)
    if np.any(~(h > 0.0)):
        raise ValueError("omega_B: |h| = 0 (zero rate); the invariable plane is undefined")
    n = quat_rotate(q_BN, h_B) / h[..., None]
    return n, 2.0 * kinetic_energy(omega_B, inertia) / h


def _any_perpendicular(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """A unit vector perpendicular to unit ``n (3,)``: the inertial axis least aligned with it,
    made orthogonal."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    u = e - (e @ n) * n
    return u / np.linalg.norm(u)


def plane_frames(normal_N: ArrayLike) -> NDArray[np.float64]:
    """Orthonormal frames ``(N, 3, 3)`` of the plane: columns ``u, v, n`` with ``u x v = n``.

    ``normal_N (N, 3)`` unit normals. ``u_0`` is the inertial axis least aligned with ``n_0``
    made perpendicular; ``u_i`` is ``u_0`` carried by the smallest rotation taking ``n_0`` to
    ``n_i`` (so a moving plane's grid does not spin about its normal). Where ``n_i`` is nearly
    ``-n_0`` (that rotation undefined) ``u_i`` is rebuilt like ``u_0``.
    """
    n = _series(normal_N, "normal_N", 3)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    n0 = n[0]
    u0 = _any_perpendicular(n0)
    c = np.cross(n0, n)  # (N, 3)
    cos = n @ n0
    # Rodrigues for the minimal rotation a -> b: x' = x cos + c x x + c (c . x) / (1 + cos).
    denom = np.where(cos > -1.0 + 1e-8, 1.0 + cos, 1.0)
    u = u0 * cos[:, None] + np.cross(c, u0) + c * ((c @ u0) / denom)[:, None]
    flipped = np.flatnonzero(cos <= -1.0 + 1e-8)
    for i in flipped:
        u[i] = _any_perpendicular(n[i])
    u -= np.einsum("ni,ni->n", u, n)[:, None] * n  # re-orthogonalise (rounding)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    frames = np.empty((n.shape[0], 3, 3))
    frames[:, :, 0] = u
    frames[:, :, 1] = np.cross(n, u)
    frames[:, :, 2] = n
    return frames


def plane_disc_mesh(
    radius: float, *, n_seg: int = 64
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A disc of ``radius`` in plane-local coordinates ``(x, y, 0)``: ``(n_seg + 1, 3)``
    vertices (centre first) and ``(n_seg, 3)`` fan faces, wound counter-clockwise about +z
    (the plane's normal ``n``). Pose it with :func:`pose_plane`."""
    radius = _positive_float(radius, "radius")
    n_seg = _count(n_seg, "n_seg", 3)
    ang = np.linspace(0.0, 2.0 * np.pi, n_seg, endpoint=False)
    rim = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n_seg)], -1)
    vertices = np.concatenate([np.zeros((1, 3)), rim])
    k = np.arange(n_seg)
    faces = np.stack([np.zeros(n_seg, np.int64), 1 + k, 1 + (k + 1) % n_seg], -1)
    return vertices, faces.astype(np.int64)


def plane_grid_lines(radius: float, *, n_lines: int = 9) -> NDArray[np.float64]:
    """Grid segments ``(2 n_lines, 2, 3)`` clipped to the disc, plane-local ``(x, y, 0)``.

    ``n_lines`` equally spaced lines parallel to each of ``u`` and ``v`` (spacing
    ``2 radius / (n_lines + 1)``; an odd count puts one through the centre). Segment ``k`` runs
    from ``[k, 0]`` to ``[k, 1]``.
    """
    radius = _positive_float(radius, "radius")
    n_lines = _count(n_lines, "n_lines", 1)
    c = radius * np.linspace(-1.0, 1.0, n_lines + 2)[1:-1]
    half = np.sqrt(np.clip(radius**2 - c**2, 0.0, None))
    z = np.zeros(n_lines)
    along_v = np.stack([np.stack([c, -half, z], -1), np.stack([c, half, z], -1)], axis=1)
    along_u = np.stack([np.stack([-half, c, z], -1), np.stack([half, c, z], -1)], axis=1)
    return np.concatenate([along_v, along_u])


# --------------------------------------------------------------------------------------------
# Axisymmetric bodies: cones
# --------------------------------------------------------------------------------------------


def axisymmetric_axis(
    inertia_B: ArrayLike, *, axisym_rtol: float = DEFAULT_AXISYM_RTOL
) -> tuple[str, NDArray[np.float64], float, float] | None:
    """``(shape, e_s (3,), I_s, I_t)`` of an axisymmetric body, or ``None``.

    ``shape`` is ``"oblate"`` (``I1 = I2 < I3``: symmetry axis = major axis, ``I_s > I_t``) or
    ``"prolate"`` (``I1 < I2 = I3``: symmetry axis = minor axis, ``I_s < I_t``); two moments
    count as equal within ``axisym_rtol * I3``. ``e_s`` is a unit body vector (sign arbitrary),
    ``I_t`` the mean of the two equal moments. ``None`` for a triaxial or a spherical body (a
    sphere has no symmetry axis: every axis is one).
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    moments, axes = principal_axes(inertia)
    i1, i2, i3 = (float(x) for x in moments)
    tol = float(axisym_rtol) * i3
    if i3 - i1 <= tol:
        return None
    if i2 - i1 <= tol:
        return "oblate", axes[:, 2].copy(), i3, 0.5 * (i1 + i2)
    if i3 - i2 <= tol:
        return "prolate", axes[:, 0].copy(), i1, 0.5 * (i2 + i3)
    return None


def _angle_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle [rad] between vectors ``(..., 3)``, by atan2 (accurate near 0 and pi)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def cone_half_angles(
    omega_B: ArrayLike,
    inertia_B: ArrayLike,
    symmetry_axis_B: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Body-cone, space-cone and nutation half-angles [rad] of an axisymmetric body, ``(...)``.

    ``omega_B (..., 3)``; ``symmetry_axis_B (3,)`` (:func:`axisymmetric_axis`; its sign is
    taken along ``omega``'s axial component, so every angle is in ``[0, pi/2]``).
    ``beta`` = angle of ``omega`` from the symmetry axis (body cone), ``gamma`` = angle of
    ``omega`` from ``h`` (space cone; frame-free, so ``h_B`` serves), ``theta`` = angle of ``h``
    from the symmetry axis (nutation). Closed forms: ``tan beta = |w_t| / |w_s|``,
    ``tan theta = I_t |w_t| / (I_s |w_s|)``, ``gamma = |beta - theta|``.
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega = np.asarray(omega_B, dtype=float)
    e_s = np.asarray(symmetry_axis_B, dtype=float)
    e_s = e_s / np.linalg.norm(e_s)
    w_s = omega @ e_s
    sign = np.where(w_s < 0.0, -1.0, 1.0)[..., None]
    axis = sign * e_s
    h_B = angular_momentum_B(omega, inertia)
    return _angle_between(omega, axis), _angle_between(omega, h_B), _angle_between(h_B, axis)


def cone_mesh(
    axis: ArrayLike, half_angle: float, slant: float, *, n_seg: int = 48
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Lateral surface of a right circular cone, apex at the origin: ``(n_seg + 1, 3)``
    vertices (apex first, then the rim at distance ``slant`` from the apex along the surface)
    and ``(n_seg, 3)`` faces. ``axis (3,)`` (normalised here), ``half_angle`` in ``[0, pi/2]``
    [rad]; a zero angle gives a degenerate (line) cone, which is the truth for a pure spin."""
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0.0:
        raise ValueError(f"axis must be a non-zero finite 3-vector; got {axis!r}")
    a = a / np.linalg.norm(a)
    ha = float(half_angle)
    if not (math.isfinite(ha) and 0.0 <= ha <= 0.5 * math.pi):
        raise ValueError(f"half_angle must be in [0, pi/2] rad; got {half_angle!r}")
    slant = _positive_float(slant, "slant")
    n_seg = _count(n_seg, "n_seg", 3)
    u = _any_perpendicular(a)
    v = np.cross(a, u)
    ang = np.linspace(0.0, 2.0 * np.pi, n_seg, endpoint=False)
    radial = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v
    rim = slant * (math.cos(ha) * a + math.sin(ha) * radial)
    k = np.arange(n_seg)
    faces = np.stack([np.zeros(n_seg, np.int64), 1 + k, 1 + (k + 1) % n_seg], -1)
    return np.concatenate([np.zeros((1, 3)), rim]), faces.astype(np.int64)


@dataclass(frozen=True, eq=False)
class ConeGeometry:
    """Body and space cones of a torque-free axisymmetric body (Poinsot, Vincenzi sec. 3).

    shape : ``"prolate"`` (``I_s < I_t``) or ``"oblate"`` (``I_s > I_t``).
    contact : ``"outside"`` (prolate: the body cone rolls on the outside of the space cone) or
        ``"inside"`` (oblate: the space cone lies inside the body cone).
    I_s, I_t : symmetry and transverse moments [kg m^2].
    symmetry_axis_B : (3,) unit symmetry axis, body components, signed along ``omega``.
    body_half_angle, space_half_angle, nutation : ``beta``, ``gamma``, ``theta`` [rad] at the
        first sample (constant in torque-free motion; see :func:`cone_half_angles`).
    body_half_angle_t, space_half_angle_t : (N,) the same angles at every sample.
    body_vertices_B, body_faces : the body cone in body axes (pose with ``R(q)``), slant
        ``|omega|`` so its rim passes through the contact point.
    space_vertices_N, space_faces : the space cone about ``h_N / |h|`` at the first sample,
        inertial axes, same slant.
    """

    shape: str
    contact: str
    I_s: float
    I_t: float
    symmetry_axis_B: NDArray[np.float64]
    body_half_angle: float
    space_half_angle: float
    nutation: float
    body_half_angle_t: NDArray[np.float64]
    space_half_angle_t: NDArray[np.float64]
    body_vertices_B: NDArray[np.float64]
    body_faces: NDArray[np.int64]
    space_vertices_N: NDArray[np.float64]
    space_faces: NDArray[np.int64]


# --------------------------------------------------------------------------------------------
# Everything for one trajectory
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PoinsotGeometry:
    """Poinsot's construction for one trajectory, ``N`` samples (see the module docstring).

    Body-axes items are posed into the inertial frame by ``R_NB[i]`` (and scaled by
    ``ellipsoid_scale[i]``); plane-local items (``(x, y, 0)`` in the frame ``u, v, n``) by
    ``plane_frame_N[i]`` and ``plane_centre_N[i]`` (:func:`pose_ellipsoid`, :func:`pose_plane`).

    t : (N,) [s].
    moments : (3,) ascending principal moments [kg m^2]; axes_B : (3, 3) principal axes as
        columns (body components, proper).
    T : (N,) kinetic energy [J]; h_norm : (N,) ``|h|`` [N m s]; h_N : (N, 3) [N m s].
    semi_axes : (3,) ``sqrt(2 T[0] / I_k)`` [rad/s] along ``axes_B[:, k]``.
    ellipsoid_vertices_B, ellipsoid_faces : the ellipsoid mesh at ``T[0]``, body axes.
    ellipsoid_scale : (N,) ``sqrt(T / T[0])`` (all ones torque-free, to integrator accuracy).
    R_NB : (N, 3, 3) ``R(q)``, body to inertial.
    contact_N : (N, 3) contact point = herpolhode ``omega_N`` [rad/s] (inertial).
    polhode_B : (N, 3) ``omega_B`` over the run (the polhode on the ellipsoid, body axes).
    polhode_loop_B : (M, 3) the whole closed polhode through the first sample, from the
        momentum-space geometry (:func:`propagation.analysis.polhode.polhode_curve` mapped by
        ``I^-1``),
        torque-free only, else ``None``.
    plane_normal_N : (N, 3) ``h_N / |h|``; plane_distance : (N,) ``2 T / |h|`` [rad/s];
    plane_centre_N : (N, 3) ``d n``; plane_frame_N : (N, 3, 3) columns ``u, v, n``.
    plane_moves : ``True`` under a torque (any non-zero ``torque_B`` sample) or when the normal
        turns / the distance changes by more than ``plane_rtol`` over the run.
    plane_tilt : largest angle [rad] between ``n[i]`` and ``n[0]``.
    herpolhode_local : (N, 2) the contact point in the plane's ``(u, v)`` coordinates about its
        centre (in the frame of each sample).
    disc_radius : radius of the drawn disc [rad/s]: ``disc_margin`` times the largest
        herpolhode radius, at least ``disc_min_fraction`` of the largest semi-axis.
    disc_vertices_local, disc_faces : the disc (plane-local); grid_local : (L, 2, 3) segments.
    cones : :class:`ConeGeometry` for a torque-free axisymmetric body, else ``None``.
    torque_free : no torque sample was non-zero.
    """

    t: NDArray[np.float64]
    moments: NDArray[np.float64]
    axes_B: NDArray[np.float64]
    T: NDArray[np.float64]
    h_norm: NDArray[np.float64]
    h_N: NDArray[np.float64]
    semi_axes: NDArray[np.float64]
    ellipsoid_vertices_B: NDArray[np.float64]
    ellipsoid_faces: NDArray[np.int64]
    ellipsoid_scale: NDArray[np.float64]
    R_NB: NDArray[np.float64]
    contact_N: NDArray[np.float64]
    polhode_B: NDArray[np.float64]
    polhode_loop_B: NDArray[np.float64] | None
    plane_normal_N: NDArray[np.float64]
    plane_distance: NDArray[np.float64]
    plane_centre_N: NDArray[np.float64]
    plane_frame_N: NDArray[np.float64]
    plane_moves: bool
    plane_tilt: float
    herpolhode_local: NDArray[np.float64]
    disc_radius: float
    disc_vertices_local: NDArray[np.float64]
    disc_faces: NDArray[np.int64]
    grid_local: NDArray[np.float64]
    cones: ConeGeometry | None
    torque_free: bool

    def __len__(self) -> int:
        return int(self.t.shape[0])


def pose_ellipsoid(geom: PoinsotGeometry, i: int) -> NDArray[np.float64]:
    """The ellipsoid's vertices ``(V, 3)`` in inertial axes at sample ``i`` (posed, scaled)."""
    return geom.ellipsoid_scale[i] * geom.ellipsoid_vertices_B @ geom.R_NB[i].T


def pose_plane(geom: PoinsotGeometry, i: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The disc's vertices ``(V, 3)`` and the grid segments ``(L, 2, 3)`` in inertial axes at
    sample ``i``: ``x_N = centre[i] + frame[i] @ x_local``."""
    frame, centre = geom.plane_frame_N[i], geom.plane_centre_N[i]
    return geom.disc_vertices_local @ frame.T + centre, geom.grid_local @ frame.T + centre


def _read_trajectory(
    traj: Any,
    t: ArrayLike | None,
    q_BN: ArrayLike | None,
    omega_B: ArrayLike | None,
    inertia_B: ArrayLike | None,
    torque_B: ArrayLike | None,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray | None]:
    """``(t, q, omega_B, inertia, torque or None)`` from a Trajectory-like object or arrays."""
    if traj is not None:
        if any(x is not None for x in (t, q_BN, omega_B, inertia_B)):
            raise ValueError(
                "give a trajectory or the arrays t, q_BN, omega_B, inertia_B, not both"
            )
        try:
            t, q_BN, omega_B, inertia_B = traj.t, traj.q, traj.omega_B, traj.inertia_B
        except AttributeError as exc:
            raise ValueError(
                "traj must have the attributes t, q, omega_B and inertia_B (a Trajectory)"
            ) from exc
        torque_B = getattr(traj, "torque_B", None)
        # A dissipative run's frame rate is not the rigid rate its T and h belong to.
        omega_B = getattr(traj, "rigid_omega_B", omega_B)
    if q_BN is None or omega_B is None or inertia_B is None:
        raise ValueError("q_BN, omega_B and inertia_B are all required")
    q = _unit_quats(q_BN)
    omega = _series(omega_B, "omega_B", 3)
    n = omega.shape[0]
    if q.shape[0] != n:
        raise ValueError(f"q_BN has {q.shape[0]} samples but omega_B has {n}; they must match")
    if t is None:
        tt = np.arange(n, dtype=float)
    else:
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if tt.ndim != 1 or tt.shape[0] != n:
            raise ValueError(f"t must have shape ({n},) like omega_B; got shape {tt.shape}")
        if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0.0):
            raise ValueError("t must be finite and strictly increasing")
    inertia = validate_inertia(inertia_B, name="inertia_B")
    torque = None
    if torque_B is not None:
        torque = np.asarray(torque_B, dtype=float)
        if torque.shape == (3,):
            torque = np.broadcast_to(torque, (n, 3))
        if torque.shape != (n, 3) or not np.all(np.isfinite(torque)):
            raise ValueError(f"torque_B must be finite with shape ({n}, 3) or (3,)")
    return tt, q, omega, inertia, torque


def poinsot_geometry(
    traj: Any = None,
    *,
    t: ArrayLike | None = None,
    q_BN: ArrayLike | None = None,
    omega_B: ArrayLike | None = None,
    inertia_B: ArrayLike | None = None,
    torque_B: ArrayLike | None = None,
    n_lat: int = 24,
    n_lon: int = 48,
    n_disc: int = 64,
    n_grid: int = 9,
    n_cone: int = 48,
    n_loop: int = 256,
    disc_margin: float = 1.25,
    disc_min_fraction: float = 0.5,
    axisym_rtol: float = DEFAULT_AXISYM_RTOL,
    plane_rtol: float = DEFAULT_PLANE_RTOL,
) -> PoinsotGeometry:
    """Everything a viewer needs to draw Poinsot's construction for one trajectory.

    Give a :class:`~propagation.core.trajectory.Trajectory` (or any object with ``t``, ``q``,
    ``omega_B``, ``inertia_B`` and optionally ``torque_B``; for a
    :class:`~propagation.methods.dissipation.DissipatedTrajectory` the rigid rate ``I^-1 h_B`` is
    the
    rate drawn, so the plane keeps its normal and closes in as ``T`` decays), or the arrays:
    ``t (N,)`` [s] (optional, default ``0..N-1``), ``q_BN (N, 4)`` unit scalar-last,
    ``omega_B (N, 3)`` [rad/s], ``inertia_B (3, 3)`` [kg m^2], ``torque_B (N, 3)`` or ``(3,)``
    [N m] (optional).

    Options: ``n_lat, n_lon`` ellipsoid mesh divisions; ``n_disc`` disc rim segments; ``n_grid``
    grid lines per direction; ``n_cone`` cone rim segments; ``n_loop`` points of the closed
    polhode; ``disc_margin`` (> 0) and ``disc_min_fraction`` (> 0) size the disc;
    ``axisym_rtol`` (two moments equal within this fraction of ``I3``: cones);
    ``plane_rtol`` (the plane counts as moving beyond this tilt [rad] / relative change).

    ``ValueError`` with the field named for wrong shapes, non-finite values, non-unit
    quaternions, a non-physical inertia, mismatched sample counts, a non-increasing ``t``, and
    ``T = 0`` at any sample (the body at rest has no ellipsoid and no plane).
    """
    tt, q, omega, inertia, torque = _read_trajectory(traj, t, q_BN, omega_B, inertia_B, torque_B)
    disc_margin = _positive_float(disc_margin, "disc_margin")
    disc_min_fraction = _positive_float(disc_min_fraction, "disc_min_fraction")
    plane_rtol = _positive_float(plane_rtol, "plane_rtol")
    T = kinetic_energy(omega, inertia)
    _positive_energy(T)
    h_B = angular_momentum_B(omega, inertia)
    h_norm = np.linalg.norm(h_B, axis=-1)
    h_N = quat_rotate(q, h_B)
    moments, axes, semi = poinsot_semi_axes(inertia, T[0])
    vertices, faces = poinsot_ellipsoid_mesh(inertia, float(T[0]), n_lat=n_lat, n_lon=n_lon)
    R_NB = np.swapaxes(quat_to_dcm(q), -1, -2)
    contact = quat_rotate(q, omega)
    normal = h_N / h_norm[:, None]
    distance = 2.0 * T / h_norm
    centre = distance[:, None] * normal
    frames = plane_frames(normal)
    offset = contact - centre
    local = np.einsum("nij,ni->nj", frames[:, :, :2], offset)

    torque_free = torque is None or not np.any(torque)
    tilt = float(np.max(_angle_between(normal, normal[0])))
    shift = float(np.max(np.abs(distance / distance[0] - 1.0)))
    plane_moves = (not torque_free) or tilt > plane_rtol or shift > plane_rtol

    radius = max(
        disc_margin * float(np.max(np.linalg.norm(local, axis=-1))),
        disc_min_fraction * float(np.max(semi)),
    )
    disc_v, disc_f = plane_disc_mesh(radius, n_seg=n_disc)
    grid = plane_grid_lines(radius, n_lines=n_grid)

    loop = None
    if torque_free:
        n_loop = _count(n_loop, "n_loop", 2)
        loop = np.linalg.solve(inertia, polhode_curve(inertia, h_B[0], n=n_loop).T).T

    cones = None
    axi = axisymmetric_axis(inertia, axisym_rtol=axisym_rtol) if torque_free else None
    if axi is not None:
        shape, e_s, i_s, i_t = axi
        beta, gamma, theta = cone_half_angles(omega, inertia, e_s)
        e_s = e_s if float(omega[0] @ e_s) >= 0.0 else -e_s
        slant = float(np.linalg.norm(omega[0]))
        bv, bf = cone_mesh(e_s, float(beta[0]), slant, n_seg=n_cone)
        sv, sf = cone_mesh(normal[0], float(gamma[0]), slant, n_seg=n_cone)
        cones = ConeGeometry(
            shape=shape,
            contact="outside" if shape == "prolate" else "inside",
            I_s=i_s,
            I_t=i_t,
            symmetry_axis_B=e_s,
            body_half_angle=float(beta[0]),
            space_half_angle=float(gamma[0]),
            nutation=float(theta[0]),
            body_half_angle_t=beta,
            space_half_angle_t=gamma,
            body_vertices_B=bv,
            body_faces=bf,
            space_vertices_N=sv,
            space_faces=sf,
        )

    return PoinsotGeometry(
        t=tt,
        moments=moments,
        axes_B=axes,
        T=T,
        h_norm=h_norm,
        h_N=h_N,
        semi_axes=semi,
        ellipsoid_vertices_B=vertices,
        ellipsoid_faces=faces,
        ellipsoid_scale=np.sqrt(T / T[0]),
        R_NB=R_NB,
        contact_N=contact,
        polhode_B=omega,
        polhode_loop_B=loop,
        plane_normal_N=normal,
        plane_distance=distance,
        plane_centre_N=centre,
        plane_frame_N=frames,
        plane_moves=bool(plane_moves),
        plane_tilt=tilt,
        herpolhode_local=local,
        disc_radius=float(radius),
        disc_vertices_local=disc_v,
        disc_faces=disc_f,
        grid_local=grid,
        cones=cones,
        torque_free=bool(torque_free),
    )
