"""Many bodies in one call: :func:`propagate_many` runs the compiled kernels over a batch.

A parameter sweep propagates hundreds of bodies that differ only in their numbers. Calling
:func:`~propagation.dispatch.propagate` for each one builds a
:class:`~propagation.core.trajectory.Trajectory` (and its lazily derived series) per body,
which a sweep that only wants a few scalars per run throws away. :func:`propagate_many` takes
arrays of inertias, initial rates, attitudes and constant torques, and for each body runs
exactly what ``propagate`` runs for a compiled method (``"rk45"`` or ``"dop853"``): the same
validation (:func:`~propagation.core.dynamics.validate_inertia`,
:func:`~propagation.dispatch.initial_quaternion`,
:func:`~propagation.dispatch.magnitude_problems`), the same refusal before starting
(:func:`~propagation.dispatch.preflight`, the work estimate against ``max_steps``), the same
chunked kernel with its step limit and its cancel check between chunks
(:func:`~propagation.methods.rk_driver.run_chunked`) and the same finishing pass
(:func:`~propagation.core.finish.fused_finish`). The samples of body ``i`` are therefore the
very numbers ``propagate`` returns for it, bit for bit (tests/test_batch.py checks it).

Parallelism: the kernels are compiled ``nogil``, so ``workers > 1`` threads each take the next
body and run it with the GIL released inside the kernel. A thread pool rather than a numba
``prange`` loop: ``prange`` would need numba's threading layer, whose default (workqueue)
aborts the process when two threads of the caller (e.g. Dask's worker threads) launch parallel
kernels at once, and it would compile a second copy of each kernel whose results would have
to be shown equal again. The default ``workers=1`` runs in the calling thread (a Dask task
already runs in one of a pool's threads).

A bad body does not stop the batch: it gets a status (:data:`STATUS_NAMES`) and, at its
index, the message ``propagate`` would raise for it (naming the field, ``"inertia_B[3]:
..."`` for :func:`propagate_many`'s arrays), and the other bodies finish.
Cancellation stops the whole batch with
:class:`~propagation.core.limits.PropagationCancelled`, like ``propagate`` (nothing partial).

Memory: with ``keep_samples=True`` the batch holds ``B x N x 7`` floats (56 bytes per sample
and body); with ``keep_samples=False`` only each thread's scratch run, the final states, the
figures and what ``reducer`` returns (a few numbers per body), so a sweep's memory per run is
bounded by the metrics it records.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import validate_inertia, validate_vector
from attitude_lab.propagation.core.finish import fused_finish
from attitude_lab.propagation.core.limits import (
    CancelToken,
    PropagationCancelled,
    WorkLimitExceeded,
    check_cancel,
    resolve_max_steps,
)
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import (
    MIN_TOLERANCE,
    initial_quaternion,
    magnitude_problems,
    preflight,
)
from attitude_lab.propagation.methods import dop853, rk45
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.methods.registry import get_method
from attitude_lab.propagation.methods.rk_driver import CompiledKernel, run_chunked
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BATCH_METHODS",
    "STATUS_FAILED",
    "STATUS_INVALID",
    "STATUS_LIMIT",
    "STATUS_NAMES",
    "STATUS_OK",
    "BatchResult",
    "BodyRun",
    "propagate_many",
    "propagate_problems",
]

#: The compiled methods a batch can run: name -> (kernel, its chunk size in work units).
BATCH_METHODS: Mapping[str, tuple[CompiledKernel, Callable[[], int]]] = {
    # chunk sizes read at call time, as rk45.run / dop853.run do (tests shrink them)
    "rk45": (rk45.KERNEL, lambda: rk45.CHUNK_WORK),
    "dop853": (dop853.KERNEL, lambda: dop853.CHUNK_WORK),
}

STATUS_OK = 0  # the body ran to the last output time
STATUS_INVALID = 1  # its inputs were refused before it started (a field and its rule)
STATUS_LIMIT = 2  # its work limit: refused by the estimate, or max_steps reached
STATUS_FAILED = 3  # the integration failed (step size underflow, non-finite motion, reducer)
#: Status code -> name.
STATUS_NAMES: Mapping[int, str] = {
    STATUS_OK: "ok",
    STATUS_INVALID: "invalid",
    STATUS_LIMIT: "work limit",
    STATUS_FAILED: "failed",
}


@dataclass(frozen=True, eq=False)
class BodyRun:
    """One finished body as :func:`propagate_many` hands it to a ``reducer``.

    ``q`` (N, 4) unit and sign-continuous, ``omega_B`` (N, 3) [rad/s] at ``t`` (N,) [s]: the
    thread's scratch arrays, valid only during the call (copy what must outlive it).
    ``inertia_B`` (3, 3) [kg m^2]; ``torque_B`` ``None`` or the constant (3,) [N m];
    ``figures`` the finishing pass's (``max_quat_norm_error``, ``percent_variation_T``,
    ``percent_variation_h``, ``h_N_drift``); ``n_steps`` accepted steps; ``wall_time_s`` the
    kernel's wall time [s].
    """

    index: int
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    omega_B: NDArray[np.float64]
    inertia_B: NDArray[np.float64]
    torque_B: NDArray[np.float64] | None
    figures: Mapping[str, float]
    n_steps: int
    wall_time_s: float


@dataclass(frozen=True, eq=False)
class BatchResult:
    """What :func:`propagate_many` returns for ``B`` bodies on the output times ``t`` (N,).

    status (B,) int: :data:`STATUS_NAMES`; messages (B,): ``""`` for a body that ran, else
    why not (the message ``propagate`` would raise, naming the field). q (B, N, 4),
    omega_B (B, N, 3): the samples
    (``None`` unless ``keep_samples``; rows of bodies that did not run are NaN).
    q_final (B, 4), omega_final (B, 3): the last sample (NaN where the body did not run).
    n_steps, n_rejected, n_fev (B,) int (-1 where it did not run); wall_time_s (B,): the
    kernel's wall time per body; figures: name -> (B,) of the finishing pass (NaN where it did
    not run); reduced (B,): what the ``reducer`` returned per body (``None`` where it did not
    run or there is no reducer). inertia_B (B, 3, 3), torque_B (B, 3) or ``None``: the inputs
    as run (zero torque rows are torque-free bodies).
    """

    t: NDArray[np.float64]
    method: str
    status: NDArray[np.int8]
    messages: tuple[str, ...]
    q: NDArray[np.float64] | None
    omega_B: NDArray[np.float64] | None
    q_final: NDArray[np.float64]
    omega_final: NDArray[np.float64]
    n_steps: NDArray[np.int64]
    n_rejected: NDArray[np.int64]
    n_fev: NDArray[np.int64]
    wall_time_s: NDArray[np.float64]
    figures: Mapping[str, NDArray[np.float64]]
    reduced: tuple[Mapping[str, Any] | None, ...]
    inertia_B: NDArray[np.float64]
    torque_B: NDArray[np.float64] | None
    rtol: NDArray[np.float64]
    atol: NDArray[np.float64]
    note: str

    def __len__(self) -> int:
        return int(self.status.shape[0])

    @property
    def ok(self) -> NDArray[np.bool_]:
        """(B,) True where the body ran to the end."""
        return self.status == STATUS_OK

    def trajectory(self, i: int) -> Trajectory:
        """Body ``i`` as the :class:`Trajectory` ``propagate`` returns (``keep_samples`` only).

        ``ValueError`` for a body that did not run (its message) or without samples.
        """
        if self.q is None or self.omega_B is None:
            raise ValueError("trajectory: the batch was run with keep_samples=False")
        if self.status[i] != STATUS_OK:
            raise ValueError(f"trajectory: body {i} did not run: {self.messages[i]}")
        torque = None if self.torque_B is None else self.torque_B[i]
        if torque is not None and not np.any(torque):
            torque = None
        diag: dict[str, Any] = {name: float(v[i]) for name, v in self.figures.items()}
        diag.update(
            {
                "n_samples": int(self.t.shape[0]),
                "n_steps": int(self.n_steps[i]),
                "n_fev": int(self.n_fev[i]),
                "wall_time_s": float(self.wall_time_s[i]),
                "method": self.method,
                "notes": [self.note],
                "rtol": float(self.rtol[i]),
                "atol": float(self.atol[i]),
                "n_rejected": int(self.n_rejected[i]),
                "backend": "numba",
            }
        )
        return Trajectory(
            t=self.t,
            q=self.q[i],
            omega_B=self.omega_B[i],
            inertia_B=self.inertia_B[i],
            method=self.method,
            diagnostics=diag,
            torque_B=torque,
        )


_FIGURES = ("max_quat_norm_error", "percent_variation_T", "percent_variation_h", "h_N_drift")


def _batch_array(value: ArrayLike, name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``value`` as a float array of ``shape`` (``-1``: the batch size, any) or a ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers of shape {shape}") from None
    if arr.ndim != len(shape) or any(
        s not in (-1, a) for s, a in zip(shape, arr.shape, strict=True)
    ):
        want = "(B, " + ", ".join(str(s) for s in shape[1:]) + ")"
        raise ValueError(f"{name} must have shape {want}; got {arr.shape}")
    return arr


def _tolerance(value: float | None, default: float, name: str) -> float:
    """The batch's ``rtol``/``atol`` (``None``: the method's default), checked as run_problem
    checks it; the kernel's own rules (rtol >= 100 eps) are checked by the driver per body."""
    if value is None:
        return default
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number; got {value!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be a positive number; got {x}")
    if x < MIN_TOLERANCE:
        raise ValueError(f"{name} must be at least {MIN_TOLERANCE:g}; got {x:g}")
    return x


def _tolerances(
    value: float | ArrayLike | None, default: float, name: str, n_bodies: int
) -> NDArray[np.float64]:
    """(B,) tolerances: ``None`` the default, one number for all (checked here), or (B,) one
    per body (each checked when its body starts, so a bad one fails that body only)."""
    if value is None:
        return np.full(n_bodies, default)
    if np.ndim(value) == 0:
        return np.full(n_bodies, _tolerance(value, default, name))  # type: ignore[arg-type]
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or {n_bodies} numbers") from None
    if arr.shape != (n_bodies,):
        raise ValueError(f"{name} must be a number or have shape ({n_bodies},); got {arr.shape}")
    return arr


def propagate_many(
    *,
    inertia_B: ArrayLike,
    omega0_B: ArrayLike,
    q0: ArrayLike | None = None,
    torque_B: ArrayLike | None = None,
    t: ArrayLike | None = None,
    duration: float | None = None,
    step: float | None = None,
    method: str = "rk45",
    rtol: float | ArrayLike | None = None,
    atol: float | ArrayLike | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
    keep_samples: bool = True,
    reducer: Callable[[BodyRun], Mapping[str, Any]] | None = None,
    workers: int = 1,
) -> BatchResult:
    """Propagate ``B`` rigid bodies on the same output times with a compiled kernel.

    Parameters
    ----------
    inertia_B : (B, 3, 3) inertia tensors or (B, 3) principal moments [kg m^2].
    omega0_B : (B, 3) initial body rates [rad/s].
    q0 : (B, 4) initial ``q_BN`` ``[x, y, z, w]`` (normalised per body as ``propagate`` does),
        or ``None`` for the identity attitude.
    torque_B : ``None`` (torque-free), (3,) one constant body torque for all, or (B, 3) one
        per body [N m]. Callable torques cannot enter the kernels and are refused.
    t, duration, step : the output times shared by all bodies (``time_grid``).
    method : ``"rk45"`` or ``"dop853"`` (:data:`BATCH_METHODS`).
    rtol, atol : the tolerances, one for all bodies or (B,) one per body (``None``: the
        method's defaults); a bad value in a (B,) array fails that body only.
    max_steps, cancel : as for ``propagate``, per body (``max_steps``) and for the batch
        (``cancel``, checked before each body and between kernel chunks).
    keep_samples : keep every body's samples in :attr:`BatchResult.q` / ``omega_B``.
    reducer : called in the worker thread with each finished :class:`BodyRun`; its mapping
        is kept in :attr:`BatchResult.reduced`. A ``ValueError`` or ``ArithmeticError`` it
        raises fails that body only.
    workers : threads (``>= 1``); 1 runs in the calling thread.

    Returns
    -------
    :class:`BatchResult`. ``ValueError`` naming the argument for a malformed batch (shapes, an
    unknown method, bad tolerances, a callable torque); a bad *body* is reported in
    ``status``/``messages`` instead. :class:`~propagation.core.limits.PropagationCancelled`
    when ``cancel`` is set.
    """
    if method not in BATCH_METHODS:
        raise ValueError(
            f"method: a batch runs a compiled kernel, one of {', '.join(BATCH_METHODS)}; "
            f"got {method!r}"
        )
    try:
        ndim = np.ndim(inertia_B)
    except (TypeError, ValueError):
        ndim = -1
    if ndim not in (2, 3):
        raise ValueError("inertia_B must have shape (B, 3, 3) or (B, 3) (principal moments)")
    inertia_arr = _batch_array(inertia_B, "inertia_B", (-1, 3, 3) if ndim == 3 else (-1, 3))
    n_bodies = int(inertia_arr.shape[0])
    omega_arr = _batch_array(omega0_B, "omega0_B", (n_bodies, 3))
    q_arr = None if q0 is None else _batch_array(q0, "q0", (n_bodies, 4))
    if callable(torque_B):
        raise ValueError(
            "torque_B: a callable torque cannot run in the compiled kernel; give a constant "
            "(3,) or (B, 3) torque, or call propagate() per body"
        )
    torque_arr = None
    if torque_B is not None:
        raw = np.asarray(torque_B, dtype=np.float64)
        if raw.shape == (3,):
            raw = np.broadcast_to(raw, (n_bodies, 3))
        torque_arr = np.ascontiguousarray(_batch_array(raw, "torque_B", (n_bodies, 3)))
    grid = time_grid(t=t, duration=duration, step=step)

    def build(i: int) -> Problem:
        inertia = validate_inertia(inertia_arr[i], name=f"inertia_B[{i}]")
        omega0 = validate_vector(omega_arr[i], name=f"omega0_B[{i}]")
        q_init = initial_quaternion(q0=None if q_arr is None else q_arr[i])
        torque = None
        if torque_arr is not None:
            torque = validate_vector(torque_arr[i], name=f"torque_B[{i}]")
            torque = None if not np.any(torque) else torque
        for name, message in magnitude_problems(inertia, omega0, torque, grid[-1] - grid[0]):
            raise ValueError(f"{name}[{i}]: {message}")
        return Problem(grid, q_init, omega0, inertia, torque)

    return _run_many(
        build,
        n_bodies,
        grid,
        method=method,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        cancel=cancel,
        keep_samples=keep_samples,
        reducer=reducer,
        workers=workers,
        torque_arr=torque_arr,
    )


def propagate_problems(
    problems: Sequence[Problem],
    *,
    method: str = "rk45",
    rtol: float | ArrayLike | None = None,
    atol: float | ArrayLike | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
    keep_samples: bool = True,
    reducer: Callable[[BodyRun], Mapping[str, Any]] | None = None,
    workers: int = 1,
) -> BatchResult:
    """:func:`propagate_many` on already validated :class:`Problem` s (e.g. scenarios'
    :meth:`~propagation.scenarios.scenario.Scenario.to_problem`), as
    :func:`~propagation.dispatch.run_problem` is ``propagate`` without the validation.

    All problems must share the output times (``ValueError`` otherwise) and have a constant
    or no torque. Body ``i`` equals ``run_problem(problems[i], method=..., rtol=..., ...)``.
    """
    if not problems:
        raise ValueError("problems: give at least one Problem")
    grid = problems[0].t
    for i, p in enumerate(problems):
        if p.t.shape != grid.shape or not np.array_equal(p.t, grid):
            raise ValueError(f"problems[{i}]: every problem of a batch must share the times t")
        if callable(p.torque_B):
            raise ValueError(f"problems[{i}]: a callable torque cannot run in the compiled kernel")
    torques = np.array(
        [np.zeros(3) if p.torque_B is None else np.asarray(p.torque_B) for p in problems]
    )
    return _run_many(
        lambda i: problems[i],
        len(problems),
        grid,
        method=method,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        cancel=cancel,
        keep_samples=keep_samples,
        reducer=reducer,
        workers=workers,
        torque_arr=torques if np.any(torques) else None,
    )


def _run_many(
    build: Callable[[int], Problem],
    n_bodies: int,
    grid: NDArray[np.float64],
    *,
    method: str,
    rtol: float | ArrayLike | None,
    atol: float | ArrayLike | None,
    max_steps: int | None,
    cancel: CancelToken | None,
    keep_samples: bool,
    reducer: Callable[[BodyRun], Mapping[str, Any]] | None,
    workers: int,
    torque_arr: NDArray[np.float64] | None,
) -> BatchResult:
    """The batch loop: ``build(i)`` is body ``i``'s Problem (a ValueError: the body is invalid)."""
    if method not in BATCH_METHODS:
        raise ValueError(
            f"method: a batch runs a compiled kernel, one of {', '.join(BATCH_METHODS)}; "
            f"got {method!r}"
        )
    kernel, chunk_work = BATCH_METHODS[method]
    entry = get_method(method)
    rtols = _tolerances(rtol, rk45.DEFAULT_RTOL, "rtol", n_bodies)
    atols = _tolerances(atol, rk45.DEFAULT_ATOL, "atol", n_bodies)
    if max_steps is not None:
        resolve_max_steps(max_steps)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1; got {workers!r}")
    check_cancel(cancel)

    n = grid.shape[0]
    status = np.full(n_bodies, STATUS_OK, dtype=np.int8)
    messages = [""] * n_bodies
    q_all = np.full((n_bodies, n, 4), np.nan) if keep_samples else None
    w_all = np.full((n_bodies, n, 3), np.nan) if keep_samples else None
    q_final = np.full((n_bodies, 4), np.nan)
    w_final = np.full((n_bodies, 3), np.nan)
    counts = np.full((3, n_bodies), -1, dtype=np.int64)  # n_steps, n_rejected, n_fev
    wall = np.full(n_bodies, np.nan)
    figures = {name: np.full(n_bodies, np.nan) for name in _FIGURES}
    reduced: list[Mapping[str, Any] | None] = [None] * n_bodies
    inertia_run = np.full((n_bodies, 3, 3), np.nan)
    stop = threading.Event()  # a cancelled body stops the other threads at once

    def run_body(i: int) -> None:
        stage = STATUS_INVALID
        try:
            problem = build(i)
            inertia = problem.inertia_B
            inertia_run[i] = inertia
            q_init = problem.q0
            torque = problem.torque_B if isinstance(problem.torque_B, np.ndarray) else None
            rtol_v = _tolerance(float(rtols[i]), rk45.DEFAULT_RTOL, f"rtol[{i}]")
            atol_v = _tolerance(float(atols[i]), rk45.DEFAULT_ATOL, f"atol[{i}]")
            # what run_problem hands the estimate: only the tolerances the caller gave
            given: dict[str, float] = {}
            if rtol is not None:
                given["rtol"] = rtol_v
            if atol is not None:
                given["atol"] = atol_v
            stage = STATUS_LIMIT
            preflight(problem, entry, given, max_steps, None)
            stage = STATUS_FAILED
            start = time.perf_counter()
            result = run_chunked(
                kernel,
                problem,
                rtol=rtol_v,
                atol=atol_v,
                max_step=np.inf,
                first_step=None,
                max_steps=max_steps,
                cancel=cancel,
                chunk_work=chunk_work(),
            )
            wall[i] = time.perf_counter() - start
            figs = fused_finish(result.q, result.omega_B, inertia, q_init, method=method)
            counts[:, i] = (result.n_steps, result.extra["n_rejected"], result.n_fev)
            for name in _FIGURES:
                figures[name][i] = figs[name]
            q_final[i] = result.q[-1]
            w_final[i] = result.omega_B[-1]
            if q_all is not None and w_all is not None:
                q_all[i] = result.q
                w_all[i] = result.omega_B
            if reducer is not None:
                reduced[i] = reducer(
                    BodyRun(
                        i,
                        grid,
                        result.q,
                        result.omega_B,
                        inertia,
                        torque,
                        figs,
                        result.n_steps,
                        float(wall[i]),
                    )
                )
        except WorkLimitExceeded as exc:
            status[i] = STATUS_LIMIT
            messages[i] = " ".join(str(exc).split())
        except (ValueError, ArithmeticError) as exc:
            status[i] = stage if stage != STATUS_LIMIT else STATUS_INVALID
            messages[i] = " ".join(str(exc).split())
        if status[i] != STATUS_OK:
            q_final[i] = np.nan
            w_final[i] = np.nan
            wall[i] = np.nan
            counts[:, i] = -1
            for name in _FIGURES:
                figures[name][i] = np.nan
            if q_all is not None and w_all is not None:
                q_all[i] = np.nan
                w_all[i] = np.nan

    next_index = itertools.count()  # next() on a count is atomic under the GIL

    def worker() -> None:
        try:
            while not stop.is_set():
                i = next(next_index)
                if i >= n_bodies:
                    return
                check_cancel(cancel)
                run_body(i)
        except PropagationCancelled:
            stop.set()
            raise

    if workers == 1 or n_bodies <= 1:
        worker()
    else:
        with ThreadPoolExecutor(max_workers=min(workers, n_bodies)) as pool:
            futures = [pool.submit(worker) for _ in range(min(workers, n_bodies))]
        for fut in futures:
            fut.result()  # re-raises a cancellation (or a bug) of any thread
    check_cancel(cancel)
    return BatchResult(
        t=grid,
        method=method,
        status=status,
        messages=tuple(messages),
        q=q_all,
        omega_B=w_all,
        q_final=q_final,
        omega_final=w_final,
        n_steps=counts[0],
        n_rejected=counts[1],
        n_fev=counts[2],
        wall_time_s=wall,
        figures=figures,
        reduced=tuple(reduced),
        inertia_B=inertia_run,
        torque_B=torque_arr,
        rtol=rtols,
        atol=atols,
        note=kernel.note,
    )
