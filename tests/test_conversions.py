"""Tests of propagation.core.conversions (Vincenzi sec. 2; docs/conventions.md).

Oracles, named in each test:
* ``scipy``: ``scipy.spatial.transform.Rotation``, an independent implementation. Per
  docs/conventions.md, ``C = Rotation.from_quat(q).as_matrix().T`` and sequence ``"ijk"`` is scipy's
  intrinsic ``"IJK"`` transposed.
* ``seed_formula``: the matrices and formulas printed in Vincenzi sec. 2, written out element
  by element here (with the DCM-to-Euler errata of docs/conventions.md).
* ``invariant``: properties that hold whatever the implementation (round trips, continuity).
"""

from __future__ import annotations

import inspect

import attitude_lab.propagation.core.conversions as conversions_module
import numpy as np
import pytest
from attitude_lab.propagation.core.conversions import (
    EULER_SEQUENCES,
    GIMBAL_LOCK_THRESHOLD,
    dcm_to_euler,
    dcm_to_quat,
    euler_to_dcm,
    euler_to_quat,
    quat_to_dcm,
    quat_to_euler,
    unwrap_euler,
    validate_dcm,
)
from attitude_lab.propagation.core.trajectory import Trajectory
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

TAIT_BRYAN = [s for s in EULER_SEQUENCES if len(set(s)) == 3]
PROPER = [s for s in EULER_SEQUENCES if s[0] == s[2]]
N_RANDOM = 1000
#: Round trips DCM -> Euler -> DCM, anywhere including at and near gimbal lock (measured:
#: <= 1.1e-15 at 1e-6, 1e-7, 1e-9 rad from lock and <= 1e-16 exactly at lock).
ROUND_TRIP_TOL = 1e-13


def scipy_seq(sequence: str) -> str:
    """Our "ijk" is scipy's intrinsic (uppercase) "IJK"."""
    return sequence.translate(str.maketrans("123", "XYZ"))


def scipy_dcm(rot: Rotation) -> np.ndarray:
    """Inertial-to-body DCM of a scipy rotation: the transpose of its (active) matrix."""
    return np.swapaxes(rot.as_matrix(), -1, -2)


def angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Difference a - b wrapped into [-180, 180), so 180 and -180 compare equal."""
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def random_rotations() -> Rotation:
    return Rotation.random(N_RANDOM, random_state=20240611)


def random_angles(sequence: str, n: int, seed: int) -> np.ndarray:
    """Angles [deg] inside the documented output ranges of ``sequence``."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-180.0, 180.0, size=(n, 3))
    a[:, 1] = rng.uniform(0.0, 180.0, n) if sequence[0] == sequence[2] else rng.uniform(-90, 90, n)
    return a


# --------------------------------------------------------------------------------------------
# Quaternion -> DCM
# --------------------------------------------------------------------------------------------


def seed_c_of_q(q: np.ndarray) -> np.ndarray:
    """Vincenzi sec. 2, "Quaternion to DCM", element by element, q = [q1, q2, q3, q4]."""
    q1, q2, q3, q4 = q / np.linalg.norm(q)
    return np.array(
        [
            [q1**2 - q2**2 - q3**2 + q4**2, 2 * (q1 * q2 + q3 * q4), 2 * (q1 * q3 - q2 * q4)],
            [2 * (q1 * q2 - q3 * q4), -(q1**2) + q2**2 - q3**2 + q4**2, 2 * (q2 * q3 + q1 * q4)],
            [2 * (q1 * q3 + q2 * q4), 2 * (q2 * q3 - q1 * q4), -(q1**2) - q2**2 + q3**2 + q4**2],
        ]
    )


def test_seed_formula_quat_to_dcm():
    rng = np.random.default_rng(1)
    qs = rng.normal(size=(200, 4))
    got = quat_to_dcm(qs)
    for q, c in zip(qs, got, strict=True):
        np.testing.assert_allclose(c, seed_c_of_q(q), atol=1e-15)


