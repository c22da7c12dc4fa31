"""viewer.panels.results_map: a sweep's results file parsed from its bytes, its map, a row reopened.

Oracles: the sweep's own run (``sweeps.spec.apply_parameters`` on the sweep's base, what
``sweeps.runner.run_batch`` propagated) against the scenario reopened from the row's TOML,
both propagated (cross-implementation: two ways to the same run); invariants of the map (one
disc per successful run, on the map plane, inside its square; grey for no value); bad uploads
refused with a message naming the rule or the missing column.
"""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.sweeps.runner import SCENARIO_COLUMN, output_schema, run_batch
from attitude_lab.sweeps.spec import apply_parameters, build_plan, load_sweep_text
from attitude_lab.viewer.panels import results_map as rm
from attitude_lab.viewer.panels.results_map import (
    MAP_CENTER,
    MAP_SIZE,
    map_points,
    parse_results,
    scenario_of_row,
)
from attitude_lab.viewer.scene.views import SpacecraftModel, camera_basis
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown

TINY = """
name = "tiny"
base = "dzhanibekov"
[sweep]
batch_size = 6
metrics = ["flip_period_predicted_s", "nutation_max_deg", "T_rel_error"]
[vary.rate_y]
linspace = [1.5, 2.5, 3]
[vary.I2]
values = [%s]
[vary.duration]
values = [20.0]
"""


def _results(i2_values: str = "2.0, 2.4") -> tuple[object, bytes]:
    """The tiny sweep's plan and its one partition, written by the sweep's own task."""
    plan = build_plan(load_sweep_text(TINY % i2_values))
    assert plan.n_batches == 1
    cols = run_batch(plan.spec.base, plan.batch(0), plan.spec.metrics, 0)
    schema = output_schema(plan)
    table = pa.Table.from_pydict({f.name: cols[f.name] for f in schema}, schema=schema)
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return plan, buf.getvalue()


@pytest.fixture(scope="module")
def tiny():
    return _results()


def test_cross_row_reopens_the_run_the_sweep_ran(tiny):
    plan, data = tiny
    table = parse_results(data, source="tiny.parquet")
    assert table.n_rows == plan.n_runs == 6
    assert set(table.parameters) == {"rate_y", "I2", "duration"}
    assert "flip_period_predicted_s" in table.metrics
    for row in range(table.n_rows):
        i = table.run[row]
        swept = apply_parameters(plan.spec.base, plan.run_params(i))
        reopened = scenario_of_row(table, row)
        assert reopened == swept
        a, b = propagate_scenario(swept), propagate_scenario(reopened)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.omega_B, b.omega_B)


def test_invariant_map_points_lie_on_the_map_square(tiny):
    _plan, data = tiny
    table = parse_results(data)
    pts = map_points(table, "rate_y", "I2", "nutation_max_deg")
    assert len(pts.rows) == 6 and pts.skipped == 0
    normal, right, up = rm.map_basis()
    rel = pts.positions - MAP_CENTER
    np.testing.assert_allclose(rel @ normal, 0.0, atol=1e-9)  # on the plane
    u, v = rel @ right, rel @ up
    assert np.all(np.abs(u) <= MAP_SIZE / 2 + 1e-9) and np.all(np.abs(v) <= MAP_SIZE / 2 + 1e-9)
    # x is rate_y: the smallest rate on the left edge, the largest on the right.
    xs = table.numeric["rate_y"][pts.rows]
    np.testing.assert_allclose(u[xs == xs.min()], -MAP_SIZE / 2)
    np.testing.assert_allclose(u[xs == xs.max()], MAP_SIZE / 2)
    assert pts.x_range == (1.5, 2.5)


