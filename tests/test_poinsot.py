"""Tests of propagation.analysis.poinsot: Poinsot's construction (issue 9, section 1).

Oracles, named in each test:
* ``invariant``: the defining equations, evaluated in body axes with ``inertia_B`` itself (not
  the principal frame the code uses): ellipsoid ``x^T I x = 2 T``, plane ``x . h_N = 2 T``,
  tangency (normal ``I x`` parallel to ``h``), rolling without slipping (finite differences of
  the propagated attitude).
* ``closed form``: the textbook axisymmetric top (Vincenzi sec. 3; Landau & Lifshitz §37):
  ``tan beta = |w_t|/|w_s|``, ``tan theta = I_t |w_t| / (I_s |w_s|)``, ``gamma = |beta -
  theta|``, herpolhode radius ``|omega| sin gamma``, and the cones' rolling condition
  ``(|h| / I_t) sin gamma = |sigma| sin beta`` with ``sigma = (I_t - I_s) w_s / I_t``.
* ``scipy``: rotations by ``scipy.spatial.transform.Rotation``.
Trajectories come from two independent methods, ``rk45`` (integration) and ``exact`` (Jacobi
elliptic closed form).
"""

from __future__ import annotations

import math

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.analysis.poinsot import (
    PoinsotGeometry,
    cone_half_angles,
    cone_mesh,
    plane_frames,
    poinsot_ellipsoid_mesh,
    poinsot_geometry,
    pose_ellipsoid,
    pose_plane,
)
from attitude_lab.propagation.core.quaternion import quat_conjugate, quat_multiply
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.spatial.transform import Rotation

DEFAULT_INERTIA = SEED_INERTIA
DEFAULT_Q0 = SEED_Q0
ROT = Rotation.from_euler("ZYX", [35.0, -20.0, 110.0], degrees=True).as_matrix()

#: name -> (inertia_B, omega0_B, q0, duration, step)
CASES = {
    "default": (DEFAULT_INERTIA, SEED_OMEGA0, DEFAULT_Q0, 200.0, 0.1),
    "dzhanibekov": (np.diag([1.0, 2.0, 3.0]), [0.01, 2.0, 0.01], [0, 0, 0, 1.0], 30.0, 0.01),
    "tumbling": (ROT @ np.diag([2.0, 3.0, 4.5]) @ ROT.T, [0.6, -0.4, 0.9], DEFAULT_Q0, 40.0, 0.01),
    "oblate": (
        np.diag([10.0, 10.0, 15.0]),
        [math.sqrt(3) / 2, 0.0, 1.0],
        [0, 0, 0, 1.0],
        30.0,
        0.01,
    ),
    "prolate": (ROT @ np.diag([4.0, 9.0, 9.0]) @ ROT.T, [1.2, 0.3, -0.5], DEFAULT_Q0, 30.0, 0.01),
}
METHODS = ("rk45", "exact")


def run(case: str, method: str) -> pr.Trajectory:
    inertia, w0, q0, duration, step = CASES[case]
    return pr.propagate(
        inertia_B=inertia, omega0_B=w0, q0=q0, duration=duration, step=step, method=method
    )


@pytest.fixture(scope="module", params=[(c, m) for c in CASES for m in METHODS], ids=str)
def traj_geom(request) -> tuple[pr.Trajectory, PoinsotGeometry]:
    traj = run(*request.param)
    return traj, poinsot_geometry(traj)


def body_points(geom: PoinsotGeometry, x_N: np.ndarray) -> np.ndarray:
    """Inertial points (N, 3) taken back to body axes with the geometry's R(q)."""
    return np.einsum("nji,nj->ni", geom.R_NB, x_N)


def test_contact_point_is_rotated_rate_scipy(traj_geom) -> None:
    """scipy: the contact point is R(q) omega_B, R from scipy's Rotation (scalar-last q)."""
    traj, geom = traj_geom
    expected = Rotation.from_quat(traj.q).apply(traj.omega_B)
    np.testing.assert_allclose(geom.contact_N, expected, rtol=0, atol=1e-14 * 3)
    np.testing.assert_allclose(geom.R_NB, Rotation.from_quat(traj.q).as_matrix(), atol=1e-14)