def test_scipy_oracle_quat_to_dcm_is_transposed_active_matrix():
    rng = np.random.default_rng(2)
    qs = rng.normal(size=(N_RANDOM, 4)) * rng.uniform(0.1, 10.0, size=(N_RANDOM, 1))
    np.testing.assert_allclose(quat_to_dcm(qs), scipy_dcm(Rotation.from_quat(qs)), atol=1e-15)


def test_invariant_quat_to_dcm_maps_inertial_to_body():
    # v_N = R(q) v_B (quat_rotate) and v_B = C v_N: C undoes the active rotation.
    from attitude_lab.propagation.core.quaternion import quat_rotate

    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    v_B = rng.normal(size=(50, 3))
    v_N = quat_rotate(q, v_B)
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", quat_to_dcm(q), v_N), v_B, atol=1e-14)


def test_invariant_quat_to_dcm_shapes_and_sign():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(2, 5, 4))
    c = quat_to_dcm(q)
    assert c.shape == (2, 5, 3, 3)
    np.testing.assert_allclose(quat_to_dcm(-q), c, atol=1e-15)
    assert quat_to_dcm([0, 0, 0, 1]).shape == (3, 3)
    np.testing.assert_allclose(quat_to_dcm([0, 0, 0, 2.0]), np.eye(3))


# --------------------------------------------------------------------------------------------
# DCM -> quaternion
# --------------------------------------------------------------------------------------------


def test_scipy_oracle_dcm_to_quat(random_rotations):
    q = dcm_to_quat(scipy_dcm(random_rotations))
    q_ref = random_rotations.as_quat()
    # Same attitude up to the double cover: |q . q_ref| = 1.
    np.testing.assert_allclose(np.abs(np.sum(q * q_ref, axis=-1)), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)


def test_invariant_dcm_to_quat_inverts_quat_to_dcm(random_rotations):
    c = scipy_dcm(random_rotations)
    np.testing.assert_allclose(quat_to_dcm(dcm_to_quat(c)), c, atol=1e-15)


def seed_dcm_to_quat_branch(c: np.ndarray, branch: str) -> np.ndarray:
    """Vincenzi sec. 2, "DCM to Quaternion", one branch written out, then normalised."""
    (c11, c12, c13), (c21, c22, c23), (c31, c32, c33) = c
    if branch == "trace":
        q4 = 0.5 * np.sqrt(1 + c11 + c22 + c33)
        q = [(c23 - c32) / (4 * q4), (c31 - c13) / (4 * q4), (c12 - c21) / (4 * q4), q4]
    elif branch == "C11":
        q1 = 0.5 * np.sqrt(1 + c11 - c22 - c33)
        q = [q1, (c12 + c21) / (4 * q1), (c13 + c31) / (4 * q1), (c23 - c32) / (4 * q1)]
    elif branch == "C22":
        q2 = 0.5 * np.sqrt(1 - c11 + c22 - c33)
        q = [(c12 + c21) / (4 * q2), q2, (c23 + c32) / (4 * q2), (c31 - c13) / (4 * q2)]
    else:
        q3 = 0.5 * np.sqrt(1 - c11 - c22 + c33)
        q = [(c13 + c31) / (4 * q3), (c23 + c32) / (4 * q3), q3, (c12 - c21) / (4 * q3)]
    q = np.array(q)
    return q / np.linalg.norm(q)


@pytest.mark.parametrize(
    ("branch", "axis", "angle_deg"),
    [
        ("trace", [0.3, -0.5, 0.8], 40.0),  # small rotation: trace > 0
        ("C11", [1.0, 0.2, -0.1], 170.0),  # near-half-turn about x: C11 largest
        ("C22", [0.1, 1.0, 0.3], 175.0),
        ("C33", [-0.2, 0.1, 1.0], 180.0),  # exact half-turn: w = 0
    ],
)
def test_seed_formula_dcm_to_quat_each_branch(branch, axis, angle_deg):
    rot = Rotation.from_rotvec(np.radians(angle_deg) * np.array(axis) / np.linalg.norm(axis))
    c = scipy_dcm(rot)
    trace, diag = np.trace(c), np.diag(c)
    # The constructed input really exercises the intended branch.
    if branch == "trace":
        assert trace > 0
    else:
        assert trace <= 0
        assert ["C11", "C22", "C33"][int(np.argmax(diag))] == branch
    q = dcm_to_quat(c)
    np.testing.assert_allclose(q, seed_dcm_to_quat_branch(c, branch), atol=1e-15)
    # ... and describes the same attitude as scipy's quaternion.
    assert abs(abs(np.dot(q, rot.as_quat())) - 1.0) < 1e-14
    # The pivot of the branch is the largest component, returned positive (>= 1/2).
    pivot = {"trace": 3, "C11": 0, "C22": 1, "C33": 2}[branch]
    assert q[pivot] >= 0.5