def test_invariant_failed_runs_are_not_drawn_and_no_value_is_grey():
    table = rm.ResultsTable(
        numeric={"a": np.array([0.0, 1.0, 2.0, np.nan]), "m": np.array([1.0, np.inf, 3.0, 1.0])},
        parameters=("a",),
        metrics=("m",),
        status=("ok", "ok", "error: bad", "ok"),
        run=(0, 1, 2, 3),
        scenarios=None,
        source="t",
    )
    pts = map_points(table, "a", "a", "m")
    assert list(pts.rows) == [0, 1] and pts.skipped == 2  # an error, a NaN x
    assert tuple(pts.colors[1]) == rm._GREY  # no flip period (inf)
    with pytest.raises(ValueError, match="map colour: 'zz' is not a numeric column"):
        map_points(table, "a", "a", "zz")


def _parquet(columns: dict) -> bytes:
    buf = io.BytesIO()
    pq.write_table(pa.table(columns), buf)
    return buf.getvalue()


def test_invariant_bad_uploads_get_clear_messages(tiny):
    with pytest.raises(ValueError, match=r"^not a Parquet file \("):
        parse_results(b"name = 'not parquet'\n")
    with pytest.raises(ValueError, match=r"no column 'status' \(columns: run, x\)"):
        parse_results(_parquet({"run": [0, 1], "x": [1.0, 2.0]}))
    with pytest.raises(ValueError, match="no numeric column"):
        parse_results(_parquet({"run": [0], "status": ["ok"]}))
    with pytest.raises(ValueError, match="column 'run' must hold integers"):
        parse_results(_parquet({"run": ["a"], "status": ["ok"], "x": [1.0]}))
    _plan, data = tiny
    with pytest.raises(ValueError, match=r"the file is \d+ bytes; at most 100 bytes"):
        parse_results(data, max_bytes=100)
    with pytest.raises(ValueError, match="the file has 6 rows; the map shows at most 5 runs"):
        parse_results(data, max_rows=5)


def test_invariant_old_results_draw_but_refuse_to_open(tiny):
    _plan, data = tiny
    old = pq.read_table(pa.BufferReader(data)).drop_columns([SCENARIO_COLUMN])
    buf = io.BytesIO()
    pq.write_table(old, buf)
    table = parse_results(buf.getvalue(), source="old.parquet")
    assert table.scenarios is None
    assert len(map_points(table, "rate_y", "I2", "T_rel_error").rows) == 6
    with pytest.raises(ValueError, match="old.parquet has no 'scenario_toml' column"):
        scenario_of_row(table, 0)


def _upload(name: str, content: bytes) -> SimpleNamespace:
    return SimpleNamespace(
        client=object(), target=SimpleNamespace(value=SimpleNamespace(name=name, content=content))
    )


