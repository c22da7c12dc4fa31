"""Per-run reductions of a trajectory: the numbers a parameter sweep records (issue 11).

A sweep never ships whole trajectories around; each run is reduced here to a handful of
scalars, one column each. Conventions (docs/conventions.md): ``q = q_BN = [x, y, z, w]``
scalar last; body rates ``omega_B`` [rad/s]; SI units, degrees only where a name says ``_deg``.

Columns (:data:`METRIC_COLUMNS`; name, kind, meaning):

* ``family``, ``family_final`` (str): the polhode family of the first / last sample,
  ``"major"``, ``"minor"``, ``"separatrix"`` or ``"none"`` (spherical body), from
  :func:`propagation.analysis.stability.stability_readout` (the effective inertia
  ``D = |h|^2 / (2 T)`` against ``I2``; Vincenzi sec. 3, Landau & Lifshitz §37).
* ``separatrix_distance``, ``separatrix_distance_final``: the signed distance ``s`` of
  :mod:`propagation.analysis.stability` (``+1`` pure major-axis spin, ``0`` separatrix, ``-1`` pure
  minor-axis spin) at the first / last sample.
* ``nutation_max_deg``: the largest angle between ``h`` and the principal axis its family
  circles, over the run (0 for a pure spin about a principal axis).
* ``flip_period_measured_s``: mean spacing of the sign changes of the intermediate-axis rate
  (:func:`propagation.analysis.stability.measure_flips`), ``nan`` with fewer than 3 crossings;
  ``flip_count`` the number of crossings; ``flip_period_predicted_s``: the closed form
  ``2 K(m) / lambda`` at the first sample (:func:`propagation.methods.exact.flip_period`; ``inf``
  where there is none: axisymmetric body, pure spin, separatrix).
* ``omega_final_rad_s``: ``|omega_B|`` at the last sample.
* ``T_rel_error``, ``h_rel_error``: ``max_t |T/T0 - 1|`` and ``max_t ||h|/|h0| - 1|`` (for a
  torque-free run the conservation error of the method; with a torque, the variation).
* ``attitude_error_max_deg``, ``attitude_error_final_deg``: the rotation angle between the run's
  ``q`` and a reference run's on the same output times
  (:func:`propagation.core.quaternion.rotation_angle_between`), largest and last. The reference
  (:func:`reference_trajectory`): the closed form (method ``"exact"``) when the scenario is
  torque-free, else the compiled ``dop853`` at ``rtol = 1e-13``, ``atol = 1e-14``
  (:data:`REFERENCE_RTOL`, :data:`REFERENCE_ATOL`: the app's reference, docs/app.md; an
  8th-order run at these tolerances is far more accurate than the default ``rk45`` run and
  takes a fraction of its time); a prescribed rate history: ``rk45`` at ``rtol = atol =
  1e-13``. A run that *is* its reference has error 0 by construction.
* ``wall_time_s``: the propagator's wall time (``Trajectory.diagnostics``); ``n_steps``: its
  accepted steps (or closed-form evaluations).

:func:`scenario_metrics` propagates a scenario (and its reference when asked for) and adds
``run_time_s``, the wall time of the whole run including the reference and the reductions.
"""

from __future__ import annotations

import difflib
import math
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.stability import FAMILY_NAMES, stability_readout
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import run_problem
from attitude_lab.propagation.scenarios.scenario import Scenario, propagate_scenario

__all__ = [
    "METRIC_COLUMNS",
    "REFERENCE_ATOL",
    "REFERENCE_METHOD",
    "REFERENCE_RTOL",
    "check_metric_names",
    "reference_trajectory",
    "scenario_metrics",
    "trajectory_metrics",
]

#: Method and tolerances of the reference for a torqued scenario (the torque-free one is
#: exact): those of the app's reference (viewer.compute.reference).
REFERENCE_METHOD = "dop853"
REFERENCE_RTOL = 1e-13
REFERENCE_ATOL = 1e-14