def test_invariant_dcm_to_quat_sign_continuity_along_series():
    # A steady turn through two full revolutions: q(t) = [sin(a/2) n, cos(a/2)] is
    # continuous and changes sign after 360 deg; the branches alone would jump between covers.
    n = np.array([1.0, 2.0, -2.0]) / 3.0
    angle = np.linspace(0.0, 4.0 * np.pi, 721)
    q_true = np.concatenate([np.sin(angle / 2)[:, None] * n, np.cos(angle / 2)[:, None]], axis=1)
    q = dcm_to_quat(quat_to_dcm(q_true))
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0.0)
    np.testing.assert_allclose(q * np.sign(np.dot(q[0], q_true[0])), q_true, atol=1e-14)
    # q_prev fixes the cover of the first sample, hence of the whole series.
    q_neg = dcm_to_quat(quat_to_dcm(q_true), q_prev=-q_true[0])
    np.testing.assert_allclose(q_neg, -q_true, atol=1e-14)
    # Single matrix with q_prev, as in Vincenzi sec. 2: flip when q . q_prev < 0.
    single = dcm_to_quat(quat_to_dcm(q_true[100]), q_prev=-q_true[99])
    np.testing.assert_allclose(single, -q_true[100], atol=1e-14)


def test_invariant_dcm_to_quat_batched_shapes():
    rot = Rotation.random(12, random_state=5)
    c = scipy_dcm(rot).reshape(3, 4, 3, 3)
    q = dcm_to_quat(c)
    assert q.shape == (3, 4, 4)
    np.testing.assert_allclose(quat_to_dcm(q), c, atol=1e-15)
    with pytest.raises(ValueError, match="q_prev"):
        dcm_to_quat(c, q_prev=[0, 0, 0, 1])


# --------------------------------------------------------------------------------------------
# Euler -> DCM
# --------------------------------------------------------------------------------------------


def seed_euler123_dcm(phi: float, theta: float, psi: float) -> np.ndarray:
    """Vincenzi sec. 2, "Euler Angles to DCM" (1-2-3), element by element [rad]."""
    cph, sph = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [cth * cps, cps * sth * sph + sps * cph, -cps * sth * cph + sps * sph],
            [-sps * cth, -sps * sth * sph + cps * cph, sps * sth * cph + cps * sph],
            [sth, -cth * sph, cth * cph],
        ]
    )


def test_seed_formula_euler_to_dcm_123():
    rng = np.random.default_rng(6)
    angles = rng.uniform(-360.0, 360.0, size=(200, 3))
    got = euler_to_dcm(angles, "123")
    for a, c in zip(np.radians(angles), got, strict=True):
        np.testing.assert_allclose(c, seed_euler123_dcm(*a), atol=1e-15)
    np.testing.assert_allclose(
        euler_to_dcm(np.radians(angles), "123", degrees=False), got, atol=1e-15
    )


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_scipy_oracle_euler_to_dcm(sequence):
    angles = np.random.default_rng(7).uniform(-400.0, 400.0, size=(N_RANDOM, 3))
    expected = scipy_dcm(Rotation.from_euler(scipy_seq(sequence), angles, degrees=True))
    np.testing.assert_allclose(euler_to_dcm(angles, sequence), expected, atol=1e-15)


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_invariant_euler_to_dcm_is_product_of_elementary_frame_rotations(sequence):
    # C = Rk(a3) Rj(a2) Ri(a1), R the passive elementary rotations of docs/conventions.md.
    def r(axis: int, a: float) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        return {
            1: np.array([[1, 0, 0], [0, c, s], [0, -s, c]]),
            2: np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]),
            3: np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]),
        }[axis]

    i, j, k = (int(ch) for ch in sequence)
    a1, a2, a3 = 0.3, -1.1, 2.5
    expected = r(k, a3) @ r(j, a2) @ r(i, a1)
    np.testing.assert_allclose(euler_to_dcm([a1, a2, a3], sequence, degrees=False), expected)


