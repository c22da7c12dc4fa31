"""Headless pure pieces of the viewer: decimation, cursor, slerp, clock, worker, GUI refusals."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from attitude_lab.propagation.analysis.polhode import principal_frame
from attitude_lab.propagation.core.dynamics import validate_inertia
from attitude_lab.viewer.compute.inertia import (
    inertia_from_principal,
    mesh_inertia,
    principal_from_inertia,
)
from attitude_lab.viewer.compute.playback import PlaybackClock, sample_position, slerp
from attitude_lab.viewer.compute.plots import decimate_minmax, with_cursor
from attitude_lab.viewer.compute.worker import LatestOnlyRunner
from oracles import SEED_INERTIA
from scipy.spatial.transform import Rotation, Slerp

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


@pytest.mark.parametrize("n", [10_001, 4_099, 2_001])
def test_invariant_decimation_ignores_nan_and_keeps_every_buckets_extremes(n):
    # Oracle: a plain loop over buckets of consecutive samples, each at most ceil(n / buckets)
    # long: every bucket's nan-ignoring argmin and argmax of every series is kept.
    rng = np.random.default_rng(7)
    x = np.linspace(0.0, 1.0, n)
    ys = [rng.standard_normal(n).cumsum() for _ in range(4)]
    ys[1][[5, n // 2]] = np.nan
    idx = decimate_minmax(x, ys, max_points=2000)
    assert idx.size <= 2000 and np.all(np.diff(idx) > 0)
    assert idx[0] == 0 and idx[-1] == n - 1
    kept = set(idx.tolist())
    for y in ys:
        assert np.nanargmin(y) in kept and np.nanargmax(y) in kept
        assert not np.isnan(y[idx]).all()
    size = -(-n // (2000 // 10))
    for start in range(0, n, size):
        for y in ys:
            seg = y[start : start + size]
            assert start + int(np.nanargmin(seg)) in kept
            assert start + int(np.nanargmax(seg)) in kept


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
    J = SEED_INERTIA
    moments, angles = principal_from_inertia(J)
    np.testing.assert_allclose(inertia_from_principal(moments, angles), J, atol=1e-9)
    np.testing.assert_allclose(np.sort(moments), principal_frame(J)[0], rtol=1e-12)
    # Small products: moments stay in body order (I1 ~ J11 ...) with small angles.
    assert np.all(np.abs(moments - np.diag(J)) < 10.0) and np.all(np.abs(angles) < 10.0)


def test_cross_scipy_gui_principal_axes_angles_are_dcm_PB():
    # The GUI's axes angles [deg] are "123" angles of C_PB (body -> principal components), the
    # same convention as a scenario file's body.principal_axes_euler_deg (scipy oracle:
    # C = Rotation.from_euler("XYZ", angles).as_matrix().T, docs/conventions.md).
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


@pytest.mark.parametrize("mass", [1e308, 1e200, 5e-324])
def test_invariant_mesh_mass_out_of_range_names_the_mass(mass):
    # issue 19: 1e308 kg failed as "mesh inertia must be finite" (the user typed a mass), and
    # 5e-324 as "mesh inertia is zero". Oracle: the box's largest moment m (a^2 + b^2) / 12 is
    # linear in m, so the range is 1e-150 .. 1e150 kg m^2 divided by it at m = 1.
    import trimesh

    a, b, c = 1.2, 1.0, 1.4
    box = trimesh.creation.box(extents=(a, b, c))
    per_kg = max(b**2 + c**2, a**2 + c**2, a**2 + b**2) / 12
    with pytest.raises(ValueError) as err:
        mesh_inertia(box, mass=mass)
    msg = str(err.value)
    assert msg.startswith("Mesh mass [kg] must be in [")
    low, high = (float(x) for x in msg.split("[", 2)[2].split("]")[0].split(", "))
    assert low == pytest.approx(1e-150 / per_kg, rel=1e-2)
    assert high == pytest.approx(1e150 / per_kg, rel=1e-2)
    assert msg.endswith(f"got {mass:g}")


# ---- display: ticks, limits, speed, framing, momentum geometry (issue 7 sections 3-4) -------


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(-20000.0, -2500.0), (-3e-10, 2e-10), (0.999, 1.0), (-1.0, 1.0), (1e6, 3e7), (5.0, 5.0)],
)
def test_invariant_axis_ticks_cover_the_data_with_distinct_labels(lo, hi):
    from attitude_lab.viewer.compute.plots import axis_ticks

    (r0, r1), ticks, labels = axis_ticks(lo, hi)
    assert r0 <= lo and r1 >= hi
    assert len(ticks) == len(labels) >= 3
    values = [float(x) for x in labels]  # every label parses: signs and digits kept
    assert len(set(labels)) == len(labels)
    assert "-0" not in labels
    # Each label reads as its tick to within half a tick step.
    step = ticks[1] - ticks[0]
    assert np.allclose(values, ticks, atol=0.5 * step, rtol=0)


def test_invariant_log_ticks_are_powers_of_ten_spanning_the_data():
    from attitude_lab.viewer.compute.plots import log_magnitude, log_ticks

    y = np.array([0.0, -3e-13, 2e-10, 5e-16])
    m = log_magnitude(y)
    (r0, r1), ticks, labels = log_ticks(m.min(), m.max())
    assert r0 <= m.min() and r1 >= m.max()
    assert [float(x) for x in labels] == [10.0**k for k in ticks]


def test_invariant_legend_values_keep_small_and_large_magnitudes():
    from attitude_lab.viewer.compute.plots import format_value, legend_label

    assert float(format_value(-1.234e-10)) == pytest.approx(-1.234e-10, rel=1e-3)
    assert float(format_value(-17500.0)) == -17500.0
    assert legend_label("ωx", 12.3456) == "ωx = 12.35"


def test_invariant_nice_ceil_gives_round_limits():
    from attitude_lab.viewer.compute.settings import nice_ceil

    assert nice_ceil(40.107046) == 50.0
    assert nice_ceil(229.183118) == 250.0
    assert nice_ceil(30.0) == 50.0
    for v in (0.013, 7.7, 123.0, 9999.0):
        out = nice_ceil(v)
        assert out >= v
        mant = out / 10 ** np.floor(np.log10(out))
        assert any(np.isclose(mant, m) for m in (1.0, 2.0, 2.5, 5.0))


def test_invariant_default_speed_turns_at_most_ten_degrees_per_frame():
    from attitude_lab.viewer.compute.display import (
        MAX_DEG_PER_FRAME,
        default_speed,
        degrees_per_frame,
    )

    for omega in (0.0, 20.0, 132.3, 7209.3, 1e6):
        speed = default_speed(omega)
        assert 0 < speed <= 1.0
        assert degrees_per_frame(speed, omega) <= MAX_DEG_PER_FRAME
    # The old default, 5x on the dzhanibekov preset (132 deg/s) at 40 Hz, aliases.
    assert degrees_per_frame(5.0, 132.3) > MAX_DEG_PER_FRAME


@pytest.mark.parametrize("text", ["1e-3", " -2.5E+4 ", "12.5", "−3"])
def test_invariant_gui_numbers_parse_scientific_notation(text):
    from attitude_lab.viewer.compute.settings import parse_number

    assert parse_number(text, "Mz [N m]") == float(text.strip().replace("−", "-"))


@pytest.mark.parametrize("text", ["abc", "", "1e", "nan", "inf"])
def test_invariant_gui_number_refusal_names_the_field(text):
    from attitude_lab.viewer.compute.settings import parse_number

    with pytest.raises(ValueError, match=r"Duration \[s\]"):
        parse_number(text, "Duration [s]")


def _project(points, framing, aspect, fov_deg=75.0):
    from attitude_lab.viewer.scene.views import camera_basis

    to_camera, right, up = camera_basis()
    tan_half = np.tan(np.radians(fov_deg) / 2)
    rel = np.atleast_2d(points) - framing.look_at
    dist = np.linalg.norm(framing.position - framing.look_at)
    depth = dist - rel @ to_camera
    return (rel @ right) / (depth * tan_half * aspect), (rel @ up) / (depth * tan_half)


def test_invariant_default_camera_keeps_x_n_off_z_n():
    from attitude_lab.viewer.scene.views import camera_basis

    _, right, up = camera_basis()
    proj = {k: np.array([e @ right, e @ up]) for k, e in zip("xyz", np.eye(3), strict=True)}
    for k, v in proj.items():
        assert np.linalg.norm(v) > 0.3, (k, v)  # every axis visibly long
    cos = proj["x"] @ proj["z"] / (np.linalg.norm(proj["x"]) * np.linalg.norm(proj["z"]))
    assert np.degrees(np.arccos(cos)) > 90.0  # x_N points away from z_N on screen


@pytest.mark.parametrize("aspect", [1276 / 1000, 956 / 720, 700 / 768, 16 / 9])
@pytest.mark.parametrize("view", ["both", "spacecraft", "momentum"])
def test_invariant_framing_fits_and_fills_and_captions_sit_above(view, aspect):
    from attitude_lab.viewer.scene.views import MIN_FILL_HEIGHT, _object_points, frame_view

    f = frame_view(view, aspect=aspect)
    assert f.fill_height >= MIN_FILL_HEIGHT - 1e-9 or view != "both"
    assert f.fill_height >= 0.6
    objects = []
    if view in ("both", "spacecraft"):
        objects.append((f.sc_center, _object_points("spacecraft", "inertial"), f.sc_caption))
    if view in ("both", "momentum"):
        objects.append((f.mom_center, _object_points("momentum", "inertial"), f.mom_caption))
    for centre, pts, caption in objects:
        x, y = _project(pts + centre, f, aspect)
        assert np.all(np.abs(x) <= 1.0) and np.all(np.abs(y) <= 1.0)  # nothing cut off
        _, cy = _project(caption, f, aspect)
        assert cy[0] > y.max()  # the caption is above every point of its object
        assert cy[0] < 1.0


def _traj(moments, rates_deg, *, torque=None, duration=60.0):
    import attitude_lab.propagation as pr

    return pr.propagate(
        inertia_B=np.diag(moments),
        omega0_B=np.radians(rates_deg),
        q0=[0.0, 0.0, 0.0, 1.0],
        duration=duration,
        step=0.1,
        torque_B=torque,
    )


def test_invariant_inner_surface_is_drawn_first():
    from attitude_lab.viewer.compute.geometry import prepare_geometry

    # Minor-axis spin: |h|^2 = (I1 w)^2 < 2 T I_i, the sphere inside the ellipsoid.
    minor = prepare_geometry(_traj((800.0, 1500.0, 2000.0), (20.0, 2.0, 2.0)))
    major = prepare_geometry(_traj((800.0, 1500.0, 2000.0), (2.0, 2.0, 20.0)))
    assert minor.sphere_first and not major.sphere_first


def test_invariant_marker_is_small_against_a_small_loop_and_the_spiral_fits():
    from attitude_lab.viewer.compute.geometry import MOMENTUM_RADIUS, PATH_LIFT, prepare_geometry

    small = prepare_geometry(_traj((800.0, 1500.0, 2000.0), (0.2, 0.2, 20.0)))
    extent = float(np.max(np.ptp(small.path.reshape(-1, 3), axis=0)))
    assert small.marker_radius <= max(0.2 * extent, 0.02)
    spiral = prepare_geometry(
        _traj((1200.0, 1500.0, 900.0), (1.0, 20.0, -1.0), torque=[0.0, 0.5, 0.05], duration=1000)
    )
    radius = np.linalg.norm(spiral.path.reshape(-1, 3), axis=1).max()
    assert radius <= MOMENTUM_RADIUS * PATH_LIFT * (1 + 1e-6)
