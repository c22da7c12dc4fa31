"""Trajectory outputs: derived quantities against their definitions, atomic CSV/NPZ files."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from attitude_lab.propagation.core.trajectory import CSV_COLUMNS, Trajectory
from attitude_lab.propagation.io import atomic_write
from scipy.spatial.transform import Rotation

INERTIA = np.diag([2.0, 3.0, 4.0])


def make_traj(n: int = 20) -> Trajectory:
    t = np.linspace(0.0, 1.9, n)
    q = Rotation.from_rotvec(np.outer(t, [0.1, 0.5, -0.2])).as_quat()
    omega = np.tile([0.1, 0.5, -0.2], (n, 1))
    return Trajectory(t=t, q=q, omega_B=omega, inertia_B=INERTIA, method="test")


def test_cross_scipy_derived_quantities():
    tr = make_traj()
    np.testing.assert_allclose(
        tr.dcm_BN, Rotation.from_quat(tr.q).as_matrix().transpose(0, 2, 1), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(tr.h_B, tr.omega_B @ INERTIA)
    np.testing.assert_allclose(tr.h_N, Rotation.from_quat(tr.q).apply(tr.h_B), atol=1e-14)
    np.testing.assert_allclose(
        tr.T, 0.5 * np.einsum("ni,ij,nj->n", tr.omega_B, INERTIA, tr.omega_B)
    )
    np.testing.assert_allclose(
        tr.euler("123"),
        Rotation.from_quat(tr.q).as_euler("XYZ", degrees=True),
        atol=1e-9,
    )


def test_invariant_csv_header_and_values(tmp_path):
    tr = make_traj()
    path = tr.to_csv(tmp_path / "out.csv")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(data[:, 0], tr.t)
    np.testing.assert_array_equal(data[:, 1:5], tr.q)
    assert tr.to_csv_text().splitlines()[0] == ",".join(CSV_COLUMNS)


def test_invariant_npz_contents(tmp_path):
    tr = make_traj()
    path = tr.save(tmp_path / "out.npz")
    with np.load(path) as npz:
        for key in ("t", "q", "omega_B", "dcm_BN", "h_B", "h_N", "T"):
            np.testing.assert_array_equal(npz[key], getattr(tr, key))


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "x.csv"
    target.write_text("old")

    def boom(fh):
        fh.write("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.csv"]


def test_invalid_output_suffix(tmp_path):
    with pytest.raises(ValueError, match=".csv or .npz"):
        make_traj().save(tmp_path / "out.txt")


def test_atomic_write_gives_ordinary_permissions(tmp_path):
    import os

    umask = os.umask(0o022)
    try:
        path = atomic_write(tmp_path / "p.csv", lambda fh: fh.write("x"))
    finally:
        os.umask(umask)
    assert (path.stat().st_mode & 0o777) == 0o644


def test_cross_csv_text_equals_the_csv_module_with_repr():
    tr = make_traj(5000)  # more than one formatting block
    import io

    buf = io.StringIO()
    writer = csv.writer(buf)
    cols = tr.columns()
    writer.writerow(cols.keys())
    for row in np.column_stack(list(cols.values())):
        writer.writerow([repr(float(v)) for v in row])
    assert tr.to_csv_text() == buf.getvalue()


def test_invariant_constant_torque_is_one_vector_read_as_a_series():
    n = 50
    base = make_traj(n)
    m = np.array([0.0, 0.5, 0.05])
    tr = Trajectory(t=base.t, q=base.q, omega_B=base.omega_B, inertia_B=INERTIA, method="x",
                    torque_B=m)  # fmt: skip
    np.testing.assert_array_equal(tr.torque_B, np.tile(m, (n, 1)))
    assert tr.torque_B.strides[0] == 0  # a broadcast view, not an (N, 3) copy
    assert not tr.torque_B.flags.writeable
    np.testing.assert_array_equal(base.torque_B, np.zeros((n, 3)))  # None: torque-free


def test_invariant_euler_does_not_revalidate_the_projects_own_matrices(monkeypatch):
    import attitude_lab.propagation.core.conversions as conversions

    tr = make_traj()
    expected = tr.euler("321")

    def refuse(*args, **kwargs):
        raise AssertionError("validate_dcm called on a DCM the trajectory built")

    monkeypatch.setattr(conversions, "validate_dcm", refuse)
    np.testing.assert_array_equal(make_traj().euler("321"), expected)


@pytest.mark.parametrize("torque", [None, np.array([0.0, 0.01, -0.02]), "series"])
def test_invariant_pickle_round_trip_keeps_the_series_and_drops_rebuildable_caches(torque):
    """A pickled trajectory (how it crosses to and from the viewer's worker processes)
    unpickles to the same arrays, leaves the cached ``dcm_BN`` out (rebuilt from ``q``,
    equal to scipy's matrices) and keeps a constant torque one broadcast vector."""
    import pickle

    base = make_traj(500)
    if isinstance(torque, str):
        torque = np.linspace(0.0, 1.0, 1500).reshape(500, 3)
    tr = Trajectory(
        t=base.t, q=base.q, omega_B=base.omega_B, inertia_B=INERTIA, method="t", torque_B=torque
    )
    _ = (tr.dcm_BN, tr.h_B)  # both caches filled
    blob = pickle.dumps(tr, protocol=pickle.HIGHEST_PROTOCOL)
    assert len(blob) < tr.dcm_BN.nbytes + tr.q.nbytes * 4  # the (N, 3, 3) cache is not in it
    back = pickle.loads(blob)
    assert "dcm_BN" not in vars(back)
    for name in ("t", "q", "omega_B", "inertia_B", "torque_B", "h_B", "h_N", "T"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    np.testing.assert_allclose(
        back.dcm_BN, Rotation.from_quat(tr.q).as_matrix().transpose(0, 2, 1), rtol=0, atol=1e-15
    )
    if isinstance(torque, np.ndarray) and torque.ndim == 2:
        assert back.torque_B.strides[0] != 0
    else:
        assert back.torque_B.strides[0] == 0  # one vector, read as (N, 3)
        assert not back.torque_B.flags.writeable
    assert back.method == tr.method and dict(back.diagnostics) == dict(tr.diagnostics)
