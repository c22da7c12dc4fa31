"""Tests of propagation.analysis.polhode: momentum-space geometry of Vincenzi sec. 3.

Oracles, named in each test:
* ``invariant``: the defining equations, evaluated in body axes without the principal frame:
  ellipsoid ``h^T inertia_B^-1 h = 2 T``, sphere ``|h|^2 = const``; mesh topology.
* ``scipy``: an independent torque-free integration of Euler's equations (``solve_ivp``), whose
  ``h_B(t)`` must run along the computed polhode.
* ``trimesh``: its watertightness / winding / volume checks of the meshes.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.analysis.polhode import (
    energy_ellipsoid_mesh,
    momentum_sphere_mesh,
    polhode_curve,
    principal_frame,
    separatrices,
)
from scipy.integrate import solve_ivp
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

#: Relative residual of the defining equations at every vertex / curve point.
REL_TOL = 1e-12

MOMENTS = np.array([2.0, 3.0, 4.5])  # kg m^2, distinct, physical (2 + 3 >= 4.5)
ROT = Rotation.from_euler("ZYX", [35.0, -20.0, 110.0], degrees=True).as_matrix()
FULL_INERTIA = ROT @ np.diag(MOMENTS) @ ROT.T  # products of inertia, same principal moments


def energy_residual(h: np.ndarray, inertia: np.ndarray, T: float) -> np.ndarray:
    """Relative residual of h^T I^-1 h = 2 T, in body axes."""
    return np.einsum("...i,...i->...", h, np.linalg.solve(inertia, h.T).T) / (2.0 * T) - 1.0


def sphere_residual(h: np.ndarray, h_norm: float) -> np.ndarray:
    return np.sum(h * h, axis=-1) / h_norm**2 - 1.0


def check_closed_outward_mesh(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Invariant mesh checks: valid indices, closed 2-manifold, consistent outward winding."""
    v_count = vertices.shape[0]
    assert faces.dtype.kind == "i" and faces.shape[1] == 3
    assert faces.min() >= 0 and faces.max() < v_count
    assert np.all((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]))
    assert np.all(faces[:, 0] != faces[:, 2])
    assert np.unique(faces).size == v_count  # every vertex is used
    # Each directed edge appears once and its reverse once: closed and consistently wound.
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = directed[:, 0] * v_count + directed[:, 1]
    reverse = directed[:, 1] * v_count + directed[:, 0]
    assert np.unique(keys).size == keys.size
    assert np.array_equal(np.sort(keys), np.sort(reverse))
    # Euler characteristic of a sphere: V - E + F = 2.
    assert v_count - keys.size // 2 + faces.shape[0] == 2
    # Outward: every face normal points away from the centre of the convex surface.
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.linalg.norm(normals, axis=-1) > 0.0)
    assert np.all(np.sum(normals * tri.mean(axis=1), axis=-1) > 0.0)  # centred at the origin