# --------------------------------------------------------------------------------------------
# DCM -> Euler
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_scipy_oracle_dcm_to_euler(sequence, random_rotations):
    got = dcm_to_euler(scipy_dcm(random_rotations), sequence)
    expected = random_rotations.as_euler(scipy_seq(sequence), degrees=True)
    np.testing.assert_allclose(angle_diff_deg(got, expected), 0.0, atol=1e-9)
    # Documented output ranges.
    assert np.all((got[:, [0, 2]] > -180.0) & (got[:, [0, 2]] <= 180.0))
    if sequence in PROPER:
        assert np.all((got[:, 1] >= 0.0) & (got[:, 1] <= 180.0))
    else:
        assert np.all((got[:, 1] >= -90.0) & (got[:, 1] <= 90.0))


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_invariant_round_trip_random(sequence, random_rotations):
    c = scipy_dcm(random_rotations)
    assert np.max(np.abs(euler_to_dcm(dcm_to_euler(c, sequence), sequence) - c)) < ROUND_TRIP_TOL
    # Euler -> DCM -> Euler gives back angles that are inside the output ranges.
    angles = random_angles(sequence, N_RANDOM, seed=8)
    back = dcm_to_euler(euler_to_dcm(angles, sequence), sequence)
    np.testing.assert_allclose(angle_diff_deg(back, angles), 0.0, atol=1e-9)
    back_rad = dcm_to_euler(euler_to_dcm(angles, sequence), sequence, degrees=False)
    np.testing.assert_allclose(np.degrees(back_rad), back, atol=1e-12)


def test_seed_formula_dcm_to_euler_123_errata(random_rotations):
    # docs/conventions.md errata: theta = asin(C31), phi = atan2(-C32, C33), psi = atan2(-C21, C11).
    c = scipy_dcm(random_rotations)
    got = np.radians(dcm_to_euler(c, "123"))
    np.testing.assert_allclose(got[:, 1], np.arcsin(c[:, 2, 0]), atol=1e-10)
    np.testing.assert_allclose(got[:, 0], np.arctan2(-c[:, 2, 1], c[:, 2, 2]), atol=1e-12)
    np.testing.assert_allclose(got[:, 2], np.arctan2(-c[:, 1, 0], c[:, 0, 0]), atol=1e-12)


@pytest.mark.parametrize("theta", [90.0, -90.0])
def test_seed_formula_gimbal_lock_123_errata(theta):
    # At lock Vincenzi sets psi = 0 and solves phi; with the errata of docs/conventions.md:
    # phi = atan2(C12, -C13) at theta = +90, phi = atan2(-C12, C13) at theta = -90.
    rng = np.random.default_rng(9)
    angles = rng.uniform(-180.0, 180.0, size=(200, 3))
    angles[:, 1] = theta
    c = euler_to_dcm(angles, "123")
    got = dcm_to_euler(c, "123")
    if theta > 0:
        phi = np.arctan2(c[:, 0, 1], -c[:, 0, 2])
    else:
        phi = np.arctan2(-c[:, 0, 1], c[:, 0, 2])
    assert np.all(got[:, 2] == 0.0)
    np.testing.assert_allclose(angle_diff_deg(got[:, 0], np.degrees(phi)), 0.0, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], theta, atol=1e-12)
    # Vincenzi's uncorrected -90 formula atan2(C12, C13) gives -phi: it is not what we return.
    if theta < 0:
        wrong = np.degrees(np.arctan2(c[:, 0, 1], c[:, 0, 2]))
        assert np.max(np.abs(angle_diff_deg(got[:, 0], wrong))) > 1.0


