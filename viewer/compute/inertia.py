"""Inertia as the GUI edits it: principal moments plus the orientation of the principal axes.

The GUI shows three principal moments ``I1, I2, I3`` [kg m^2] and the attitude of the principal
frame P relative to the body frame B as Euler angles [deg] (sequence ``"123"``, docs/conventions.md:
``C_PB = R3(a3) R2(a2) R1(a1)`` maps body components to principal components). The tensor is
``inertia_B = A diag(I1, I2, I3) A^T`` with ``A = C_PB^T`` (columns: the principal axes in body
components), so zero angles give a diagonal tensor with the moments in the order typed.

Refusals (unphysical input) are ``ValueError`` whose message names the GUI field and the rule;
the session shows it and keeps the last valid state. Mesh inertia (trimesh) lives here too, in
``viewer/``, never in ``propagation/``.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from attitude_lab.propagation.core.conversions import dcm_to_euler, euler_to_dcm
from attitude_lab.propagation.core.dynamics import (
    MAX_INERTIA,
    MIN_INERTIA,
    principal_axes,
    validate_inertia,
)
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MOMENT_LABELS",
    "inertia_from_principal",
    "mesh_inertia",
    "principal_from_inertia",
]

#: GUI labels of the three principal moments (also used in refusal messages).
MOMENT_LABELS = ("I1 [kg m^2]", "I2 [kg m^2]", "I3 [kg m^2]")

#: Relative size of products of inertia below which a tensor counts as diagonal.
_DIAGONAL_RTOL = 1e-12


def inertia_from_principal(
    moments: ArrayLike, axes_euler_deg: ArrayLike = (0.0, 0.0, 0.0)
) -> NDArray[np.float64]:
    """Body inertia (3, 3) [kg m^2] from principal moments (3,) and axes angles (3,) [deg].

    Refuses, with a ``ValueError`` naming the GUI field: a non-finite or non-positive moment
    ("I2 [kg m^2] must be > 0 ..."); moments breaking a triangle inequality of a physical body
    ("I1 + I2 >= I3 ..."); non-finite angles.
    """
    m = np.asarray(moments, dtype=float)
    if m.shape != (3,):
        raise ValueError(f"principal moments must be 3 numbers; got shape {m.shape}")
    for label, value in zip(MOMENT_LABELS, m, strict=True):
        if not np.isfinite(value):
            raise ValueError(f"{label} must be a finite number; got {value}")
        if value <= 0.0:
            raise ValueError(
                f"{label} must be > 0 (a moment of inertia is positive); got {value:g}"
            )
    names = ("I1", "I2", "I3")
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        lhs, rhs = m[a] + m[b], m[k]
        if lhs < rhs * (1.0 - 1e-9):
            raise ValueError(
                f"{names[a]} + {names[b]} >= {names[k]} is required for a physical body "
                f"(triangle inequality); got {m[a]:g} + {m[b]:g} = {lhs:g} < {rhs:g} kg m^2"
            )
    angles = np.asarray(axes_euler_deg, dtype=float)
    if angles.shape != (3,) or not np.all(np.isfinite(angles)):
        raise ValueError("principal-axes angles [deg] must be 3 finite numbers")
    axes = euler_to_dcm(angles, sequence="123", degrees=True).T
    tensor = axes @ np.diag(m) @ axes.T
    return validate_inertia(0.5 * (tensor + tensor.T), name="inertia")


def principal_from_inertia(
    inertia_B: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Moments ``(3,)`` [kg m^2] and axes angles ``(3,)`` [deg] reproducing ``inertia_B`` (3, 3).

    A diagonal tensor keeps its moments in body-axis order with zero angles (what a user who
    typed ``diag(I)`` expects to see). Otherwise the principal axes (eigendecomposition) are
    matched to the body axes they are closest to, and signed to point the same way, so a tensor
    with small products of inertia shows its moments in body order and small angles. Round
    trip: ``inertia_from_principal(*principal_from_inertia(J)) == J`` to rounding.
    """
    tensor = validate_inertia(inertia_B, name="inertia_B")
    off = tensor - np.diag(np.diag(tensor))
    if np.max(np.abs(off)) <= _DIAGONAL_RTOL * np.max(np.abs(tensor)):
        return np.diag(tensor).copy(), np.zeros(3)
    moments, axes = principal_axes(tensor)
    # Assign eigenvector j to body axis k maximising the total alignment |axes[k, j]|.
    best = max(
        itertools.permutations(range(3)),
        key=lambda perm: sum(abs(axes[k, perm[k]]) for k in range(3)),
    )
    axes = axes[:, list(best)]
    moments = moments[list(best)]
    axes = axes * np.where(np.diag(axes) < 0.0, -1.0, 1.0)
    if np.linalg.det(axes) < 0.0:  # keep a proper rotation: flip the least aligned axis
        k = int(np.argmin(np.abs(np.diag(axes))))
        axes[:, k] = -axes[:, k]
    angles = dcm_to_euler(axes.T, sequence="123", degrees=True)
    return moments, np.asarray(angles, dtype=float)


def mesh_inertia(
    mesh: Any, *, mass: float | None = None, density: float | None = None
) -> tuple[NDArray[np.float64], float]:
    """Inertia ``(3, 3)`` [kg m^2] about the centre of mass of a closed trimesh, and its mass [kg].

    Uniform solid of the given total ``mass`` [kg] or ``density`` [kg/m^3] (exactly one), from
    trimesh's mass properties (computed at unit density and scaled: inertia is linear in
    density). The tensor is expressed in the mesh's axes (the body axes of our model).
    ``ValueError`` for a non-positive mass or density, or a mesh without volume.
    """
    if mass is not None and density is None:
        value = float(mass)
    elif density is not None and mass is None:
        value = float(density)
    else:
        raise ValueError("give exactly one of mass [kg] or density [kg/m^3]")
    name = "Mesh mass [kg]" if mass is not None else "Mesh density [kg/m^3]"
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be > 0; got {value:g}")
    volume = float(abs(mesh.volume))
    if not np.isfinite(volume) or volume <= 0.0:
        raise ValueError("the spacecraft mesh encloses no volume; inertia from mesh unavailable")
    # trimesh reports moment_inertia about the centre of mass at its density (default 1).
    unit = np.asarray(mesh.moment_inertia, dtype=float) / float(mesh.density)
    # the inertia is linear in the mass: say which mass (or density) range the mesh allows,
    # rather than let an overflowing or vanishing tensor fail as "mesh inertia must be finite"
    per_unit = float(np.max(np.abs(unit))) * (1.0 / volume if mass is not None else 1.0)
    low, high = MIN_INERTIA / per_unit, MAX_INERTIA / per_unit
    if not low <= value <= high:
        raise ValueError(
            f"{name} must be in [{low:.3g}, {high:.3g}] for this mesh (its moments of inertia "
            f"must lie in [{MIN_INERTIA:g}, {MAX_INERTIA:g}] kg m^2); got {value:g}"
        )
    rho = value / volume if mass is not None else value
    tensor = np.abs(rho) * unit
    if np.linalg.det(tensor) < 0:  # inward-wound mesh: flip the sign of the whole tensor
        tensor = -tensor
    return validate_inertia(0.5 * (tensor + tensor.T), name="mesh inertia"), rho * volume
