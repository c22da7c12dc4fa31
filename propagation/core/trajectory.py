"""The result of a propagation: time series of attitude and rates, and derived quantities.

Conventions (docs/conventions.md): ``q`` is ``q_BN = [x, y, z, w]``, unit norm and sign-continuous;
``dcm_BN = C(q)`` maps inertial components to body components; ``omega_B``, ``h_B`` are body
components; ``h_N = R(q) h_B`` inertial components. SI units throughout; Euler angles come out
in degrees by default, as in Vincenzi sec. 2.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from attitude_lab.propagation.core.atomic import atomic_path, atomic_write
from attitude_lab.propagation.core.conversions import dcm_to_euler, quat_to_dcm, unwrap_euler
from numpy.typing import NDArray

__all__ = ["CSV_COLUMNS", "Trajectory"]

#: Columns of :meth:`Trajectory.to_csv`, in order (Euler angles of the chosen sequence).
CSV_COLUMNS = (
    "t",
    "qx",
    "qy",
    "qz",
    "qw",
    "wx",
    "wy",
    "wz",
    "phi_deg",
    "theta_deg",
    "psi_deg",
    "hx",
    "hy",
    "hz",
    "T",
)


@dataclass(frozen=True)
class _ConstantTorque:
    """A constant torque in a pickled :class:`Trajectory`: its (3,) vector [N m]."""

    vector: NDArray[np.float64]


# Rows formatted per string operation by the CSV writer.
_CSV_BLOCK = 2048


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A propagated attitude history sampled at the times ``t``.

    Attributes
    ----------
    t : (N,) seconds, increasing.
    q : (N, 4) ``q_BN`` scalar last, unit norm, sign-continuous (``q[i] · q[i-1] >= 0``).
    omega_B : (N, 3) body rates [rad/s] in body components.
    inertia_B : (3, 3) inertia tensor [kg m^2] used.
    method : the propagator's name (``"rk45"``, ``"exact"``, ...).
    diagnostics : read-only mapping of figures: ``percent_variation_T`` and
        ``percent_variation_h`` (Vincenzi sec. 3), ``max_quat_norm_error`` (largest
        ``| |q| - 1 |`` of the raw propagator output before normalisation),
        ``h_N_drift`` (largest ``|h_N - h_N[0]| / |h_N[0]|``), ``n_steps``, ``n_fev``,
        ``wall_time_s``, ``n_samples``, and ``notes`` (what the method did, e.g. a fallback).
    torque_B : (N, 3) applied body torque at the samples [N m], zeros when torque-free.
        A constant torque (or ``None``) may be given as one (3,) vector: it is kept as that
        vector and read as a read-only (N, 3) broadcast view (no (N, 3) array is stored).

    Derived series (``h_B``, ``h_N``, ``h_norm``, ``T``, ``dcm_BN``, Euler angles) are
    computed on first use; ``h_B``, ``h_N``, ``h_norm`` and ``T`` together in one compiled
    pass (:func:`propagation.core.derived.derived_series`).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    omega_B: NDArray[np.float64]
    inertia_B: NDArray[np.float64]
    method: str
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    torque_B: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        torque = self.torque_B
        if torque is None or np.shape(torque) == (3,):
            # Constant torque: keep the one vector, expose it as an (N, 3) view (no copy).
            vector = np.zeros(3) if torque is None else np.array(torque, dtype=np.float64)
            vector.flags.writeable = False
            object.__setattr__(self, "torque_B", np.broadcast_to(vector, (len(self), 3)))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getstate__(self) -> dict[str, Any]:
        """What a pickle holds (a trajectory crosses process boundaries: the viewer's compute
        workers, sweeps): the cached ``dcm_BN`` is left out (9 floats per sample, rebuilt
        from ``q`` on first use) and a constant torque is kept as its one (3,) vector, not as
        the (N, 3) array a broadcast view would be pickled as."""
        state = dict(self.__dict__)
        state.pop("dcm_BN", None)
        torque = state.get("torque_B")
        if isinstance(torque, np.ndarray) and torque.ndim == 2 and torque.strides[0] == 0:
            state["torque_B"] = _ConstantTorque(np.array(torque[0]))
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        torque = state.get("torque_B")
        if isinstance(torque, _ConstantTorque):
            vector = np.array(torque.vector, dtype=np.float64)
            vector.flags.writeable = False
            state = {**state, "torque_B": np.broadcast_to(vector, (len(state["t"]), 3))}
        self.__dict__.update(state)

    @cached_property
    def dcm_BN(self) -> NDArray[np.float64]:
        """(N, 3, 3) direction cosine matrices ``C(q)``, inertial to body."""
        return quat_to_dcm(self.q)

    @cached_property
    def _derived(self) -> tuple[NDArray[np.float64], ...]:
        # numba-compiled: loaded when a derived series is first asked for, not with
        # import attitude_lab.propagation (start-up, benchmarks/bench_startup.py)
        from attitude_lab.propagation.core.derived import derived_series

        return derived_series(self.q, self.omega_B, self.inertia_B)

    @property
    def h_B(self) -> NDArray[np.float64]:
        """(N, 3) angular momentum in body components ``I omega_B`` [N m s]."""
        return self._derived[0]

    @property
    def h_N(self) -> NDArray[np.float64]:
        """(N, 3) angular momentum in inertial components ``R(q) h_B`` [N m s]."""
        return self._derived[1]

    @property
    def h_norm(self) -> NDArray[np.float64]:
        """(N,) ``|h|`` [N m s]."""
        return self._derived[2]

    @property
    def T(self) -> NDArray[np.float64]:  # noqa: N802 - the physics symbol
        """(N,) kinetic energy ``1/2 omega^T I omega`` [J]."""
        return self._derived[3]

    def euler(
        self, sequence: str = "123", *, degrees: bool = True, unwrap: bool = False
    ) -> NDArray[np.float64]:
        """(N, 3) Euler angles of ``dcm_BN`` for ``sequence`` (docs/conventions.md), wrapped or not.

        Wrapped angles have the ranges of :func:`propagation.core.conversions.dcm_to_euler`;
        ``unwrap=True`` removes the 360-degree jumps so a steadily turning angle grows without
        bound, as in Vincenzi Fig. 5.
        """
        # The project built these matrices from unit quaternions: no re-validation.
        angles = dcm_to_euler(self.dcm_BN, sequence=sequence, degrees=degrees, check=False)
        return unwrap_euler(angles, degrees=degrees) if unwrap else angles

    def relative_variation(self) -> dict[str, NDArray[np.float64]]:
        """(N,) series ``T/T0 - 1`` and ``|h|/|h0| - 1``, for the live conservation plots."""
        return {"T": self.T / self.T[0] - 1.0, "h": self.h_norm / self.h_norm[0] - 1.0}

    def columns(self, sequence: str = "123", *, unwrap: bool = False) -> dict[str, NDArray]:
        """The CSV table as a mapping column name -> (N,) array, in :data:`CSV_COLUMNS` order."""
        euler = self.euler(sequence, degrees=True, unwrap=unwrap)
        data = [self.t, *self.q.T, *self.omega_B.T, *euler.T, *self.h_B.T, self.T]
        return dict(zip(CSV_COLUMNS, data, strict=True))

    def to_csv(
        self, path: str | os.PathLike[str], *, sequence: str = "123", unwrap: bool = False
    ) -> Path:
        """Write the table of :data:`CSV_COLUMNS` (header row, SI units, angles in degrees).

        The file is written atomically: on error no partial file is left.
        """
        chunks = self._csv_chunks(sequence, unwrap)
        return atomic_write(path, lambda fh: fh.writelines(chunks))

    def to_csv_text(self, *, sequence: str = "123", unwrap: bool = False) -> str:
        """The same table as :meth:`to_csv`, as a string (for browser downloads)."""
        return "".join(self._csv_chunks(sequence, unwrap))

    def _csv_chunks(self, sequence: str, unwrap: bool) -> Iterator[str]:
        # What csv.writer wrote with repr(float) per cell (shortest round-trip text, CRLF), as
        # one %-format per block of rows: ~2x faster than a writer call per row, and blocks
        # keep the transient Python floats few (a whole-table tuple would hold 15 N of them).
        cols = self.columns(sequence, unwrap=unwrap)
        table = np.column_stack(list(cols.values()))
        yield ",".join(cols) + "\r\n"
        row = ",".join(["%r"] * table.shape[1]) + "\r\n"
        for start in range(0, table.shape[0], _CSV_BLOCK):
            block = table[start : start + _CSV_BLOCK]
            yield (row * block.shape[0]) % tuple(block.ravel().tolist())

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write every array (and the diagnostics' numbers) to a compressed ``.npz``, atomically."""
        arrays: dict[str, Any] = {
            "t": self.t,
            "q": self.q,
            "omega_B": self.omega_B,
            "dcm_BN": self.dcm_BN,
            "h_B": self.h_B,
            "h_N": self.h_N,
            "T": self.T,
            "euler_123_deg": self.euler("123"),
            "inertia_B": self.inertia_B,
            "method": np.array(self.method),
        }
        for key, value in self.diagnostics.items():
            if isinstance(value, int | float | np.floating | np.integer):
                arrays[f"diag_{key}"] = np.array(value)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        return Path(path)

    def save(self, path: str | os.PathLike[str], **kwargs: Any) -> Path:
        """Write ``.csv`` or ``.npz`` by the file's suffix; ``ValueError`` for any other suffix."""
        suffix = Path(path).suffix.lower()
        if suffix == ".csv":
            return self.to_csv(path, **kwargs)
        if suffix == ".npz":
            return self.to_npz(path)
        raise ValueError(f"output file must end in .csv or .npz; got '{Path(path).name}'")