#: column -> (kind, meaning); kind is ``"str"``, ``"int"`` or ``"float"``.
METRIC_COLUMNS: Mapping[str, tuple[str, str]] = {
    "family": ("str", "polhode family at t0: major, minor, separatrix or none"),
    "family_final": ("str", "polhode family at the last sample"),
    "separatrix_distance": ("float", "signed distance to the separatrix at t0 (+1 major spin)"),
    "separatrix_distance_final": ("float", "signed distance to the separatrix at the end"),
    "nutation_max_deg": ("float", "largest angle of h from its family's principal axis [deg]"),
    "flip_period_measured_s": ("float", "mean spacing of intermediate-axis rate reversals [s]"),
    "flip_period_predicted_s": ("float", "closed-form flip period 2K/lambda at t0 [s]"),
    "flip_count": ("int", "sign changes of the intermediate-axis rate"),
    "omega_final_rad_s": ("float", "|omega_B| at the last sample [rad/s]"),
    "T_rel_error": ("float", "max |T/T0 - 1|"),
    "h_rel_error": ("float", "max ||h|/|h0| - 1|"),
    "attitude_error_max_deg": ("float", "largest angle to the reference attitude [deg]"),
    "attitude_error_final_deg": ("float", "angle to the reference attitude at the end [deg]"),
    "wall_time_s": ("float", "propagator wall time [s]"),
    "n_steps": ("int", "accepted steps (closed-form evaluations for exact)"),
}

_STABILITY = {
    "family",
    "family_final",
    "separatrix_distance",
    "separatrix_distance_final",
    "nutation_max_deg",
    "flip_period_measured_s",
    "flip_period_predicted_s",
    "flip_count",
}
_ATTITUDE = {"attitude_error_max_deg", "attitude_error_final_deg"}


