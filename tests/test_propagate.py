"""The keyword propagator's contract: time grids, initial attitudes, validation, dispatch."""

from __future__ import annotations

import attitude_lab.propagation as propagation
import attitude_lab.propagation.dispatch as prop
import numpy as np
import pytest
from attitude_lab.propagation.dispatch import initial_quaternion
from attitude_lab.propagation.methods.base import Method, MethodNotApplicable, time_grid
from oracles import SEED_Q0
from scipy.spatial.transform import Rotation

C_SENSOR_TO_BODY = [[0, 0, -1], [0, -1, 0], [-1, 0, 0]]


def test_invariant_time_grid_endpoints():
    t = time_grid(duration=1000.0, step=0.1)
    assert t.shape == (10001,) and t[0] == 0.0 and t[-1] == 1000.0
    np.testing.assert_allclose(np.diff(t), 0.1, rtol=1e-9)
    t2 = time_grid(duration=1.05, step=0.5)
    np.testing.assert_allclose(t2, [0.0, 0.5, 1.0, 1.05])


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"duration": 0.0, "step": 0.1}, "duration must be a positive"),
        ({"duration": np.inf, "step": 0.1}, "duration must be a positive"),
        ({"duration": 10.0, "step": -1.0}, "step must be a positive"),
        ({"duration": 1.0, "step": 2.0}, "must not exceed duration"),
        ({"duration": 1e9, "step": 1e-3}, "at most"),
        ({"t": [0.0, 1.0, 1.0]}, "strictly increasing"),
        ({"t": [0.0]}, "at least two"),
        ({"duration": 1.0}, "both duration and step"),
    ],
)
def test_invalid_time_grid_messages(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        time_grid(**kwargs)


def test_cross_scipy_initial_attitude_forms_agree():
    q = np.array(SEED_Q0) / np.linalg.norm(SEED_Q0)
    dcm = Rotation.from_quat(q).as_matrix().T  # docs/conventions.md: C = R(q)^T
    euler = Rotation.from_quat(q).as_euler("XYZ", degrees=True)  # Vincenzi's "123"
    for kwargs in ({"q0": q}, {"dcm0": dcm}, {"euler0": euler, "euler_sequence": "123"}):
        got = initial_quaternion(**kwargs)
        assert abs(abs(got @ q) - 1.0) < 1e-12, kwargs


def test_cross_sensor_frame_initial_attitude_is_dcm_product():
    q_s = Rotation.random(random_state=3).as_quat()
    got = initial_quaternion(q0=q_s, sensor_to_body=C_SENSOR_TO_BODY)
    expected_dcm = np.array(C_SENSOR_TO_BODY) @ Rotation.from_quat(q_s).as_matrix().T
    np.testing.assert_allclose(Rotation.from_quat(got).as_matrix().T, expected_dcm, atol=1e-12)


def test_invalid_initial_attitude_messages():
    with pytest.raises(ValueError, match="not several"):
        initial_quaternion(q0=[0, 0, 0, 1], euler0=[0, 0, 0])
    with pytest.raises(ValueError, match="zero norm"):
        initial_quaternion(q0=[0, 0, 0, 0])


def _fake_method(problem, *, scale=1.0):
    n = problem.t.shape[0]
    q = np.tile(problem.q0 * scale, (n, 1))
    q[1::2] *= -1.0  # the dispatcher must restore sign continuity
    return prop.MethodResult(q=q, omega_B=np.tile(problem.omega0_B, (n, 1)), n_steps=n)


def test_invariant_dispatcher_normalises_and_reports(monkeypatch):
    fake = Method(name="rk45", run=_fake_method, cost=prop.METHODS["rk45"].cost, summary="fake")
    monkeypatch.setattr(prop, "get_method", lambda method: fake)
    traj = prop.propagate(
        inertia_B=[1.0, 2.0, 2.5],
        omega0_B=[0.0, 0.0, 1.0],
        q0=[0, 0, 0, 1],
        duration=1.0,
        step=0.25,
        options={"scale": 1.001},
    )
    np.testing.assert_allclose(np.linalg.norm(traj.q, axis=1), 1.0)
    assert np.all(np.sum(traj.q[1:] * traj.q[:-1], axis=1) > 0)
    assert traj.diagnostics["max_quat_norm_error"] == pytest.approx(0.001)
    assert traj.diagnostics["n_steps"] == 5
    assert traj.diagnostics["percent_variation_T"] == 0.0
    with pytest.raises(ValueError, match="does not accept that option"):
        prop.propagate(
            inertia_B=[1.0, 2.0, 2.5],
            omega0_B=[0, 0, 1],
            duration=1.0,
            step=0.5,
            options={"bogus": 1},
        )


def test_invalid_method_and_tolerances():
    common = {"inertia_B": [1.0, 2.0, 2.5], "omega0_B": [0, 0, 1], "duration": 1.0, "step": 0.5}
    with pytest.raises(ValueError, match="unknown method 'rk99'"):
        prop.propagate(method="rk99", **common)
    with pytest.raises(ValueError, match="rtol must be a positive"):
        prop.propagate(rtol=-1.0, **common)
    with pytest.raises(ValueError, match="omega0_B must have 3"):
        prop.propagate(**{**common, "omega0_B": [1, 2]})
    with pytest.raises(ValueError, match="triangle inequality"):
        prop.propagate(**{**common, "inertia_B": [1.0, 1.0, 5.0]})
    assert issubclass(MethodNotApplicable, ValueError)


def test_invariant_propagate_is_the_function_and_the_module_is_dispatch():
    # scipy's habit: the package attribute is the function; the module has its own name.
    assert propagation.propagate is prop.propagate and callable(propagation.propagate)
    assert prop.__name__ == "attitude_lab.propagation.dispatch"
    assert set(propagation.METHODS) == set(prop.METHODS)
    assert all(m.name == name for name, m in propagation.METHODS.items())
