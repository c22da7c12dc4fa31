"""Default tolerances of "rk45" on a seeded random family of torque-free bodies (issue 8 sec. 4).

Oracles: Vincenzi's published conservation figures (sec. 3: 1.72e-8 % for ``T`` and
6.74e-9 % for ``|h|`` over 1000 s), which every body must beat by at least 10x at the
defaults, and the independent closed form ``"exact"`` (Jacobi elliptic functions,
tests/test_exact.py), which the attitude must match within 1e-8 rad.

The family: principal moments uniform in [1, 100] kg m^2 that satisfy the triangle inequality,
random principal axes (so the tensors have products of inertia), random initial attitudes,
rate magnitudes log-uniform in [0.01, 1] rad/s in random directions, 1000 s, output steps of
0.1 s and 1 s alternately.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.quaternion import quat_conjugate, quat_multiply
from attitude_lab.propagation.methods.exact import classify_motion
from attitude_lab.propagation.methods.rk45 import DEFAULT_ATOL, DEFAULT_RTOL
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

#: Vincenzi sec. 3, torque-free validation case: percent variations over 1000 s.
VINCENZI_T_PERCENT = 1.72e-8
VINCENZI_H_PERCENT = 6.74e-9
MARGIN = 10.0
ATTITUDE_BAR = 1e-8  # rad, against "exact"
DURATION = 1000.0
N_BODIES = 200
SEED = 20261214


def _angle(q1: NDArray, q2: NDArray) -> NDArray:
    """Rotation angle [rad] between attitudes ``(N, 4)`` (atan2 form, sign-blind)."""
    r = quat_multiply(quat_conjugate(q1), q2)
    return 2.0 * np.arctan2(np.linalg.norm(r[:, :3], axis=-1), np.abs(r[:, 3]))


def family(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    bodies: list[dict] = []
    while len(bodies) < n:
        moments = np.sort(rng.uniform(1.0, 100.0, 3))
        if moments[2] > moments[0] + moments[1]:
            continue  # not a rigid body
        axes = Rotation.random(random_state=rng).as_matrix()
        inertia = axes @ np.diag(moments) @ axes.T
        direction = rng.normal(size=3)
        rate = 10.0 ** rng.uniform(-2.0, 0.0)
        bodies.append(
            {
                "inertia_B": 0.5 * (inertia + inertia.T),
                "omega0_B": rate * direction / np.linalg.norm(direction),
                "q0": Rotation.random(random_state=rng).as_quat(),
                "duration": DURATION,
                "step": (0.1, 1.0)[len(bodies) % 2],
            }
        )
    return bodies


def _check(case: dict) -> dict:
    """Figures of one case at the default tolerances: the ratios to Vincenzi's and the error."""
    traj = propagate(method="rk45", **case)
    exact = propagate(method="exact", **case)
    d = traj.diagnostics
    return {
        "x_T": VINCENZI_T_PERCENT / max(d["percent_variation_T"], 1e-300),
        "x_h": VINCENZI_H_PERCENT / max(d["percent_variation_h"], 1e-300),
        "error": float(np.max(_angle(traj.q, exact.q))),
        "steps": d["n_steps"],
        "rtol": d["rtol"],
        "atol": d["atol"],
    }


@pytest.mark.slow  # ~4 s alone
def test_published_random_family_beats_vincenzi_10x_at_defaults():
    bodies = family(N_BODIES, SEED)
    rates = [np.linalg.norm(b["omega0_B"]) for b in bodies]
    assert min(rates) < 0.02 and max(rates) > 0.5  # the family spans the rate range
    failures = []
    worst = {"x_T": np.inf, "x_h": np.inf, "error": 0.0}
    for i, body in enumerate(bodies):
        r = _check(body)
        assert (r["rtol"], r["atol"]) == (DEFAULT_RTOL, DEFAULT_ATOL)
        worst = {
            "x_T": min(worst["x_T"], r["x_T"]),
            "x_h": min(worst["x_h"], r["x_h"]),
            "error": max(worst["error"], r["error"]),
        }
        if r["x_T"] < MARGIN or r["x_h"] < MARGIN or r["error"] > ATTITUDE_BAR:
            failures.append((i, r))
    assert not failures, (failures, worst)


@pytest.mark.parametrize(
    ("name", "inertia", "omega0"),
    [
        # The bodies issue 8 names as beating the figures only 1-4x at the old 1e-12 defaults.
        ("near separatrix", [10.0, 20.0, 30.0], [0.02, 0.5, 0.02]),
        ("fast major-axis spin", [10.0, 20.0, 30.0], [1e-3, 2e-3, 1.0]),
        ("fast minor-axis spin", [10.0, 20.0, 30.0], [1.0, 2e-3, 1e-3]),
        ("oblate axisymmetric", [10.0, 10.0, 15.0], [0.5, 0.0, 0.8]),
        ("prolate axisymmetric", [10.0, 10.0, 3.0], [0.5, 0.2, 0.8]),
        ("slender", [2.0, 50.0, 51.0], [0.3, 0.4, -0.5]),
    ],
)
def test_published_named_bodies_beat_vincenzi_10x_at_defaults(name, inertia, omega0):
    q0 = np.array([0.1, -0.3, 0.2, 0.9]) / np.linalg.norm([0.1, -0.3, 0.2, 0.9])
    case = {
        "inertia_B": np.diag(inertia),
        "omega0_B": np.array(omega0),
        "q0": q0,
        "duration": DURATION,
        "step": 0.1,
    }
    if name == "near separatrix":  # h^2 close to 2 T I2: elliptic parameter 1 - m = 3.2e-3
        assert classify_motion(case["inertia_B"], case["omega0_B"])["one_minus_m"] < 0.01
    r = _check(case)
    assert r["x_T"] >= MARGIN and r["x_h"] >= MARGIN, r
    assert r["error"] < ATTITUDE_BAR, r


def test_invariant_old_defaults_fail_the_family():
    # The bar is not met by construction: the previous defaults (rtol = atol = 1e-12) miss it
    # on the same family, so the test above does measure the choice of tolerances.
    bodies = family(N_BODIES, SEED)
    worst = np.inf
    for body in bodies[:20]:
        traj = propagate(method="rk45", rtol=1e-12, atol=1e-12, **body)
        d = traj.diagnostics
        worst = min(
            worst,
            VINCENZI_T_PERCENT / d["percent_variation_T"],
            VINCENZI_H_PERCENT / d["percent_variation_h"],
        )
    assert worst < MARGIN