def test_cross_session_click_opens_the_run(tiny):
    plan, data = tiny
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    client = FakeClient()
    s = Session(client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"))
    try:
        wait_shown(s)
        upload = client.gui.by_label[rm.RESULTS_LABELS["upload"]]
        for cb in upload.callbacks:
            cb(_upload("tiny.parquet", data))
        s.tick(0.0)  # the loop draws the map
        pts = s.results_map.points
        assert pts is not None and len(pts.rows) == 6
        # A forged index and a click before any map: ignored.
        s.results_map._on_click(SimpleNamespace(instance_index=99))
        s.results_map._on_click(SimpleNamespace(instance_index=None))
        k = 4
        row = int(pts.rows[k])
        s.results_map._on_click(SimpleNamespace(instance_index=k))
        wait_shown(s)
        expected = apply_parameters(plan.spec.base, plan.run_params(s.results_map.table.run[row]))
        assert s.scenario == expected
        # The controls show the run: its y rate [deg/s] in the rate slider.
        wy = client.gui.by_label["ωy [deg/s]"].value
        assert wy == pytest.approx(np.degrees(expected.omega0_B[1]), abs=0.01)
        assert s.results_map.handles["show"].value is False
    finally:
        s.close()


def test_invariant_bad_upload_is_refused_in_the_session():
    client = FakeClient()
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    s = Session(client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"))
    try:
        wait_shown(s)
        upload = client.gui.by_label[rm.RESULTS_LABELS["upload"]]
        for cb in upload.callbacks:
            cb(_upload("runs.parquet", _parquet({"run": [0], "x": [1.0]})))
        assert "cannot load runs.parquet: no column 'status'" in s.status_text
        assert s.results_map.table is None
    finally:
        s.close()


def _in_frame(point, pos, look, aspect: float, fov_deg: float = 75.0) -> bool:
    fwd = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = point - pos
    z = float(d @ fwd)
    tan = np.tan(np.radians(fov_deg) / 2.0)
    return z > 0 and abs(d @ right) <= z * tan * aspect and abs(d @ up) <= z * tan


def test_invariant_map_and_views_never_share_a_frame():
    """The map is outside the views' frame, and the views outside the map's."""
    from attitude_lab.viewer.scene.views import frame_view

    for aspect in (0.6, 16 / 9, 3.0, 8.0):
        views = frame_view("both", aspect=aspect)
        assert not _in_frame(MAP_CENTER, views.position, views.look_at, aspect)
        pos, look = rm.map_camera(aspect=aspect)
        for center in (views.sc_center, views.mom_center, views.look_at):
            assert not _in_frame(center, pos, look, aspect)
        assert _in_frame(MAP_CENTER, pos, look, aspect)
    # The map faces its camera square on: its normal is the camera's backward direction.
    pos, look = rm.map_camera(aspect=16 / 9)
    normal = rm.map_basis()[0]
    back = (pos - look) / np.linalg.norm(pos - look)
    np.testing.assert_allclose(back, normal, atol=1e-12)
    assert camera_basis()[0] @ normal == pytest.approx(1.0)


def test_invariant_camera_stays_on_the_map_when_the_canvas_aspect_changes(tiny):
    """While the map is shown, a new canvas aspect (a resized window, or viser's adaptive
    pixel ratio shrinking the drawing buffer: 956 x 720 px at 0.875 is 836 x 630) frames the
    map again for it, never the views; choosing a view puts the map away."""
    from attitude_lab.viewer.scene.views import frame_view

    _plan, data = tiny
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    client = FakeClient()
    fov = np.radians(75.0)
    client.camera = SimpleNamespace(fov=fov, aspect=956 / 720, position=None, look_at=None)
    s = Session(client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"))
    try:
        wait_shown(s)
        upload = client.gui.by_label[rm.RESULTS_LABELS["upload"]]
        for cb in upload.callbacks:
            cb(_upload("tiny.parquet", data))
        s.tick(0.0)  # draws the map and turns the camera to it
        pos, look = rm.map_camera(aspect=956 / 720)
        np.testing.assert_allclose(client.camera.position, pos, atol=1e-9)
        for aspect in (836 / 630, 0.8, 2.5):
            client.camera.aspect = aspect  # the browser reports a new canvas
            s.tick(0.0)
            pos, look = rm.map_camera(aspect=aspect)
            np.testing.assert_allclose(client.camera.position, pos, atol=1e-9)
            np.testing.assert_allclose(client.camera.look_at, look, atol=1e-9)
            assert _in_frame(MAP_CENTER, client.camera.position, client.camera.look_at, aspect)
        assert s.results_map.handles["show"].value is True
        # A view chosen while the map is shown: the views, and the map put away.
        s.set_view("momentum")
        s.tick(0.0)
        views = frame_view("momentum", aspect=2.5)
        np.testing.assert_allclose(client.camera.position, views.position, atol=1e-9)
        assert s.results_map.handles["show"].value is False
        assert all(node.visible is False for node in s.results_map._nodes)
    finally:
        s.close()


def _decades_table() -> rm.ResultsTable:
    return rm.ResultsTable(
        numeric={
            "a": np.array([0.0, 1.0, 2.0, 3.0]),
            "err": np.array([1e-12, 1e-6, 1.0, np.nan]),
            "z": np.array([0.0, 1.0, 2.0, 3.0]),
        },
        parameters=("a",),
        metrics=("err", "z"),
        status=("ok", "ok", "ok", "ok"),
        run=(0, 1, 2, 3),
        scenarios=None,
        source="t",
    )


def test_published_log_colour_scale_puts_equal_ratios_on_equal_viridis_steps():
    """1e-12, 1e-6, 1 are equal ratios: on the log scale they take viridis at 0, 0.5 and 1,
    matplotlib's published table values (68, 1, 84), (33, 145, 140), (253, 231, 37); on the
    linear scale the two small ones are both at its bottom."""
    table = _decades_table()
    log = map_points(table, "a", "a", "err", color_scale="log")
    assert [tuple(int(v) for v in c) for c in log.colors[:3]] == [
        (68, 1, 84),
        (33, 145, 140),
        (253, 231, 37),
    ]
    assert tuple(log.colors[3]) == rm._GREY  # no value
    assert log.c_range == (1e-12, 1.0) and log.color_scale == "log"
    linear = map_points(table, "a", "a", "err")
    assert tuple(int(v) for v in linear.colors[1]) == (68, 1, 84)
    with pytest.raises(ValueError, match=r"map colour scale log: 'z' has 1 value\(s\) <= 0"):
        map_points(table, "a", "a", "z", color_scale="log")
    with pytest.raises(ValueError, match="map colour scale must be one of linear, log"):
        map_points(table, "a", "a", "z", color_scale="sqrt")


def _choose(client: FakeClient, label: str, value: str) -> None:
    """A user's choice in the dropdown ``label`` (its callbacks see a client)."""
    handle = client.gui.by_label[label]
    handle.value = value
    for cb in handle.callbacks:
        cb(SimpleNamespace(client=object(), target=handle))


def test_invariant_log_scale_refused_for_values_at_or_below_zero_and_ring_on_the_opened_run(
    tiny,
):
    """In the session: a log scale over a column with a zero is refused with the message and
    the dropdown goes back to linear; a log scale over a positive column (the flip period) is
    drawn and said in the info text. After a run is opened from the map, its disc is ringed
    when the map shows again, and the info text names it."""
    _plan, data = tiny
    table = pq.read_table(pa.BufferReader(data))
    table = table.append_column("spin_loss", pa.array(np.linspace(0.0, 1.0, table.num_rows)))
    buf = io.BytesIO()
    pq.write_table(table, buf)
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    client = FakeClient()
    s = Session(client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"))
    try:
        wait_shown(s)
        upload = client.gui.by_label[rm.RESULTS_LABELS["upload"]]
        for cb in upload.callbacks:
            cb(_upload("tiny.parquet", buf.getvalue()))
        s.tick(0.0)
        rmap = s.results_map
        h = rmap.handles
        _choose(client, rm.RESULTS_LABELS["color"], "spin_loss")
        _choose(client, rm.RESULTS_LABELS["scale"], "log")
        s.tick(0.0)
        assert "map colour scale log: 'spin_loss' has 1 value(s) <= 0" in s.status_text
        s.tick(0.0)
        assert h["scale"].value == "linear" and rmap.points.color_scale == "linear"
        _choose(client, rm.RESULTS_LABELS["color"], "flip_period_predicted_s")
        _choose(client, rm.RESULTS_LABELS["scale"], "log")
        s.tick(0.0)
        assert rmap.points.color_scale == "log"
        assert "colour flip_period_predicted_s (log scale)" in h["info"].content
        # The ring: hidden before any run is opened.
        assert rmap._ring is not None and rmap._ring.visible is False
        k = 2
        row = int(rmap.points.rows[k])
        rmap._on_click(SimpleNamespace(instance_index=k))
        wait_shown(s)
        assert h["show"].value is False and rmap._ring.visible is False
        _choose(client, rm.RESULTS_LABELS["show"], True)
        s.tick(0.0)
        assert rmap._ring.visible is True
        np.testing.assert_allclose(
            rmap._ring.position, rmap.points.positions[k] + 0.02 * rm.map_basis()[0], atol=1e-9
        )
        assert f"The red ring marks run {rmap.table.run[row]}, opened last." in h["info"].content
    finally:
        s.close()