def lock_values(sequence: str) -> list[float]:
    return [0.0, 180.0] if sequence in PROPER else [90.0, -90.0]


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_invariant_round_trip_exactly_at_gimbal_lock(sequence):
    rng = np.random.default_rng(10)
    for lock in lock_values(sequence):
        angles = rng.uniform(-180.0, 180.0, size=(300, 3))
        angles[:, 1] = lock
        c = euler_to_dcm(angles, sequence)
        back = dcm_to_euler(c, sequence)
        assert np.all(back[:, 2] == 0.0), f"{sequence} at {lock}: a3 must be set to 0"
        np.testing.assert_allclose(angle_diff_deg(back[:, 1], lock), 0.0, atol=1e-12)
        assert np.max(np.abs(euler_to_dcm(back, sequence) - c)) < ROUND_TRIP_TOL
        # The same attitudes given as quaternions (rounding enters differently).
        q = Rotation.from_euler(scipy_seq(sequence), angles, degrees=True).as_quat()
        back_q = quat_to_euler(q, sequence)
        assert np.all(back_q[:, 2] == 0.0)
        assert np.max(np.abs(euler_to_dcm(back_q, sequence) - quat_to_dcm(q))) < ROUND_TRIP_TOL


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
@pytest.mark.parametrize("offset_rad", [1e-6, 1e-7, 1e-9])
def test_invariant_round_trip_near_gimbal_lock(sequence, offset_rad):
    assert offset_rad > GIMBAL_LOCK_THRESHOLD  # these are resolved, not locked
    rng = np.random.default_rng(11)
    for lock in lock_values(sequence):
        for side in (1.0, -1.0):
            angles = rng.uniform(-180.0, 180.0, size=(300, 3))
            angles[:, 1] = lock + side * np.degrees(offset_rad)
            c = euler_to_dcm(angles, sequence)
            back = dcm_to_euler(c, sequence)
            err = np.max(np.abs(euler_to_dcm(back, sequence) - c))
            assert err < ROUND_TRIP_TOL, f"{sequence} {lock}{side:+.0f}*{offset_rad}: {err:.2e}"
            # The middle angle keeps its distance from lock: it is not snapped.
            dist = np.radians(np.abs(angle_diff_deg(np.abs(back[:, 1]), abs(lock))))
            np.testing.assert_allclose(dist, offset_rad, rtol=1e-6)


def test_invariant_gimbal_lock_threshold_is_honoured():
    # Inside the threshold: locked (a3 = 0) and still within ~2 * distance of C.
    offset = 0.5 * GIMBAL_LOCK_THRESHOLD
    c = euler_to_dcm([10.0, 90.0 - np.degrees(offset), 20.0], "123")
    back = dcm_to_euler(c, "123")
    assert back[2] == 0.0
    np.testing.assert_allclose(back[0], 30.0, atol=1e-9)
    assert np.max(np.abs(euler_to_dcm(back, "123") - c)) < 1e-12


def test_scipy_oracle_composites(random_rotations):
    q = random_rotations.as_quat()
    for sequence in ("123", "313", "231"):
        angles = quat_to_euler(q, sequence)
        expected = random_rotations.as_euler(scipy_seq(sequence), degrees=True)
        np.testing.assert_allclose(angle_diff_deg(angles, expected), 0.0, atol=1e-9)
        q_back = euler_to_quat(angles, sequence)
        np.testing.assert_allclose(np.abs(np.sum(q_back * q, axis=-1)), 1.0, atol=1e-14)
        # A series of Euler angles comes back as a sign-continuous quaternion series.
        assert np.all(np.sum(q_back[1:] * q_back[:-1], axis=-1) >= 0.0)
    angles = np.radians(quat_to_euler(q, "321"))
    np.testing.assert_allclose(quat_to_euler(q, "321", degrees=False), angles, atol=1e-12)