def test_contact_point_on_posed_ellipsoid_and_plane_invariant(traj_geom) -> None:
    """invariant: for every sample the contact point lies on the posed ellipsoid
    (R^T x)^T I (R^T x) = 2 T and on the plane x . h_N = 2 T, to rounding."""
    traj, geom = traj_geom
    x_B = body_points(geom, geom.contact_N)
    energy = np.einsum("ni,ij,nj->n", x_B, traj.inertia_B, x_B)
    np.testing.assert_allclose(energy / (2.0 * traj.T), 1.0, rtol=0, atol=1e-13)
    # the ellipsoid drawn (T[0] scaled by ellipsoid_scale) is the same surface
    semi = geom.semi_axes * geom.ellipsoid_scale[:, None]
    x_P = x_B @ geom.axes_B
    np.testing.assert_allclose(np.sum((x_P / semi) ** 2, -1), 1.0, rtol=0, atol=1e-13)
    # plane of each sample, and the plane written with the trajectory's own h_N
    on_plane = np.sum(geom.contact_N * geom.plane_normal_N, -1) / geom.plane_distance
    np.testing.assert_allclose(on_plane, 1.0, rtol=0, atol=1e-13)
    np.testing.assert_allclose(
        np.sum(geom.contact_N * traj.h_N, -1) / (2.0 * traj.T), 1.0, rtol=0, atol=1e-13
    )
    # torque-free: the plane of the first sample holds the whole herpolhode (integrator drift)
    fixed = geom.contact_N @ geom.plane_normal_N[0] / geom.plane_distance[0]
    np.testing.assert_allclose(fixed, 1.0, rtol=0, atol=1e-9)
    assert not geom.plane_moves and geom.plane_tilt < 1e-9


def test_ellipsoid_normal_at_contact_parallel_to_h_N_invariant(traj_geom) -> None:
    """invariant: the ellipsoid's outward normal at the contact point (gradient I x, rotated to
    N) is parallel to h_N (the plane is tangent there), same direction."""
    traj, geom = traj_geom
    x_B = body_points(geom, geom.contact_N)
    normal_N = np.einsum("nij,nj->ni", geom.R_NB, x_B @ traj.inertia_B.T)
    unit = normal_N / np.linalg.norm(normal_N, axis=-1, keepdims=True)
    h_hat = traj.h_N / np.linalg.norm(traj.h_N, axis=-1, keepdims=True)
    assert np.max(np.linalg.norm(np.cross(unit, h_hat), axis=-1)) < 1e-13
    assert np.min(np.sum(unit * h_hat, -1)) > 0.0
    np.testing.assert_allclose(geom.plane_normal_N, h_hat, rtol=0, atol=1e-14)


def test_mesh_and_posed_mesh_on_ellipsoid_invariant(traj_geom) -> None:
    """invariant: every mesh vertex satisfies x^T I x = 2 T[0]; posed at a sample (R, scale),
    R^T v satisfies it with T of that sample; the mesh is closed and outward-wound."""
    traj, geom = traj_geom
    v, f = geom.ellipsoid_vertices_B, geom.ellipsoid_faces
    np.testing.assert_allclose(
        np.einsum("ni,ij,nj->n", v, traj.inertia_B, v) / (2.0 * traj.T[0]), 1.0, atol=1e-13
    )
    i = len(traj) // 3
    back = pose_ellipsoid(geom, i) @ geom.R_NB[i]
    np.testing.assert_allclose(
        np.einsum("ni,ij,nj->n", back, traj.inertia_B, back) / (2.0 * traj.T[i]), 1.0, atol=1e-13
    )
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    keys = directed[:, 0] * len(v) + directed[:, 1]
    rev = directed[:, 1] * len(v) + directed[:, 0]
    assert np.unique(keys).size == keys.size and np.array_equal(np.sort(keys), np.sort(rev))
    assert len(v) - keys.size // 2 + len(f) == 2  # sphere topology
    tri = v[f]
    outward = np.einsum(
        "ni,ni->n", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.mean(axis=1)
    )
    assert np.all(outward > 0.0)


