"""Patera's transformations ``R(axis, angle)`` as our quaternions: the one frame/sign mapping.

R. P. Patera, "Attitude Propagation Using Slewing and Rotational Transformations of a Single
Axis" (docs/references.md) writes rotations ``R(n, a)`` and products of them, in two readings:

* Sections 3-7 reference **body to inertial** (said with Patera eq. 18): ``R(n, a)`` is the
  active right-handed rotation by ``a`` about ``n`` (body components),
  ``quat_from_axis_angle(n, a)`` (:data:`BODY_TO_INERTIAL`);
* Section 2 (Patera eqs. 1-11) and the increments of Section 6 (Patera eqs. 75-76) reference
  **inertial to body**: ``R(n, a)`` is the frame (passive) rotation, whose active matrix is
  ``R_active(n, -a)``: ``quat_from_axis_angle(n, -a)`` (:data:`INERTIAL_TO_BODY`).

Products are read in the written order, ``X Y`` is ``q_X ⊗ q_Y``. The derivation of the
mapping, and the tests that settle it, are in :mod:`propagation.methods.slewing` ("Frames and
signs").
Both the slewing method and the standard method (:mod:`propagation.methods.standard`) build their
rotations here and nowhere else. Conventions: docs/conventions.md (``q = [x, y, z, w]``,
scalar last).
"""

from __future__ import annotations

import numpy as np
from attitude_lab.propagation.core.quaternion import (
    quat_from_axis_angle,
    quat_from_rotvec,
    quat_multiply,
)
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BODY_TO_INERTIAL",
    "INERTIAL_TO_BODY",
    "check_reference",
    "paper_product",
    "paper_rotation",
]

#: Sections 3-7: the paper's ``R(n, a)`` is the active rotation (body to inertial, eq. 18).
BODY_TO_INERTIAL = "body_to_inertial"
#: Section 2 and eqs. 75-76 of Section 6: ``R(n, a)`` is the frame rotation (inertial to body).
INERTIAL_TO_BODY = "inertial_to_body"


def check_reference(reference: str) -> float:
    """The sign of the angle for ``reference`` (+1 body to inertial, -1 inertial to body).

    ``ValueError`` naming ``reference`` and the two accepted values otherwise.
    """
    if reference == BODY_TO_INERTIAL:
        return 1.0
    if reference == INERTIAL_TO_BODY:
        return -1.0
    raise ValueError(
        f"reference must be '{BODY_TO_INERTIAL}' or '{INERTIAL_TO_BODY}'; got {reference!r}"
    )


def paper_rotation(
    axis: ArrayLike, angle: ArrayLike | None = None, *, reference: str = BODY_TO_INERTIAL
) -> NDArray[np.float64]:
    """Our quaternion ``(..., 4)`` of the paper's transformation ``R(axis, angle)``.

    ``reference=BODY_TO_INERTIAL`` (Sections 3-7): the active rotation by ``angle`` [rad] about
    ``axis`` ``(..., 3)`` (body components, normalised here): ``quat_from_axis_angle(axis,
    angle)``. ``reference=INERTIAL_TO_BODY`` (Section 2, Patera eqs. 75-76): the frame
    rotation, whose active matrix is ``R(axis, -angle)``: ``quat_from_axis_angle(axis, -angle)``.
    With ``angle=None``, ``axis`` is a rotation vector ``(..., 3)``: the paper's
    ``R(ΔΘ, ΔΘ)`` of Patera eqs. 75 and 81 (rotation by ``|ΔΘ|`` about ``ΔΘ``; zero gives the
    identity). For Sections 3-7 ``q(T) = q(0) ⊗ q_U``.
    """
    sign = check_reference(reference)
    if angle is None:
        return quat_from_rotvec(sign * np.asarray(axis, dtype=float))
    return quat_from_axis_angle(axis, sign * np.asarray(angle, dtype=float))


def paper_product(*quats: ArrayLike) -> NDArray[np.float64]:
    """The paper's product ``X Y Z ...`` in written order, as ``q_X ⊗ q_Y ⊗ ...`` ``(..., 4)``."""
    out = np.asarray(quats[0], dtype=float)
    for q in quats[1:]:
        out = quat_multiply(out, q)
    return out
