"""Quaternion algebra: against scipy's Rotation (cross-implementation) and Vincenzi's L(q)."""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.core import quaternion as qa
from scipy.spatial.transform import Rotation

RNG = np.random.default_rng(20261214)


def random_quats(n: int) -> np.ndarray:
    return Rotation.random(n, random_state=RNG).as_quat()  # scalar last


def test_cross_scipy_product_composes_active_rotations():
    q, r = random_quats(200), random_quats(200)
    expected = (Rotation.from_quat(q) * Rotation.from_quat(r)).as_matrix()
    got = Rotation.from_quat(qa.quat_multiply(q, r)).as_matrix()
    np.testing.assert_allclose(got, expected, atol=1e-14)


def test_published_seed_left_matrix_matches_product():
    # Vincenzi sec. 1: q ⊗ r = L(q) r.
    q, r = random_quats(50), random_quats(50)
    via_matrix = np.einsum("nij,nj->ni", qa.left_matrix(q), r)
    np.testing.assert_allclose(via_matrix, qa.quat_multiply(q, r), atol=1e-15)
    x, y, z, w = q[0]
    printed = np.array([[w, -z, y, x], [z, w, -x, y], [-y, x, w, z], [-x, -y, -z, w]])
    np.testing.assert_array_equal(qa.left_matrix(q[0]), printed)


def test_cross_scipy_rotate_is_active_body_to_inertial():
    q = random_quats(100)
    v = RNG.normal(size=(100, 3))
    np.testing.assert_allclose(qa.quat_rotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-14)


def test_cross_scipy_axis_angle_and_rotvec():
    rv = RNG.normal(size=(100, 3))
    np.testing.assert_allclose(
        Rotation.from_quat(qa.quat_from_rotvec(rv)).as_matrix(),
        Rotation.from_rotvec(rv).as_matrix(),
        atol=1e-14,
    )
    q = random_quats(100)
    np.testing.assert_allclose(qa.quat_to_rotvec(q), Rotation.from_quat(q).as_rotvec(), atol=1e-12)
    axis, angle = RNG.normal(size=(10, 3)), RNG.uniform(-3, 3, 10)
    expected = Rotation.from_rotvec(axis / np.linalg.norm(axis, axis=1)[:, None] * angle[:, None])
    np.testing.assert_allclose(
        Rotation.from_quat(qa.quat_from_axis_angle(axis, angle)).as_matrix(),
        expected.as_matrix(),
        atol=1e-14,
    )


def test_invariant_small_and_large_angles():
    assert np.allclose(qa.quat_from_rotvec(np.zeros(3)), [0, 0, 0, 1])
    tiny = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(qa.quat_to_rotvec(qa.quat_from_rotvec(tiny)), tiny, rtol=1e-9)
    near_pi = np.array([0.0, 0.0, np.pi - 1e-9])
    np.testing.assert_allclose(qa.quat_to_rotvec(qa.quat_from_rotvec(near_pi)), near_pi, atol=1e-12)


def test_invariant_angle_between_sign_insensitive():
    q = random_quats(20)
    # atan2 form: exact to rounding (an arccos form would lose ~1e-8 here).
    np.testing.assert_allclose(qa.rotation_angle_between(q, -q), 0.0, atol=1e-15)
    dq = qa.quat_from_axis_angle([0, 0, 1], 1e-6)
    np.testing.assert_allclose(
        qa.rotation_angle_between(qa.quat_multiply(q, dq), q), 1e-6, rtol=1e-6
    )


def test_invariant_continuity_flips_to_positive_dots():
    q = random_quats(1)[0]
    series = np.array([q, -q, q, -q, -q])
    out = qa.quat_continuous(series)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)
    np.testing.assert_array_equal(out[0], q)
    out2 = qa.quat_continuous(series, q_prev=-q)
    np.testing.assert_array_equal(out2[0], -q)


@pytest.mark.parametrize(
    "bad, msg",
    [
        ([0, 0, 0, 0], "zero norm"),
        ([np.nan, 0, 0, 1], "finite"),
        ([np.inf, 0, 0, 1], "finite"),
        ([1, 0, 0], r"\(\.\.\., 4\)"),
    ],
)
def test_invalid_quaternion_messages(bad, msg):
    with pytest.raises(ValueError, match=msg):
        qa.quat_normalize(bad)