def test_rolling_without_slipping_finite_difference_invariant() -> None:
    """invariant: the material point at the contact is at rest (it is on the instantaneous
    axis: omega_N x omega_N = 0) while the contact point moves along the herpolhode. The body
    point p_B = omega_B(t_i) is carried by the propagated attitude; its velocity, by central
    differences of R(q(t)), is O(dt^2) against |omega| |p| and against the contact's speed."""
    traj = run("tumbling", "exact")
    geom = poinsot_geometry(traj)
    dt = traj.t[1] - traj.t[0]
    i = np.arange(1, len(traj) - 1)
    p_B = traj.omega_B[i]
    v_material = np.einsum("nij,nj->ni", geom.R_NB[i + 1] - geom.R_NB[i - 1], p_B) / (2 * dt)
    v_contact = (geom.contact_N[i + 1] - geom.contact_N[i - 1]) / (2 * dt)
    scale = np.linalg.norm(p_B, axis=-1) ** 2  # |omega| |p| with p = omega
    speed = np.linalg.norm(v_material, axis=-1) / scale
    assert np.max(speed) < 1e-4  # O(dt^2 omega^2 / 6) ~ 2e-5
    assert np.median(np.linalg.norm(v_contact, axis=-1) / scale) > 1e-2  # it does roll
    # the instantaneous axis, from finite differences of q alone (2 q_dot ⊗ q^-1 = omega_N),
    # passes through the contact point: the angle between them is O(dt^2)
    axis = fd_omega_N(traj)[i]
    cross = np.linalg.norm(np.cross(axis, geom.contact_N[i]), axis=-1)
    assert np.max(cross / (np.linalg.norm(axis, axis=-1) * scale**0.5)) < 1e-4


def fd_omega_N(traj: pr.Trajectory) -> np.ndarray:
    """omega_N = 2 vec(q_dot ⊗ q^-1) with q_dot by central differences (not using omega_B)."""
    q = traj.q
    dt = traj.t[1] - traj.t[0]
    dq = np.gradient(q, dt, axis=0)
    return 2.0 * quat_multiply(dq, quat_conjugate(q))[:, :3]


def axisymmetric_closed_form(case: str) -> dict[str, float]:
    """The textbook angles and herpolhode radius of an axisymmetric case, from its inputs."""
    inertia, w0, *_ = CASES[case]
    moments, axes = np.linalg.eigh(inertia)
    if abs(moments[1] - moments[0]) < abs(moments[2] - moments[1]):
        i_t, i_s, e_s = moments[0], moments[2], axes[:, 2]
    else:
        i_t, i_s, e_s = moments[2], moments[0], axes[:, 0]
    w = np.asarray(w0, float)
    w_s = abs(float(w @ e_s))
    w_t = float(np.linalg.norm(w - (w @ e_s) * e_s))
    beta = math.atan2(w_t, w_s)
    theta = math.atan2(i_t * w_t, i_s * w_s)
    gamma = abs(beta - theta)
    return dict(
        i_t=i_t,
        i_s=i_s,
        w_s=w_s,
        w_t=w_t,
        beta=beta,
        theta=theta,
        gamma=gamma,
        radius=math.hypot(w_s, w_t) * math.sin(gamma),
        h=math.hypot(i_s * w_s, i_t * w_t),
    )


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", ["oblate", "prolate"])
def test_herpolhode_of_axisymmetric_body_is_circle_closed_form(case: str, method: str) -> None:
    """closed form: the herpolhode is a circle about the plane's centre d n, radius
    |omega| sin gamma (gamma the angle of omega from h), swept all round."""
    cf = axisymmetric_closed_form(case)
    geom = poinsot_geometry(run(case, method))
    r = np.linalg.norm(geom.herpolhode_local, axis=-1)
    np.testing.assert_allclose(r, cf["radius"], rtol=1e-10)
    # the same radius with the fixed first-sample plane and its centre
    off = geom.contact_N - geom.plane_centre_N[0]
    np.testing.assert_allclose(np.linalg.norm(off, axis=-1), cf["radius"], rtol=1e-9)
    ang = np.unwrap(np.arctan2(geom.herpolhode_local[:, 1], geom.herpolhode_local[:, 0]))
    assert abs(ang[-1] - ang[0]) > 2 * math.pi  # more than one full turn in the run
    # radius = sqrt(|omega|^2 - d^2), d = 2T/|h|: the same number written from the plane
    d = (cf["i_s"] * cf["w_s"] ** 2 + cf["i_t"] * cf["w_t"] ** 2) / cf["h"]
    assert math.isclose(
        cf["radius"], math.sqrt(cf["w_s"] ** 2 + cf["w_t"] ** 2 - d * d), rel_tol=1e-12
    )