def test_invariant_vectorised_shapes():
    angles = np.random.default_rng(12).uniform(-90, 90, size=(2, 3, 3))
    c = euler_to_dcm(angles, "213")
    assert c.shape == (2, 3, 3, 3)
    assert dcm_to_euler(c, "213").shape == (2, 3, 3)
    assert euler_to_quat(angles, "213").shape == (2, 3, 4)
    assert euler_to_dcm([1.0, 2.0, 3.0]).shape == (3, 3)
    assert dcm_to_euler(np.eye(3)).shape == (3,)
    np.testing.assert_array_equal(dcm_to_euler(np.eye(3)), [0.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# Unwrapping
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("degrees", [True, False])
def test_invariant_unwrap_steadily_rotating_series(degrees):
    # Yaw turns steadily through several revolutions (Vincenzi Fig. 5) with fixed roll/pitch.
    t = np.linspace(0.0, 1000.0, 5001)
    psi = -170.0 + 7.3 * t  # deg, ~20 turns, 1.46 deg per sample
    phi, theta = 12.0, -35.0
    truth = np.stack([np.full_like(t, phi), np.full_like(t, theta), psi], axis=1)
    wrapped = dcm_to_euler(euler_to_dcm(truth, "123"), "123", degrees=degrees)
    scale = 1.0 if degrees else np.pi / 180.0
    assert np.max(np.abs(np.diff(wrapped[:, 2]))) > 300.0 * scale  # it really wraps
    unwrapped = unwrap_euler(wrapped, degrees=degrees)
    np.testing.assert_allclose(unwrapped, truth * scale, atol=1e-9)
    # Several series at once, time along axis 1: shape (2, N, 3).
    both = unwrap_euler(np.stack([wrapped, wrapped]), degrees=degrees, axis=1)
    np.testing.assert_allclose(both, np.stack([truth, truth]) * scale, atol=1e-9)


def test_invariant_unwrap_leaves_continuous_series_alone():
    angles = np.stack([np.linspace(-10, 10, 50)] * 3, axis=1)
    np.testing.assert_array_equal(unwrap_euler(angles), angles)
    with pytest.raises(ValueError, match="shape"):
        unwrap_euler(np.zeros((5, 2)))


# --------------------------------------------------------------------------------------------
# Invalid input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("q", "match"),
    [
        ([0.0, 0.0, 0.0, 0.0], "zero norm"),
        ([np.nan, 0.0, 0.0, 1.0], "finite"),
        ([np.inf, 0.0, 0.0, 1.0], "finite"),
        ([0.0, 0.0, 1.0], r"shape \(\.\.\., 4\)"),
        (1.0, r"shape \(\.\.\., 4\)"),
    ],
)
def test_invalid_quaternion_is_refused(q, match):
    with pytest.raises(ValueError, match=match):
        quat_to_dcm(q)
    with pytest.raises(ValueError, match=match):
        quat_to_euler(q)


def test_invalid_zero_quaternion_in_a_batch_is_refused():
    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="zero norm"):
        quat_to_dcm(q)


def test_invalid_dcm_reflection_is_refused():
    reflection = np.diag([1.0, 1.0, -1.0])  # orthonormal, det = -1
    for func in (validate_dcm, dcm_to_quat, dcm_to_euler):
        with pytest.raises(ValueError, match=r"improper rotation \(det = -1\): a reflection"):
            func(reflection)
    with pytest.raises(ValueError, match="improper"):
        validate_dcm(reflection, orthonormalize=True)  # no nearest *rotation* from a reflection
    batch = np.stack([np.eye(3), -np.eye(3)])
    with pytest.raises(ValueError, match=r"dcm\[1\] is an improper rotation"):
        validate_dcm(batch)


def test_invalid_dcm_not_orthonormal_is_refused_with_measured_error():
    c = scipy_dcm(Rotation.from_euler("XYZ", [10, 20, 30], degrees=True))
    bad = c.copy()
    bad[0, 0] += 1e-3
    measured = np.max(np.abs(bad @ bad.T - np.eye(3)))
    with pytest.raises(ValueError, match="not orthonormal within tol=1e-06") as info:
        dcm_to_quat(bad)
    assert f"{measured:.3g}" in str(info.value)
    with pytest.raises(ValueError, match="not orthonormal"):
        dcm_to_euler(bad, "321")
    with pytest.raises(ValueError, match="sensor_to_body is not orthonormal"):
        validate_dcm(bad, name="sensor_to_body")
    # A looser tolerance accepts it; a perturbation inside tol is accepted by default.
    validate_dcm(bad, tol=1e-2)
    small = c.copy()
    small[1, 2] += 1e-8
    np.testing.assert_array_equal(validate_dcm(small), small)


