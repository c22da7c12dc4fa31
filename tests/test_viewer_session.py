"""viewer.session's pure parts: the settings a GUI change makes, and their refusals."""

from __future__ import annotations

import numpy as np
import pytest

from propagation.conversions import quat_to_dcm
from propagation.scenarios import load_scenario
from viewer.app import PortInUseError, check_port_free
from viewer.session import _tolerance, plot_data, prepare_display, scenario_with


@pytest.fixture(scope="module")
def seed():
    return load_scenario("seed_torque_free")


def test_invariant_rates_in_deg_s_become_rad_s(seed):
    s = scenario_with(seed, {"rates_deg_s": (1.0, 20.0, -2.0)})
    np.testing.assert_allclose(s.omega0_B, np.radians([1.0, 20.0, -2.0]))
    assert seed.omega0_B[1] == 0.35  # the base is not modified


def test_invariant_principal_moments_and_refusal(seed):
    s = scenario_with(
        seed,
        {"principal_moments": (100.0, 200.0, 250.0), "principal_axes_euler_deg": (0.0, 0.0, 0.0)},
    )
    np.testing.assert_allclose(s.inertia_B, np.diag([100.0, 200.0, 250.0]))
    with pytest.raises(ValueError, match=r"I1 \+ I2 >= I3"):
        scenario_with(seed, {"principal_moments": (100.0, 100.0, 500.0)})


def test_invariant_euler_attitude_is_body_attitude(seed):
    s = scenario_with(seed, {"euler_deg": (10.0, 20.0, 30.0), "euler_sequence": "123"})
    # CONVENTIONS.md: C = Rotation.from_euler("XYZ", angles).as_matrix().T
    from scipy.spatial.transform import Rotation

    expected = Rotation.from_euler("XYZ", [10.0, 20.0, 30.0], degrees=True).as_matrix().T
    np.testing.assert_allclose(quat_to_dcm(s.q0), expected, atol=1e-12)


def test_invariant_bad_values_refused(seed):
    with pytest.raises(ValueError, match="zero"):
        scenario_with(seed, {"q0": (0.0, 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="step"):
        scenario_with(seed, {"step": -1.0})
    with pytest.raises(ValueError, match="unknown setting"):
        scenario_with(seed, {"colour": 1})
    with pytest.raises(ValueError, match="rtol"):
        _tolerance("-1", "rtol")
    assert _tolerance("", "rtol") is None and _tolerance("1e-9", "rtol") == 1e-9


def test_invariant_torque_zero_is_torque_free(seed):
    assert scenario_with(seed, {"torque_B": (0.0, 0.0, 0.0)}).torque_B is None
    np.testing.assert_array_equal(
        scenario_with(seed, {"torque_B": (0.0, 0.5, 0.0)}).torque_B, [0.0, 0.5, 0.0]
    )


def test_invariant_prepared_display_geometry_on_surfaces(seed):
    p = prepare_display(seed.replace(duration=50.0, step=0.1))
    traj, g = p.trajectory, p.geometry
    # The drawn h_B path lies on both surfaces (scaled): |h| = |h0| and h^T I^-1 h = 2 T0.
    pts = g.path.reshape(-1, 3).astype(float) / (g.scale * 1.015)
    h0 = traj.h_norm[0]
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), h0, rtol=1e-5)
    inv = np.linalg.inv(traj.inertia_B)
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", pts, inv, pts), 2 * traj.T[0], rtol=1e-5)
    assert np.max(np.linalg.norm(g.sphere[0], axis=1)) <= 2.61
    x, ys = plot_data(traj)
    assert x.size <= 2000 and all(len(y) == x.size for v in ys.values() for y in v)


def test_invariant_busy_port_raises_port_in_use():
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        port = sock.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is already in use"):
            check_port_free("127.0.0.1", port)
    assert issubclass(PortInUseError, OSError)