def test_published_axisymmetric_spinner_nutation_30deg_closed_form() -> None:
    """closed form: the preset's I_T = 10, I_S = 15, w_T = sqrt(3)/2, w_S = 1 has nutation
    theta = 30 deg exactly, hence beta = atan(sqrt(3)/2) and herpolhode radius 1/4."""
    geom = poinsot_geometry(pr.propagate_scenario(pr.load_scenario("axisymmetric_spinner")))
    c = geom.cones
    assert c is not None and c.shape == "oblate" and c.contact == "inside"
    assert math.isclose(math.degrees(c.nutation), 30.0, rel_tol=1e-12)
    assert math.isclose(c.body_half_angle, math.atan(math.sqrt(3) / 2), rel_tol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(geom.herpolhode_local, axis=-1), 0.25, rtol=1e-10)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", ["oblate", "prolate"])
def test_cone_half_angles_closed_form(case: str, method: str) -> None:
    """closed form: tan beta = |w_t|/|w_s| (body cone), tan theta = (I_t/I_s) tan beta,
    gamma = |beta - theta| (space cone), constant over the run; prolate rolls outside
    (angle(e_s, h) = beta + gamma), oblate inside (= beta - gamma); and the rolling
    condition (|h|/I_t) sin gamma = |sigma| sin beta, sigma = (I_t - I_s) w_s / I_t."""
    cf = axisymmetric_closed_form(case)
    traj = run(case, method)
    c = poinsot_geometry(traj).cones
    assert c is not None
    assert c.shape == ("prolate" if cf["i_s"] < cf["i_t"] else "oblate")
    assert c.contact == ("outside" if c.shape == "prolate" else "inside")
    assert math.isclose(c.I_s, cf["i_s"], rel_tol=1e-12) and math.isclose(
        c.I_t, cf["i_t"], rel_tol=1e-12
    )
    np.testing.assert_allclose(c.body_half_angle_t, cf["beta"], rtol=1e-9)
    np.testing.assert_allclose(c.space_half_angle_t, cf["gamma"], rtol=1e-9)
    assert math.isclose(c.nutation, cf["theta"], rel_tol=1e-12)
    assert math.isclose(
        math.tan(cf["theta"]), cf["i_t"] / cf["i_s"] * math.tan(cf["beta"]), rel_tol=1e-12
    )
    if c.shape == "prolate":
        assert math.isclose(c.nutation, c.body_half_angle + c.space_half_angle, rel_tol=1e-12)
    else:
        assert math.isclose(c.nutation, c.body_half_angle - c.space_half_angle, rel_tol=1e-12)
    sigma = (cf["i_t"] - cf["i_s"]) * cf["w_s"] / cf["i_t"]
    assert math.isclose(
        cf["h"] / cf["i_t"] * math.sin(c.space_half_angle),
        abs(sigma) * math.sin(c.body_half_angle),
        rel_tol=1e-10,
    )


@pytest.mark.parametrize("case", ["oblate", "prolate"])
def test_cones_touch_along_omega_invariant(case: str) -> None:
    """invariant: the posed body cone (about R e_s) and the space cone (about h_N) both
    contain omega_N at every sample; the meshes' rims make their half-angles with their axes."""
    traj = run(case, "exact")
    geom = poinsot_geometry(traj)
    c = geom.cones
    s_N = geom.R_NB @ c.symmetry_axis_B
    w_hat = geom.contact_N / np.linalg.norm(geom.contact_N, axis=-1, keepdims=True)
    np.testing.assert_allclose(
        np.arccos(np.clip(np.sum(w_hat * s_N, -1), -1, 1)), c.body_half_angle, atol=1e-7
    )
    np.testing.assert_allclose(
        np.arccos(np.clip(w_hat @ geom.plane_normal_N[0], -1, 1)), c.space_half_angle, atol=1e-7
    )
    for verts, axis, angle in (
        (c.body_vertices_B, c.symmetry_axis_B, c.body_half_angle),
        (c.space_vertices_N, geom.plane_normal_N[0], c.space_half_angle),
    ):
        rim = verts[1:] / np.linalg.norm(verts[1:], axis=-1, keepdims=True)
        np.testing.assert_allclose(np.arccos(np.clip(rim @ axis, -1, 1)), angle, atol=1e-7)
        np.testing.assert_allclose(verts[0], 0.0)
        np.testing.assert_allclose(
            np.linalg.norm(verts[1:], axis=-1), np.linalg.norm(traj.omega_B[0]), rtol=1e-12
        )


