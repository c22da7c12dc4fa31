"""viewer.compute.frames: our q = [x, y, z, w] against viser's wxyz, with independent oracles."""

from __future__ import annotations

import numpy as np
import pytest
import viser.transforms as vtf
from attitude_lab.propagation.core.quaternion import quat_rotate
from attitude_lab.viewer.compute.frames import quat_xyzw_to_wxyz
from scipy.spatial.transform import Rotation


def test_cross_wxyz_matches_scipy_rotation_matrix():
    # Oracle: scipy's from_quat (scalar last) is R(q); viser's SO3(wxyz) is its own definition.
    q = Rotation.random(200, random_state=7).as_quat()
    wxyz = quat_xyzw_to_wxyz(q)
    for qi, wi in zip(q, wxyz, strict=True):
        expected = Rotation.from_quat(qi).as_matrix()
        np.testing.assert_allclose(vtf.SO3(wi).as_matrix(), expected, atol=1e-12)


def test_invariant_viser_pose_maps_body_to_world_like_quat_rotate():
    # A node posed with wxyz maps local (body) points to parent (inertial): v_N = R(q) v_B.
    rng = np.random.default_rng(3)
    q = Rotation.random(50, random_state=11).as_quat()
    v_B = rng.normal(size=(50, 3))
    for qi, vi in zip(q, v_B, strict=True):
        world = vtf.SO3(quat_xyzw_to_wxyz(qi)) @ vi
        np.testing.assert_allclose(world, quat_rotate(qi, vi), atol=1e-12)


def test_published_identity_and_quarter_turn():
    np.testing.assert_array_equal(quat_xyzw_to_wxyz([0.0, 0.0, 0.0, 1.0]), [1.0, 0.0, 0.0, 0.0])
    # 90 deg about z (textbook): q = [0, 0, sin 45, cos 45]; x_B maps to y_N.
    s = np.sqrt(0.5)
    m = vtf.SO3(quat_xyzw_to_wxyz([0.0, 0.0, s, s])).as_matrix()
    np.testing.assert_allclose(m @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_invariant_batch_shape_and_bad_input():
    q = np.zeros((2, 5, 4))
    q[..., 3] = 1.0
    assert quat_xyzw_to_wxyz(q).shape == (2, 5, 4)
    with pytest.raises(ValueError, match="shape"):
        quat_xyzw_to_wxyz([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        quat_xyzw_to_wxyz([np.nan, 0.0, 0.0, 1.0])