def nearest_distance(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest vertex of ``curve``."""
    return cKDTree(curve).query(points)[0]


# --------------------------------------------------------------------------------------------
# Principal frame
# --------------------------------------------------------------------------------------------


def test_invariant_principal_frame_of_full_tensor():
    moments, axes = principal_frame(FULL_INERTIA)
    np.testing.assert_allclose(moments, MOMENTS, rtol=1e-14)
    assert np.all(np.diff(moments) > 0)
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-15)
    assert np.linalg.det(axes) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(axes @ np.diag(moments) @ axes.T, FULL_INERTIA, atol=1e-14)
    # Columns are the rotated coordinate axes up to sign.
    np.testing.assert_allclose(np.abs(np.sum(axes * ROT, axis=0)), 1.0, atol=1e-14)


def test_invariant_principal_frame_sorts_and_accepts_moments():
    moments, axes = principal_frame(np.diag([4.0, 2.0, 3.0]))
    np.testing.assert_array_equal(moments, [2.0, 3.0, 4.0])
    assert np.linalg.det(axes) == pytest.approx(1.0)
    moments, _ = principal_frame([3.0, 2.0, 4.0])
    np.testing.assert_array_equal(moments, [2.0, 3.0, 4.0])


@pytest.mark.parametrize(
    ("inertia", "match"),
    [
        (np.diag([1.0, 1.0, 3.0]), "triangle"),
        (np.diag([-1.0, 2.0, 2.0]), "positive definite"),
        (np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "symmetric"),
        (np.eye(2), "3x3"),
    ],
)
def test_invalid_inertia_is_refused(inertia, match):
    with pytest.raises(ValueError, match=match):
        principal_frame(inertia)
    with pytest.raises(ValueError, match=match):
        energy_ellipsoid_mesh(inertia, 1.0)


# --------------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("inertia", [np.diag(MOMENTS), FULL_INERTIA])
def test_invariant_energy_ellipsoid_vertices_on_surface(inertia):
    T = 7.5
    vertices, faces = energy_ellipsoid_mesh(inertia, T)
    assert vertices.shape == (2 + 47 * 96, 3) and faces.shape == (2 * 96 * 47, 3)
    assert np.max(np.abs(energy_residual(vertices, inertia, T))) < REL_TOL
    check_closed_outward_mesh(vertices, faces)
    # Extent along each principal axis is the semi-axis sqrt(2 T Ii).
    _, axes = principal_frame(inertia)
    extent = np.max(np.abs(vertices @ axes), axis=0)
    # The equator ring holds vertices at azimuth 0 and 90 deg: the semi-axes are vertices.
    np.testing.assert_allclose(extent, np.sqrt(2 * T * MOMENTS), rtol=1e-14)


def test_invariant_full_tensor_ellipsoid_is_rotated_diagonal_one():
    T = 2.0
    v_diag, f_diag = energy_ellipsoid_mesh(np.diag(MOMENTS), T)
    v_full, f_full = energy_ellipsoid_mesh(FULL_INERTIA, T)
    np.testing.assert_array_equal(f_diag, f_full)
    # Same vertex set up to the rotation (principal axes may differ in sign: compare as sets,
    # and per vertex up to a sign flip of individual principal coordinates).
    _, axes = principal_frame(FULL_INERTIA)
    v_back = v_full @ axes  # principal components
    np.testing.assert_allclose(np.abs(v_back), np.abs(v_diag), atol=1e-13)
    assert np.max(nearest_distance((ROT.T @ v_full.T).T[::37], v_diag)) < 1e-12


def test_invariant_momentum_sphere_mesh():
    vertices, faces = momentum_sphere_mesh(3.7, n_lat=16, n_lon=24)
    assert np.max(np.abs(sphere_residual(vertices, 3.7))) < REL_TOL
    check_closed_outward_mesh(vertices, faces)
    # Coarsest allowed mesh is still closed.
    check_closed_outward_mesh(*momentum_sphere_mesh(1.0, n_lat=2, n_lon=3))


def test_trimesh_oracle_meshes_are_watertight_and_outward():
    import trimesh  # a project dependency: a missing one must fail, not skip

    T = 3.0
    for vertices, faces, volume in (
        (
            *energy_ellipsoid_mesh(FULL_INERTIA, T),
            4 / 3 * np.pi * np.prod(np.sqrt(2 * T * MOMENTS)),
        ),
        (*momentum_sphere_mesh(2.0), 4 / 3 * np.pi * 8.0),
    ):
        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0  # outward normals give positive signed volume
        assert mesh.volume == pytest.approx(volume, rel=5e-3)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: energy_ellipsoid_mesh(np.diag(MOMENTS), 0.0), "T must be"),
        (lambda: energy_ellipsoid_mesh(np.diag(MOMENTS), np.nan), "T must be"),
        (lambda: momentum_sphere_mesh(-1.0), "h_norm must be"),
        (lambda: momentum_sphere_mesh(1.0, n_lat=1), "n_lat"),
        (lambda: momentum_sphere_mesh(1.0, n_lon=2), "n_lon"),
        (lambda: polhode_curve(np.diag(MOMENTS), [1.0, 2.0]), "h_B0"),
        (lambda: polhode_curve(np.diag(MOMENTS), [1.0, 2.0, 3.0], n=1), "n must be"),
        (lambda: separatrices(np.diag(MOMENTS), -2.0), "T must be"),
    ],
)
def test_invalid_arguments_are_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --------------------------------------------------------------------------------------------
# Polhodes
# --------------------------------------------------------------------------------------------

# Initial body rates [rad/s] giving loops around the major axis, the minor axis, and nearly the
# separatrix on each side.
OMEGAS = {
    "major": np.array([0.1, 0.15, 0.9]),
    "minor": np.array([0.9, 0.2, -0.15]),
    "near_separatrix_major": np.array([0.05, 1.0, 0.0561]),
    "near_separatrix_minor": np.array([0.1, 1.0, 0.053]),
}


@pytest.mark.parametrize("inertia", [np.diag(MOMENTS), FULL_INERTIA], ids=["diagonal", "full"])
@pytest.mark.parametrize("case", list(OMEGAS))
def test_invariant_polhode_on_ellipsoid_and_sphere(inertia, case):
    omega = OMEGAS[case] if inertia is not FULL_INERTIA else ROT @ OMEGAS[case]
    h0 = inertia @ omega
    T = 0.5 * omega @ h0
    curve = polhode_curve(inertia, h0, n=512)
    assert curve.shape == (512, 3)
    assert np.max(np.abs(energy_residual(curve, inertia, T))) < REL_TOL
    assert np.max(np.abs(sphere_residual(curve, np.linalg.norm(h0)))) < REL_TOL
    np.testing.assert_allclose(curve[0], h0, atol=1e-12 * np.linalg.norm(h0))
    np.testing.assert_array_equal(curve[-1], curve[0])
    # A genuine loop, not a degenerate point, around the axis the case name says.
    assert np.ptp(curve, axis=0).max() > 1e-3 * np.linalg.norm(h0)
    moments, axes = principal_frame(inertia)
    d = (h0 @ h0) / (2 * T)
    encircled = 2 if "major" in case else 0
    assert (d > moments[1]) == (encircled == 2)
    comp = curve @ axes[:, encircled]
    assert np.all(comp * np.sign(comp[0]) > 0.0)


@pytest.mark.parametrize("case", list(OMEGAS))
def test_invariant_full_tensor_polhode_is_rotated_diagonal_one(case):
    omega = OMEGAS[case]
    curve_diag = polhode_curve(np.diag(MOMENTS), np.diag(MOMENTS) @ omega, n=2048)
    curve_full = polhode_curve(FULL_INERTIA, FULL_INERTIA @ (ROT @ omega), n=2048)
    rotated = curve_diag @ ROT.T
    # Same closed curve (the parametrisation may run the other way): compare as point sets.
    spacing = np.max(np.linalg.norm(np.diff(rotated, axis=0), axis=-1))
    assert np.max(nearest_distance(curve_full, rotated)) < spacing
    assert np.max(nearest_distance(rotated, curve_full)) < spacing


@pytest.mark.parametrize("inertia", [np.diag(MOMENTS), FULL_INERTIA], ids=["diagonal", "full"])
@pytest.mark.parametrize("case", list(OMEGAS))
def test_scipy_oracle_integrated_momentum_follows_polhode(inertia, case):
    omega0 = OMEGAS[case] if inertia is not FULL_INERTIA else ROT @ OMEGAS[case]
    h0 = inertia @ omega0
    inv = np.linalg.inv(inertia)

    def rhs(t, h):  # Euler's equations in momentum form: h_dot = h x omega
        return np.cross(h, inv @ h)

    t_eval = np.linspace(0.0, 60.0, 6001)
    sol = solve_ivp(rhs, (0.0, 60.0), h0, method="DOP853", t_eval=t_eval, rtol=1e-11, atol=1e-12)
    h_t = sol.y.T
    curve = polhode_curve(inertia, h0, n=4096)
    spacing = np.max(np.linalg.norm(np.diff(curve, axis=0), axis=-1))
    # Every integrated sample lies on the polhode ...
    assert np.max(nearest_distance(h_t, curve)) < spacing
    # ... and the integration covers the whole computed loop (right lobe, right side).
    assert np.max(nearest_distance(curve[::16], h_t)) < 0.05 * np.linalg.norm(h0)


def test_invariant_polhode_degenerate_bodies():
    # Axisymmetric: a circle about the symmetry axis.
    inertia = np.diag([2.0, 2.0, 3.0])
    h0 = inertia @ np.array([0.3, 0.4, 1.0])
    curve = polhode_curve(inertia, h0, n=64)
    T = 0.5 * h0 @ np.linalg.solve(inertia, h0)
    assert np.max(np.abs(energy_residual(curve, inertia, T))) < REL_TOL
    np.testing.assert_allclose(curve[:, 2], h0[2], rtol=1e-12)
    np.testing.assert_allclose(np.hypot(curve[:, 0], curve[:, 1]), 0.5 * 2.0, rtol=1e-12)
    # D equal to the repeated moment: the circle of permanent rotations through h0.
    for inertia, h0 in ((np.diag([2.0, 2.0, 3.0]), [1.0, 1.0, 0.0]), ([2.0, 3.0, 3.0], [0, 1, 1])):
        curve = polhode_curve(inertia, h0, n=64)
        assert np.all(np.isfinite(curve))
        assert np.max(np.abs(sphere_residual(curve, np.linalg.norm(h0)))) < REL_TOL
    # Spherical body: h never moves, the "polhode" is the point h0.
    curve = polhode_curve(np.eye(3) * 5.0, [1.0, -2.0, 0.5], n=10)
    np.testing.assert_array_equal(curve, np.tile([1.0, -2.0, 0.5], (10, 1)))
    # Pure spin about the major axis: a point too.
    curve = polhode_curve(np.diag(MOMENTS), [0.0, 0.0, 4.0], n=8)
    np.testing.assert_allclose(curve, np.tile([0.0, 0.0, 4.0], (8, 1)), atol=1e-12)
    np.testing.assert_array_equal(polhode_curve(np.diag(MOMENTS), [0, 0, 0], n=5), 0.0)


def test_invariant_polhode_exactly_on_separatrix():
    # h0 on the plane h3 = k h1 with |h|^2 = 2 T I2: D = I2 exactly.
    i1, i2, i3 = MOMENTS
    k = np.sqrt((1 / i1 - 1 / i2) / (1 / i2 - 1 / i3))
    h0 = np.array([0.6, 0.8, 0.6 * k])
    curve = polhode_curve(np.diag(MOMENTS), h0)
    T = 0.5 * np.sum(h0**2 / MOMENTS)
    assert np.linalg.norm(h0) ** 2 == pytest.approx(2 * T * i2, rel=1e-14)
    assert np.max(np.abs(energy_residual(curve, np.diag(MOMENTS), T))) < REL_TOL
    assert np.max(np.abs(sphere_residual(curve, np.linalg.norm(h0)))) < REL_TOL
    # Rounding puts h0 on one side of D = I2: the lobe around I3 (h3 >= 0) or around I1
    # (h1 >= 0), both containing h0 and passing through both intermediate-axis points.
    assert np.all(curve[:, 2] >= 0.0) or np.all(curve[:, 0] >= 0.0)
    h = np.linalg.norm(h0)
    for point in ([0.0, h, 0.0], [0.0, -h, 0.0]):
        assert np.min(np.linalg.norm(curve - point, axis=-1)) < 0.02 * h


# --------------------------------------------------------------------------------------------
# Separatrices
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("inertia", [np.diag(MOMENTS), FULL_INERTIA], ids=["diagonal", "full"])
def test_invariant_separatrices_on_ellipsoid_and_intermediate_sphere(inertia):
    T = 4.0
    curves = separatrices(inertia, T, n=300)
    assert len(curves) == 2
    moments, axes = principal_frame(inertia)
    h_sep = np.sqrt(2 * T * moments[1])
    for curve in curves:
        assert curve.shape == (300, 3)
        np.testing.assert_array_equal(curve[-1], curve[0])
        assert np.max(np.abs(energy_residual(curve, inertia, T))) < REL_TOL
        assert np.max(np.abs(sphere_residual(curve, h_sep))) < REL_TOL  # |h|^2 = 2 T I2
        # Passes through both intermediate-axis points.
        for point in (h_sep * axes[:, 1], -h_sep * axes[:, 1]):
            assert np.min(np.linalg.norm(curve - point, axis=-1)) < 1e-12 * h_sep + 0.02 * h_sep
    # The two are distinct (mirror images across the 1-2 principal plane).
    assert np.max(nearest_distance(curves[0][::10], curves[1])) > 0.1 * h_sep


def test_invariant_separatrix_separates_the_polhode_families():
    # A polhode just above D = I2 circles I3 and stays on one side of both separatrix planes'
    # crossing; just below, it circles I1. Check via the sign of the encircled component.
    T = 1.0
    inertia = np.diag(MOMENTS)
    curves = separatrices(inertia, T)
    sep = curves[0][0]  # a point on a separatrix (on the h1-h3 plane, h2 = 0)
    above = polhode_curve(inertia, sep * np.array([0.99, 1.0, 1.01]))
    below = polhode_curve(inertia, sep * np.array([1.01, 1.0, 0.99]))
    assert np.all(above[:, 2] > 0.0) and np.ptp(np.sign(above[:, 0])) == 2
    assert np.all(below[:, 0] > 0.0) and np.ptp(np.sign(below[:, 2])) == 2


@pytest.mark.parametrize(
    "inertia",
    [
        np.diag([2.0, 2.0, 3.0]),
        np.diag([2.0, 3.0, 3.0]),
        np.eye(3) * 4.0,
        ROT @ np.diag([2.0, 2.0, 3.0]) @ ROT.T,  # equal moments only up to rounding
    ],
)
def test_invariant_separatrices_degenerate_inertia_gives_none(inertia):
    assert separatrices(inertia, 1.0) == []