def test_triaxial_and_spherical_have_no_cones() -> None:
    assert poinsot_geometry(run("tumbling", "exact")).cones is None
    traj = pr.propagate(
        inertia_B=[5.0, 5.0, 5.0], omega0_B=[0.1, 0.2, 0.3], duration=1.0, step=0.1, method="exact"
    )
    assert poinsot_geometry(traj).cones is None


def test_cone_half_angles_function_closed_form() -> None:
    """closed form, on a bare state: the function's three angles for an oblate body."""
    beta, gamma, theta = cone_half_angles([0.3, -0.4, -2.0], np.diag([3.0, 3.0, 5.0]), [0, 0, 1.0])
    assert math.isclose(float(beta), math.atan2(0.5, 2.0), rel_tol=1e-14)
    assert math.isclose(float(theta), math.atan2(3 * 0.5, 5 * 2.0), rel_tol=1e-14)
    assert math.isclose(float(gamma), float(beta - theta), rel_tol=1e-12)


def test_plane_moves_under_torque_invariant() -> None:
    """invariant: under Vincenzi's constant torque h_N turns and T grows: the plane is flagged
    as moving, and the contact point still lies on each sample's plane and scaled ellipsoid."""
    traj = pr.propagate_scenario(pr.load_scenario("seed_constant_torque"))
    geom = poinsot_geometry(traj)
    assert geom.plane_moves and not geom.torque_free and geom.polhode_loop_B is None
    assert geom.plane_tilt > 1e-4 and np.ptp(geom.ellipsoid_scale) > 0.1
    assert np.ptp(geom.plane_distance) > 0.1 * geom.plane_distance[0]
    np.testing.assert_allclose(
        np.sum(geom.contact_N * geom.plane_normal_N, -1), geom.plane_distance, rtol=1e-13
    )
    x_B = body_points(geom, geom.contact_N)
    np.testing.assert_allclose(
        np.einsum("ni,ij,nj->n", x_B, traj.inertia_B, x_B), 2.0 * traj.T, rtol=1e-13
    )


