"""The one boundary between our quaternion convention and viser's (docs/conventions.md, "viser").

Our attitude is ``q_BN = [x, y, z, w]`` (scalar last, Hamilton): its active rotation ``R(q)``
maps body components to inertial components, ``v_N = R(q) v_B`` (Vincenzi sec. 1). viser's
scene nodes take ``wxyz`` (scalar first), the rotation ``R_parent_local`` with
``p_parent = R p_local``. The spacecraft is the local frame and the inertial frame is the
parent (the world), so a node showing the body takes ``wxyz = (w, x, y, z)`` of the same ``q``.

:func:`quat_xyzw_to_wxyz` is the only place in the project that reorders quaternion
components for viser; every pose sent to a scene node goes through it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["quat_xyzw_to_wxyz", "wxyz_of"]


def quat_xyzw_to_wxyz(q: ArrayLike) -> NDArray[np.float64]:
    """viser's ``wxyz`` ``(..., 4)`` of our scalar-last ``q = [x, y, z, w]`` ``(..., 4)``.

    For ``q = q_BN`` the result is the body-to-world (local-to-parent) pose of a viser node:
    ``viser.transforms.SO3(wxyz).as_matrix() == R(q) == Rotation.from_quat(q).as_matrix()``.
    ``ValueError`` if the last axis is not of length 4 or a component is not finite.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"q must have shape (..., 4) as [x, y, z, w]; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("q must be finite; got NaN or infinite components")
    # Same rotation, scalar moved to the front: [x, y, z, w] -> [w, x, y, z].
    return np.concatenate([arr[..., 3:], arr[..., :3]], axis=-1)


def wxyz_of(q: Sequence[float]) -> tuple[float, float, float, float]:
    """:func:`quat_xyzw_to_wxyz` for ONE quaternion of plain floats (the per-frame path).

    No checks: the callers pass quaternions the project computed (unit, finite).
    """
    return (float(q[3]), float(q[0]), float(q[1]), float(q[2]))