def test_scipy_oracle_orthonormalize_gives_nearest_rotation():
    c = scipy_dcm(Rotation.from_euler("ZXZ", [40, 70, -20], degrees=True))
    noisy = c + np.random.default_rng(13).normal(scale=1e-3, size=(3, 3))
    fixed = validate_dcm(noisy, orthonormalize=True)
    u, _ = polar(noisy)  # nearest orthogonal matrix, independently
    np.testing.assert_allclose(fixed, u, atol=1e-14)
    np.testing.assert_allclose(fixed @ fixed.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(fixed) == pytest.approx(1.0, abs=1e-14)
    q = dcm_to_quat(noisy, orthonormalize=True)
    np.testing.assert_allclose(quat_to_dcm(q), u, atol=1e-14)
    with pytest.raises(ValueError, match="singular"):
        validate_dcm(np.zeros((3, 3)), orthonormalize=True)


@pytest.mark.parametrize(
    ("c", "match"),
    [
        (np.eye(2), r"shape \(\.\.\., 3, 3\)"),
        (np.zeros((3, 4)), r"shape \(\.\.\., 3, 3\)"),
        (np.zeros(9), r"shape \(\.\.\., 3, 3\)"),
        (np.full((3, 3), np.nan), "finite"),
        (np.where(np.eye(3) == 1, np.inf, 0.0), "finite"),
    ],
)
def test_invalid_dcm_shape_or_values_are_refused(c, match):
    for func in (validate_dcm, dcm_to_quat, dcm_to_euler):
        with pytest.raises(ValueError, match=match):
            func(c)


@pytest.mark.parametrize("sequence", ["124", "xyz", "XYZ", "12", "1233", "", 123, "111"])
def test_invalid_unknown_sequence_lists_valid_ones(sequence):
    for call in (
        lambda: euler_to_dcm([0, 0, 0], sequence),
        lambda: dcm_to_euler(np.eye(3), sequence),
        lambda: euler_to_quat([0, 0, 0], sequence),
        lambda: quat_to_euler([0, 0, 0, 1], sequence),
    ):
        with pytest.raises(ValueError, match="unknown Euler sequence") as info:
            call()
        assert all(s in str(info.value) for s in EULER_SEQUENCES)


@pytest.mark.parametrize("angles", [[1.0, 2.0], np.zeros((4, 2)), 5.0, [np.nan, 0.0, 0.0]])
def test_invalid_euler_angles_are_refused(angles):
    with pytest.raises(ValueError, match="Euler angles must"):
        euler_to_dcm(angles)


@pytest.mark.parametrize("q_prev", [[0, 0, 1], [[0, 0, 0, 1]], [np.nan, 0, 0, 1]])
def test_invalid_q_prev_is_refused(q_prev):
    with pytest.raises(ValueError, match="q_prev"):
        dcm_to_quat(np.eye(3), q_prev=q_prev)


def test_invariant_no_warnings_at_gimbal_lock(recwarn):
    for sequence in EULER_SEQUENCES:
        lock = lock_values(sequence)[0]
        dcm_to_euler(euler_to_dcm([[10.0, lock, 20.0]] * 3, sequence), sequence)
    assert len(recwarn) == 0


def test_invariant_degrees_is_keyword_only_everywhere():
    # scipy's habit (Rotation.from_euler(seq, angles, degrees=...)): a bare True/False in
    # position 3 reads as anything; every public ``degrees`` parameter is keyword-only.
    funcs = [
        f
        for name, f in vars(conversions_module).items()
        if inspect.isfunction(f) and not name.startswith("_")
    ] + [Trajectory.euler]
    having = {f.__qualname__: inspect.signature(f).parameters.get("degrees") for f in funcs}
    having = {k: p for k, p in having.items() if p is not None}
    assert {"euler_to_dcm", "dcm_to_euler", "quat_to_euler", "unwrap_euler"} <= set(having)
    assert {k: p.kind for k, p in having.items() if p.kind is not p.KEYWORD_ONLY} == {}
    with pytest.raises(TypeError):
        conversions_module.euler_to_dcm([10.0, 20.0, 30.0], "123", False)  # type: ignore[misc]
