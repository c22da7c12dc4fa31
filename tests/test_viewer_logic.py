"""Headless pure pieces of the viewer: decimation, cursor, slerp, clock, worker, GUI refusals."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from propagation.dynamics import validate_inertia
from propagation.polhode import principal_frame
from viewer.inertia import inertia_from_principal, mesh_inertia, principal_from_inertia
from viewer.playback import PlaybackClock, sample_position, slerp
from viewer.plots import decimate_minmax, with_cursor
from viewer.worker import LatestOnlyRunner

# ---- decimation and cursor -------------------------------------------------------------------


def test_invariant_decimation_keeps_extremes_and_ends():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 1000.0, 20001)
    ys = [np.sin(37 * x) + 0.01 * rng.normal(size=x.size), np.cumsum(rng.normal(size=x.size))]
    ys[0][12345] = 9.0  # a single-sample spike must survive
    idx = decimate_minmax(x, ys, max_points=2000)
    assert idx.size <= 2000
    assert np.all(np.diff(idx) > 0)
    assert idx[0] == 0 and idx[-1] == x.size - 1
    for y in ys:
        assert y[idx].max() == y.max() and y[idx].min() == y.min()
    assert 12345 in idx


def test_invariant_decimation_short_series_untouched():
    x = np.arange(10.0)
    np.testing.assert_array_equal(decimate_minmax(x, [x**2], max_points=100), np.arange(10))


def test_invariant_cursor_inserts_vertical_line_without_changing_series():
    x = np.linspace(0.0, 10.0, 11)
    y = x**2
    xs, ys, cursor = with_cursor(x, [y], 3.5)
    assert np.all(np.diff(xs) >= 0.0)
    k = np.flatnonzero(xs == 3.5)
    assert k.size == 3
    # The series at the inserted samples is its linear interpolant: the drawn line is unchanged.
    np.testing.assert_allclose(ys[k], np.interp(3.5, x, y))
    np.testing.assert_allclose(np.interp(x, xs, ys), y)
    assert cursor[k[1]] == 1.0 and np.count_nonzero(cursor) == 1
    assert len(xs) == len(ys) == len(cursor) == 14


# ---- slerp and the playback clock -------------------------------------------------------------


def test_cross_slerp_matches_scipy():
    key = Rotation.random(2, random_state=5)
    q0, q1 = key.as_quat()
    oracle = Slerp([0.0, 1.0], key)
    for s in (0.0, 0.1, 0.5, 0.77, 1.0):
        ours = Rotation.from_quat(slerp(q0, q1, s))
        assert (ours * oracle([s])[0].inv()).magnitude() < 1e-9


def test_invariant_slerp_short_arc_and_unit_norm():
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    q1 = -Rotation.from_rotvec([0.0, 0.0, 0.2]).as_quat()  # same attitude family, other cover
    mid = slerp(q0, q1, 0.5)
    assert abs(np.linalg.norm(mid) - 1.0) < 1e-12
    assert abs(Rotation.from_quat(mid).magnitude() - 0.1) < 1e-12


def test_invariant_sample_position():
    t = np.array([0.0, 1.0, 3.0])
    assert sample_position(t, -1.0) == (0, 0.0)
    assert sample_position(t, 2.0) == (1, 0.5)
    assert sample_position(t, 5.0) == (1, 1.0)


def test_invariant_clock_real_time_times_speed_and_loop():
    c = PlaybackClock(t_start=0.0, t_end=10.0, t=0.0, speed=4.0, loop=True)
    assert c.advance(0.5) == pytest.approx(2.0)
    assert c.advance(2.5) == pytest.approx(2.0)  # 12 s wraps to 2 s
    c.loop = False
    c.advance(10.0)
    assert c.t == 10.0 and not c.playing
    c.seek(-3.0)
    assert c.t == 0.0


# ---- latest-only worker --------------------------------------------------------------------


def test_invariant_worker_drops_stale_results():
    started = threading.Event()
    release = threading.Event()
    seen: list[tuple[int, int]] = []
    done = threading.Event()

    def compute(x: int) -> int:
        if x == 1:
            started.set()
            release.wait(5.0)
        return x * 10

    def on_result(outcome) -> None:
        seen.append((outcome.seq, outcome.result))
        if outcome.settings == 4:
            done.set()

    runner = LatestOnlyRunner(compute, on_result)
    runner.submit(1)
    assert started.wait(5.0)
    for x in (2, 3, 4):  # arrive while 1 computes: 2 and 3 are never computed
        runner.submit(x)
    release.set()
    assert done.wait(5.0)
    assert runner.wait_idle(5.0)
    assert seen == [(4, 40)]  # 1 finished after newer requests: dropped, not shown
    assert runner.dropped == 1 and runner.computed == 1


def test_invariant_worker_reports_errors_of_newest():
    out = []

    def compute(x: int) -> int:
        raise ValueError(f"bad {x}")

    runner = LatestOnlyRunner(compute, out.append)
    runner.submit(7)
    assert runner.wait_idle(5.0)
    assert len(out) == 1 and isinstance(out[0].error, ValueError) and out[0].result is None


def test_invariant_worker_never_blocks_submit():
    # No timing assertion: all 100 submits return while the first compute is still held at a
    # closed gate (a blocking submit could not get past the first one without the gate).
    gate = threading.Event()
    starts: list[int] = []

    def compute(x: int) -> int:
        starts.append(x)
        gate.wait(30.0)
        return x

    runner = LatestOnlyRunner(compute, lambda o: None)
    for x in range(100):
        runner.submit(x)
    assert not gate.is_set() and runner.latest_seq == 100
    assert len(starts) <= 1  # the other requests wait as one pending (newest) request
    gate.set()
    assert runner.wait_idle(10.0)
    assert starts[-1] == 99 and len(starts) <= 2  # the newest is computed, the rest dropped


# ---- inertia as the GUI edits it -----------------------------------------------------------


@pytest.mark.parametrize(
    ("moments", "match"),
    [
        ((0.0, 200.0, 250.0), r"I1 \[kg m\^2\] must be > 0"),
        ((100.0, -5.0, 250.0), r"I2 \[kg m\^2\] must be > 0"),
        ((100.0, 100.0, 500.0), r"I1 \+ I2 >= I3"),
        ((600.0, 100.0, 200.0), r"I2 \+ I3 >= I1"),
        ((100.0, np.nan, 150.0), "finite"),
    ],
)
def test_invariant_unphysical_inertia_refused_with_field_name(moments, match):
    with pytest.raises(ValueError, match=match):
        inertia_from_principal(moments, (0.0, 0.0, 0.0))


def test_invariant_inertia_round_trip_and_eigen():
    J = np.array([[1200.0, -25.0, -40.0], [-25.0, 1500.0, 30.0], [-40.0, 30.0, 900.0]])
    moments, angles = principal_from_inertia(J)
    np.testing.assert_allclose(inertia_from_principal(moments, angles), J, atol=1e-9)
    np.testing.assert_allclose(np.sort(moments), principal_frame(J)[0], rtol=1e-12)
    # Small products: moments stay in body order (I1 ~ J11 ...) with small angles.
    assert np.all(np.abs(moments - np.diag(J)) < 10.0) and np.all(np.abs(angles) < 10.0)


def test_cross_scipy_gui_principal_axes_angles_are_dcm_PB():
    # The GUI's axes angles [deg] are "123" angles of C_PB (body -> principal components), the
    # same convention as a scenario file's body.principal_axes_euler_deg (scipy oracle:
    # C = Rotation.from_euler("XYZ", angles).as_matrix().T, CONVENTIONS.md).
    moments, angles = np.array([100.0, 150.0, 200.0]), np.array([10.0, -25.0, 40.0])
    dcm_pb = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix().T
    expected = dcm_pb.T @ np.diag(moments) @ dcm_pb
    got = inertia_from_principal(moments, angles)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    for k in range(3):  # principal axis k in body components is row k of C_PB
        np.testing.assert_allclose(got @ dcm_pb[k], moments[k] * dcm_pb[k], rtol=0, atol=1e-11)
    back_moments, back_angles = principal_from_inertia(got)
    np.testing.assert_allclose(back_moments, moments, rtol=1e-13)
    np.testing.assert_allclose(back_angles, angles, rtol=0, atol=1e-9)


def test_invariant_diagonal_inertia_keeps_order():
    moments, angles = principal_from_inertia(np.diag([300.0, 100.0, 250.0]))
    np.testing.assert_array_equal(moments, [300.0, 100.0, 250.0])
    np.testing.assert_array_equal(angles, [0.0, 0.0, 0.0])


def test_published_box_mesh_inertia():
    # Textbook solid box a x b x c of mass m: Ixx = m (b^2 + c^2) / 12, etc.
    import trimesh

    a, b, c, m = 1.2, 1.0, 1.4, 600.0
    box = trimesh.creation.box(extents=(a, b, c))
    J, mass = mesh_inertia(box, mass=m)
    np.testing.assert_allclose(
        np.diag(J), [m * (b**2 + c**2) / 12, m * (a**2 + c**2) / 12, m * (a**2 + b**2) / 12]
    )
    assert mass == pytest.approx(m)
    validate_inertia(J)
    with pytest.raises(ValueError, match=r"Mesh mass \[kg\] must be > 0"):
        mesh_inertia(box, mass=0.0)