def check_metric_names(names: Iterable[str] | None) -> list[str]:
    """The metric columns to compute, in :data:`METRIC_COLUMNS` order (``None``: all of them).

    ``ValueError`` naming any unknown column (with the closest known one).
    """
    if names is None:
        return list(METRIC_COLUMNS)
    wanted = list(names)
    bad = []
    for n in wanted:
        if not isinstance(n, str) or n not in METRIC_COLUMNS:
            close = difflib.get_close_matches(str(n), list(METRIC_COLUMNS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            bad.append(f"{n!r}{hint}")
    if bad:
        raise ValueError(
            f"unknown metric {', '.join(bad)}; known metrics: {', '.join(METRIC_COLUMNS)}"
        )
    return [n for n in METRIC_COLUMNS if n in set(wanted)]


def trajectory_metrics(
    traj: Any, *, names: Iterable[str] | None = None, reference: Any = None
) -> dict[str, Any]:
    """The reductions ``names`` (default all, :data:`METRIC_COLUMNS`) of a Trajectory.

    ``traj``: a :class:`~propagation.core.trajectory.Trajectory` (``t (N,)``, ``q (N, 4)``,
    ``omega_B (N, 3)``, ``inertia_B (3, 3)``, ``torque_B (N, 3)``, ``diagnostics``).
    ``reference``: a Trajectory on the same times for the attitude errors (``nan`` without
    one). Returns ``{column: float | int | str}``. ``ValueError`` for a trajectory whose
    reductions are undefined (a body at rest: ``T = 0``).
    """
    cols = check_metric_names(names)
    out: dict[str, Any] = {}
    if _STABILITY & set(cols):
        measure = bool({"flip_period_measured_s", "flip_count"} & set(cols))
        r = stability_readout(traj, measure=measure)
        meas = r.measured
        values: dict[str, Any] = {
            "family": FAMILY_NAMES[int(r.family[0])],
            "family_final": FAMILY_NAMES[int(r.family[-1])],
            "separatrix_distance": float(r.separatrix_distance[0]),
            "separatrix_distance_final": float(r.separatrix_distance[-1]),
            "nutation_max_deg": math.degrees(float(np.max(r.nutation))),
            "flip_period_measured_s": math.nan if meas is None else float(meas.period_s),
            "flip_period_predicted_s": float(r.predicted_flip_period_s),
            "flip_count": 0 if meas is None else int(meas.n_crossings),
        }
        out.update({k: v for k, v in values.items() if k in cols})
    if "omega_final_rad_s" in cols:
        out["omega_final_rad_s"] = float(np.linalg.norm(traj.omega_B[-1]))
    if "T_rel_error" in cols:
        T = np.asarray(traj.T)
        out["T_rel_error"] = float(np.max(np.abs(T / T[0] - 1.0))) if T[0] > 0 else math.nan
    if "h_rel_error" in cols:
        h = np.asarray(traj.h_norm)
        out["h_rel_error"] = float(np.max(np.abs(h / h[0] - 1.0))) if h[0] > 0 else math.nan
    if _ATTITUDE & set(cols):
        err = _attitude_error_deg(traj, reference)
        if "attitude_error_max_deg" in cols:
            out["attitude_error_max_deg"] = math.nan if err is None else float(np.max(err))
        if "attitude_error_final_deg" in cols:
            out["attitude_error_final_deg"] = math.nan if err is None else float(err[-1])
    diag = getattr(traj, "diagnostics", {}) or {}
    if "wall_time_s" in cols:
        out["wall_time_s"] = float(diag.get("wall_time_s", math.nan))
    if "n_steps" in cols:
        out["n_steps"] = int(diag.get("n_steps", -1))
    return {k: out[k] for k in cols}


def _attitude_error_deg(traj: Any, reference: Any) -> np.ndarray | None:
    """``(N,)`` angle [deg] between ``traj.q`` and ``reference.q``, or None without a reference."""
    if reference is None:
        return None
    t, t_ref = np.asarray(traj.t), np.asarray(reference.t)
    if t.shape != t_ref.shape or not np.allclose(t, t_ref, rtol=0.0, atol=1e-9 * max(1.0, t[-1])):
        raise ValueError("reference: must be sampled at the same times as the run")
    return np.degrees(rotation_angle_between(traj.q, reference.q))


def reference_trajectory(scenario: Scenario) -> Trajectory:
    """The reference run of ``scenario`` on its own output times, for the attitude error.

    Torque-free and no prescribed rates: the closed form (``method="exact"``, Jacobi elliptic
    functions, :mod:`propagation.methods.exact`). A torque and no prescribed rates: the
    compiled ``dop853`` (:data:`REFERENCE_METHOD`) at ``rtol = REFERENCE_RTOL``, ``atol =
    REFERENCE_ATOL``. A prescribed rate history: ``rk45`` at ``rtol = atol = REFERENCE_RTOL``
    (no method options). ``ValueError`` when none applies (e.g. a prescribed rate profile that
    ``rk45`` cannot follow).
    """
    torque = scenario.torque_B
    torque_free = torque is None or not np.any(np.asarray(torque))
    if torque_free and scenario.kinematics is None:
        return propagate_scenario(scenario, method="exact", rtol=None, atol=None, options={})
    if scenario.kinematics is None:
        # run_problem on the scenario's Problem: propagate_scenario with these overrides
        # would re-validate a replaced scenario (valid by construction) for the same run.
        return run_problem(
            scenario.to_problem(),
            method=REFERENCE_METHOD,
            rtol=REFERENCE_RTOL,
            atol=REFERENCE_ATOL,
            options={},
        )
    return propagate_scenario(
        scenario, method="rk45", rtol=REFERENCE_RTOL, atol=REFERENCE_RTOL, options={}
    )


def scenario_metrics(
    scenario: Scenario, *, names: Iterable[str] | None = None, max_steps: int | None = None
) -> dict[str, Any]:
    """Propagate ``scenario`` (a :class:`~propagation.scenarios.scenario.Scenario`) and reduce it.

    Returns :func:`trajectory_metrics` for ``names`` (default all) plus ``run_time_s`` (the
    whole run: propagation, reference when an attitude error is asked for, reductions).
    ``max_steps`` is the work limit of both propagations. Raises what the propagation raises
    (``ValueError`` subclasses: a work limit, a method that cannot do the scenario).
    """
    cols = check_metric_names(names)
    start = time.perf_counter()
    traj = propagate_scenario(scenario, max_steps=max_steps)
    reference = None
    if _ATTITUDE & set(cols):
        try:
            reference = reference_trajectory(scenario)
        except ValueError:
            reference = None  # no reference for this scenario: the error columns stay nan
    out = trajectory_metrics(traj, names=cols, reference=reference)
    out["run_time_s"] = time.perf_counter() - start
    return out
