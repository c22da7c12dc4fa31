"""Momentum-space geometry of torque-free motion: energy ellipsoid, momentum sphere, polhodes.

Vincenzi sec. 3 ("Angular velocity vector propagation", Fig. 3); docs/conventions.md, "Rigid
body". In principal axes ``P`` (moments ``I1 <= I2 <= I3``) the body angular momentum
``h = I omega`` lies on

* the kinetic-energy ellipsoid ``h1^2/(2 T I1) + h2^2/(2 T I2) + h3^2/(2 T I3) = 1``
  (semi-axes ``sqrt(2 T Ii)``), equivalently ``h^T I^-1 h = 2 T`` in any axes, and
* the momentum sphere ``|h| = |h0|``;

their intersection is the polhode traced by ``h_B``. As Vincenzi prescribes, the geometry is
built in principal axes and rotated back to body axes: every array returned here holds body
components ``h_B`` [N m s], ``h_B = axes @ h_P`` with ``axes`` from :func:`principal_frame`.

Curves are computed from the geometry (closed-form parametrisations), not by integrating
Euler's equations. Pure numpy, for the 3D viewer; meshes are ``(vertices (V, 3) float,
faces (F, 3) int)`` triangle lists, closed and wound counter-clockwise seen from outside
(outward normals).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import principal_axes, validate_inertia, validate_vector
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "energy_ellipsoid_mesh",
    "momentum_sphere_mesh",
    "polhode_curve",
    "principal_frame",
    "separatrices",
    "unit_sphere_mesh",
]

#: Principal moments closer than this (relative to I3) count as equal in :func:`separatrices`.
DEGENERATE_RTOL = 1e-9


def principal_frame(inertia_B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal moments ``(3,)`` ascending [kg m^2] and axes ``(3, 3)`` of ``inertia_B``.

    ``axes[:, k]`` is the k-th principal axis in body components; ``axes`` is a proper rotation
    (det +1), so ``inertia_B = axes @ diag(moments) @ axes.T`` and ``h_P = axes.T @ h_B``.
    ``inertia_B`` (a symmetric 3x3 tensor, products of inertia allowed, or the 3 principal
    moments) is checked by :func:`propagation.core.dynamics.validate_inertia`; the decomposition is
    :func:`propagation.core.dynamics.principal_axes`. With repeated moments the axes of the
    degenerate plane are an arbitrary orthonormal pair, as any is valid.
    """
    return principal_axes(validate_inertia(inertia_B))


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return v