def test_plane_frames_orthonormal_and_disc_covers_herpolhode_invariant() -> None:
    """invariant: plane frames are right-handed orthonormal with n as third column and turn
    minimally (u stays close to transported u0); the posed disc and grid lie in the plane and
    the disc covers the herpolhode."""
    traj = pr.propagate_scenario(pr.load_scenario("seed_constant_torque"))
    geom = poinsot_geometry(traj)
    f = geom.plane_frame_N
    np.testing.assert_allclose(
        np.swapaxes(f, 1, 2) @ f, np.broadcast_to(np.eye(3), f.shape), atol=1e-13
    )
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-13)
    np.testing.assert_allclose(f[..., 2], geom.plane_normal_N, atol=1e-15)
    # minimal rotation: u_i has no component along n_0 x n_i beyond what the tilt requires
    assert np.all(np.sum(f[1:, :, 0] * f[:-1, :, 0], -1) > 0.99)
    for i in (0, len(traj) // 2, len(traj) - 1):
        disc, grid = pose_plane(geom, i)
        for pts in (disc, grid.reshape(-1, 3)):
            np.testing.assert_allclose(
                pts @ geom.plane_normal_N[i], geom.plane_distance[i], rtol=1e-12
            )
        ends = np.linalg.norm(grid.reshape(-1, 3) - geom.plane_centre_N[i], axis=-1)
        np.testing.assert_allclose(ends, geom.disc_radius, rtol=1e-12)
    assert np.max(np.linalg.norm(geom.herpolhode_local, axis=-1)) < geom.disc_radius
    frames = plane_frames(np.array([[0, 0, 1.0], [0, 0, -1.0]]))  # antipodal: rebuilt
    np.testing.assert_allclose(np.linalg.det(frames), 1.0)


@pytest.mark.slow  # ~3 s on its own
def test_polhode_loop_contains_run_cross_implementation() -> None:
    """cross-implementation: the closed polhode (momentum-space geometry of
    propagation.analysis.polhode, mapped by I^-1) passes through every propagated omega_B sample."""
    traj = run("tumbling", "rk45")
    geom = poinsot_geometry(traj, n_loop=4096)
    loop = geom.polhode_loop_B
    seg = np.max(np.linalg.norm(np.diff(loop, axis=0), axis=-1))
    dist = np.min(np.linalg.norm(traj.omega_B[:, None, :] - loop[None, ::1, :], axis=-1), axis=1)
    assert np.max(dist) < seg  # within one chord of the polyline
    np.testing.assert_array_equal(geom.polhode_B, traj.omega_B)


def test_mesh_function_and_arrays_input() -> None:
    # semi-axes sqrt(2T/I_k) = 2, sqrt(8/3), sqrt(2) for T = 4 J; n_lat = 4 and n_lon = 8
    # put vertices on all six axis tips
    v, f = poinsot_ellipsoid_mesh(np.diag([2.0, 3.0, 4.0]), 4.0, n_lat=4, n_lon=8)
    assert v.shape == (2 + 3 * 8, 3) and f.shape == (2 * 8 * 3, 3)
    np.testing.assert_allclose(np.max(np.abs(v), axis=0), [2.0, np.sqrt(8 / 3), np.sqrt(2.0)])
    traj = run("dzhanibekov", "exact")
    g = poinsot_geometry(t=traj.t, q_BN=traj.q, omega_B=traj.omega_B, inertia_B=traj.inertia_B)
    np.testing.assert_array_equal(g.contact_N, poinsot_geometry(traj).contact_N)
    m = cone_mesh([0, 0, 2.0], 0.0, 1.0, n_seg=3)[0]
    np.testing.assert_allclose(m[1:], [[0, 0, 1.0]] * 3, atol=1e-15)


Q1 = [[0, 0, 0, 1.0]]
W1 = np.ones((1, 3))
BAD = [
    (dict(q_BN=[[0, 0, 1.0]] * 5, omega_B=W1.repeat(5, 0)), r"q_BN must have shape \(N, 4\)"),
    (dict(q_BN=Q1 * 5, omega_B=np.ones((5, 4))), r"omega_B must have shape \(N, 3\)"),
    (dict(q_BN=Q1 * 4, omega_B=W1.repeat(5, 0)), "4 samples but omega_B has 5"),
    (dict(q_BN=[[0, 0, 0, 2.0]] * 5, omega_B=W1.repeat(5, 0)), "unit quaternions"),
    (dict(q_BN=Q1 * 5, omega_B=np.zeros((5, 3))), r"T = 0 J at sample 0"),
    (dict(q_BN=Q1 * 5, omega_B=[[np.nan, 0, 0]] * 5), "omega_B must be finite"),
    (dict(q_BN=Q1 * 3, omega_B=W1.repeat(3, 0), t=[0, 1, 1]), "strictly increasing"),
    (dict(q_BN=Q1 * 3, omega_B=W1.repeat(3, 0), inertia_B=[1.0, 1.0, 3.0]), "triangle"),
    (dict(q_BN=Q1 * 3, omega_B=W1.repeat(3, 0), disc_margin=0.0), "disc_margin"),
    (dict(q_BN=Q1 * 3, omega_B=W1.repeat(3, 0), n_lat=1), "n_lat"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD)
def test_bad_inputs_refused(kwargs, match) -> None:
    kwargs = {"inertia_B": np.diag([1.0, 2.0, 3.0]), **kwargs}
    with pytest.raises(ValueError, match=match):
        poinsot_geometry(**kwargs)


def test_bad_trajectory_and_mixed_inputs_refused() -> None:
    traj = run("dzhanibekov", "exact")
    with pytest.raises(ValueError, match="not both"):
        poinsot_geometry(traj, omega_B=traj.omega_B)
    with pytest.raises(ValueError, match="attributes t, q, omega_B"):
        poinsot_geometry(object())
    with pytest.raises(ValueError, match="T must be a positive"):
        poinsot_ellipsoid_mesh(np.eye(3), 0.0)