def unit_sphere_mesh(n_lat: int, n_lon: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """UV unit sphere: ``vertices (V, 3)`` and ``faces (F, 3)`` int64, outward-wound triangles.

    Poles on ``+-z`` plus ``n_lat - 1`` rings of ``n_lon`` vertices (``V = 2 + (n_lat - 1)
    n_lon``, ``F = 2 n_lon (n_lat - 1)``); scaled per axis it meshes any ellipsoid (the energy
    ellipsoid here, the Poinsot ellipsoid in :mod:`propagation.analysis.poinsot`). ``ValueError``
    unless ``n_lat >= 2`` and ``n_lon >= 3`` are integers.
    """
    if int(n_lat) != n_lat or int(n_lon) != n_lon or n_lat < 2 or n_lon < 3:
        raise ValueError(f"need integers n_lat >= 2 and n_lon >= 3; got {n_lat}, {n_lon}")
    n_lat, n_lon = int(n_lat), int(n_lon)
    polar = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]  # from +z down to -z, poles excluded
    azim = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    ring = np.stack(
        [
            np.outer(np.sin(polar), np.cos(azim)),
            np.outer(np.sin(polar), np.sin(azim)),
            np.outer(np.cos(polar), np.ones(n_lon)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    vertices = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    north, south = 0, vertices.shape[0] - 1

    def idx(r: Any, c: Any) -> Any:  # ring r, column c: ints or int arrays
        return 1 + r * n_lon + c % n_lon

    col = np.arange(n_lon)
    # Winding: going south (+polar) then east (+azimuth) is counter-clockwise from outside,
    # since e_polar x e_azimuth = e_radial.
    cap_n = np.stack([np.full(n_lon, north), idx(0, col), idx(0, col + 1)], axis=-1)
    last = n_lat - 2
    cap_s = np.stack([idx(last, col), np.full(n_lon, south), idx(last, col + 1)], axis=-1)
    r_grid, c_grid = np.meshgrid(np.arange(n_lat - 2), col, indexing="ij")
    r, c = r_grid.ravel(), c_grid.ravel()
    a, b = idx(r, c), idx(r + 1, c)  # upper and lower vertex of column c
    a1, b1 = idx(r, c + 1), idx(r + 1, c + 1)
    band = np.concatenate([np.stack([a, b, a1], -1), np.stack([a1, b, b1], -1)])
    faces = np.concatenate([cap_n, band, cap_s]).astype(np.int64)
    return vertices, faces


def energy_ellipsoid_mesh(
    inertia_B: ArrayLike, T: float, n_lat: int = 48, n_lon: int = 96
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Triangle mesh of the kinetic-energy ellipsoid of energy ``T`` [J] in momentum space.

    Built in principal axes with semi-axes ``sqrt(2 T Ii)`` [N m s] along the principal axes
    (Vincenzi sec. 3), then rotated to body axes: every vertex ``h_B`` satisfies
    ``h_B^T inertia_B^-1 h_B = 2 T``. Returns ``vertices (V, 3)`` with
    ``V = 2 + (n_lat - 1) n_lon`` and ``faces (F, 3)`` (int64 vertex indices,
    ``F = 2 n_lon (n_lat - 1)``), closed and outward-wound. ``n_lat`` is the number of
    latitude bands and ``n_lon`` of longitude segments (the mesh poles are on the I3 axis).
    Raises ``ValueError`` for a non-physical inertia, ``T <= 0`` or too few divisions.
    """
    moments, axes = principal_frame(inertia_B)
    T = _positive(T, "T")
    unit, faces = unit_sphere_mesh(n_lat, n_lon)
    vertices_P = unit * np.sqrt(2.0 * T * moments)
    # h_B = axes @ h_P for each row; axes is proper, so the winding stays outward.
    return vertices_P @ axes.T, faces


def momentum_sphere_mesh(
    h_norm: float, n_lat: int = 48, n_lon: int = 96
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Triangle mesh of the momentum sphere ``|h| = h_norm`` [N m s], centred at the origin.

    Same layout as :func:`energy_ellipsoid_mesh` (poles on the body z axis; a sphere needs no
    rotation). Raises ``ValueError`` for ``h_norm <= 0`` or too few divisions.
    """
    h_norm = _positive(h_norm, "h_norm")
    unit, faces = unit_sphere_mesh(n_lat, n_lon)
    return unit * h_norm, faces


def _loop_around_axis(
    moments: NDArray[np.float64], h2: float, d: float, e: int, h_P0: NDArray[np.float64], n: int
) -> NDArray[np.float64]:
    """Polhode loop around principal axis ``e`` (0 or 2) in principal components ``(n, 3)``.

    Eliminating ``h_e`` with the sphere leaves, for the other two axes ``j``,
    ``sum_j h_j^2 (1/Ij - 1/Ie) = |h|^2 (1/D - 1/Ie)`` with ``D = |h|^2 / (2 T)``: an ellipse
    ``h_j = s_j (cos t, sin t)`` whose semi-axes are real because ``D`` lies between ``I2`` and
    ``Ie``. Then ``h_e = ±sqrt(|h|^2 - sum h_j^2)`` with the sign of ``h_P0[e]`` (constant along
    the loop). The parameter starts at ``h_P0`` so ``curve[0]`` is the given point.
    """
    others = [j for j in range(3) if j != e]
    inv = 1.0 / moments
    # Both ratios lie in [0, 1] analytically; clipping guards rounding with near-equal moments.
    ratio = np.clip((1.0 / d - inv[e]) / (inv[others] - inv[e]), 0.0, 1.0)
    semi = np.sqrt(h2 * ratio)
    safe = np.where(semi > 0.0, semi, 1.0)
    t0 = np.arctan2(h_P0[others[1]] / safe[1], h_P0[others[0]] / safe[0])
    t = t0 + np.linspace(0.0, 2.0 * np.pi, n)
    curve = np.zeros((n, 3))
    curve[:, others[0]] = semi[0] * np.cos(t)
    curve[:, others[1]] = semi[1] * np.sin(t)
    rest = np.clip(h2 - curve[:, others[0]] ** 2 - curve[:, others[1]] ** 2, 0.0, None)
    sign = -1.0 if h_P0[e] < 0.0 else 1.0
    curve[:, e] = sign * np.sqrt(rest)
    return curve


def polhode_curve(inertia_B: ArrayLike, h_B0: ArrayLike, n: int = 512) -> NDArray[np.float64]:
    """The closed polhode through ``h_B0``: ``(n, 3)`` body components ``h_B`` [N m s].

    The intersection of the energy ellipsoid ``h^T I^-1 h = h_B0^T I^-1 h_B0`` with the sphere
    ``|h| = |h_B0|`` (Vincenzi sec. 3), parametrised analytically in principal axes and
    rotated to body axes. With ``D = |h|^2 / (2 T)`` (``I1 <= D <= I3``):

    * ``D > I2``: the loop around the major axis (I3) on the side of ``h_B0``;
    * ``D < I2``: the loop around the minor axis (I1);
    * ``D = I2`` (on a separatrix): a lobe made of two half separatrices meeting at the
      intermediate-axis points ``±|h| e2`` and containing ``h_B0``; rounding in ``D`` decides
      whether it is the lobe around I3 or the one around I1 (both are exact intersections).

    ``curve[0]`` is ``h_B0`` (to rounding) and ``curve[-1] == curve[0]`` closes the loop; the
    direction of traversal need not be that of the motion. Degenerate bodies: with two equal
    moments the polhode is a circle (for ``D`` equal to the repeated moment, the whole circle
    of permanent rotations through ``h_B0``); for a spherical body the ellipsoid is the sphere
    and ``h_B`` never moves, so all ``n`` points equal ``h_B0``. ``h_B0 = 0`` also gives ``n``
    zero points. Raises ``ValueError`` for a non-physical inertia, a bad ``h_B0`` or ``n < 2``.
    """
    moments, axes = principal_frame(inertia_B)
    h_B0 = validate_vector(h_B0, name="h_B0")
    if int(n) != n or n < 2:
        raise ValueError(f"n must be an integer >= 2; got {n!r}")
    n = int(n)
    h_P0 = axes.T @ h_B0
    h2 = float(h_P0 @ h_P0)
    two_t = float(np.sum(h_P0**2 / moments))
    i1, i2, i3 = moments
    if h2 == 0.0 or i3 - i1 <= 1e-15 * i3:
        return np.tile(h_B0, (n, 1))
    d = float(np.clip(h2 / two_t, i1, i3))
    # Loop around I3 when D >= I2, unless I2 = I3 leaves no ellipse there (then D = I2 = I3
    # and the loop around I1 is the circle h1 = 0).
    e = 2 if (d >= i2 and i3 > i2) else 0
    curve_P = _loop_around_axis(moments, h2, d, e, h_P0, n)
    curve_P[-1] = curve_P[0]
    return curve_P @ axes.T


def separatrices(inertia_B: ArrayLike, T: float, n: int = 256) -> list[NDArray[np.float64]]:
    """The separatrices on the energy ellipsoid of energy ``T`` [J]: two ``(n, 3)`` closed curves.

    They are the polhodes through the intermediate-axis points ``±sqrt(2 T I2) e2``, i.e. the
    intersection of the ellipsoid with the sphere ``|h|^2 = 2 T I2``. Eliminating ``h2`` gives
    ``h1^2 (1/I1 - 1/I2) = h3^2 (1/I2 - 1/I3)``: two planes ``h3 = ±k h1`` through the ``e2``
    axis, ``k = sqrt((1/I1 - 1/I2) / (1/I2 - 1/I3))``. Each separatrix is therefore a great
    circle of that sphere, ``h = |h| (cos t u± + sin t e2)`` with ``u± = (1, 0, ±k)/sqrt(1+k^2)``,
    passing through both intermediate-axis points (where the four heteroclinic arcs meet);
    it separates the polhodes that circle I1 from those that circle I3. Body axes,
    ``curve[-1] == curve[0]``, starting at ``+|h| u±``.

    Degenerate inertia (two or three principal moments equal within
    :data:`DEGENERATE_RTOL` of I3): there is no separatrix (with I1 = I2 or I2 = I3 the sphere
    touches the ellipsoid along a circle of permanent rotations), so an empty list is returned.
    Raises ``ValueError`` for a non-physical inertia, ``T <= 0`` or ``n < 2``.
    """
    moments, axes = principal_frame(inertia_B)
    T = _positive(T, "T")
    if int(n) != n or n < 2:
        raise ValueError(f"n must be an integer >= 2; got {n!r}")
    i1, i2, i3 = moments
    if min(i2 - i1, i3 - i2) <= DEGENERATE_RTOL * i3:
        return []
    h = np.sqrt(2.0 * T * i2)
    k = np.sqrt((1.0 / i1 - 1.0 / i2) / (1.0 / i2 - 1.0 / i3))
    t = np.linspace(0.0, 2.0 * np.pi, int(n))
    curves = []
    for sign in (1.0, -1.0):
        u = np.array([1.0, 0.0, sign * k]) / np.hypot(1.0, k)
        curve_P = h * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * np.array([0.0, 1.0, 0.0]))
        curve_P[-1] = curve_P[0]
        curves.append(curve_P @ axes.T)
    return curves
