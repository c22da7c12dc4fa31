"""Momentum-space display geometry of a trajectory (Vincenzi sec. 3): what the scene draws.

:func:`prepare_geometry` runs in the tab's compute (a worker process, numpy only); the scene
(:class:`viewer.scene.views.SceneHandles`) sends the :class:`DisplayGeometry` it returns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from attitude_lab.propagation.analysis.polhode import (
    energy_ellipsoid_mesh,
    momentum_sphere_mesh,
    separatrices,
)
from attitude_lab.propagation.core.trajectory import Trajectory
from numpy.typing import NDArray

__all__ = [
    "ARROW_LENGTH",
    "point_beyond",
    "MARKER_RADIUS_RANGE",
    "MOMENTUM_RADIUS",
    "PATH_LIFT",
    "PATH_POINTS",
    "SURFACE_RESOLUTION",
    "DisplayGeometry",
    "prepare_geometry",
]

#: Radius [scene m] that the largest of |h0|, max |h_B| over the run and the ellipsoid's
#: semi-axes is drawn at (so a torque spiral stays inside the framed view).
MOMENTUM_RADIUS = 2.6
#: Length [scene m] of the omega and h arrows at their largest magnitude over the run: longer
#: than the shipped spacecraft (3.44 m to its wing tips), so an arrow along the wings still
#: stands out of them with its head and label (issue 20.4: the Dzhanibekov preset's arrows lay
#: inside the solar wing).
ARROW_LENGTH = 3.9
#: Current-h_B marker radius: this fraction of the path's extent, within [min, max] scene m.
MARKER_FRACTION = 0.06
MARKER_RADIUS_RANGE = (0.02, 0.12)
#: Most points of the h_B path line (a 3D line needs no more to look smooth).
PATH_POINTS = 3000
#: Latitude bands and longitude segments of the ellipsoid and sphere meshes: 3 968 triangles
#: each (6 240 before issue 21). A 5.6 deg chord sags 0.12 % of the radius, far under a pixel
#: on the outline; what sets the count is where the two translucent surfaces cross near the
#: polhode: they meet at a grazing angle there, so the sag moves the drawn crossing a lot, and
#: at 1 520 triangles it showed as a jagged patch inside the path's loop. The mesh is inscribed
#: (its vertices on the surface, its faces inside), so the lifted path (PATH_LIFT) is always
#: outside it.
SURFACE_RESOLUTION = (32, 64)
#: The path is drawn 1.5 % outside its true radius so the translucent surfaces it lies on
#: (it is their intersection) do not hide or tint it.
PATH_LIFT = 1.015


@dataclass(frozen=True)
class DisplayGeometry:
    """Everything the scene needs from one trajectory, computed off the GUI path (worker thread).

    Arrays in scene units (momentum space already multiplied by ``scale``), float32 where they
    go to the browser as they are.
    """

    scale: float  # scene metres per N m s in the momentum view
    ellipsoid: tuple[NDArray[np.float32], NDArray[np.uint32]]
    sphere: tuple[NDArray[np.float32], NDArray[np.uint32]]
    separatrices: NDArray[np.float32]  # (K, 2, 3) segments
    path: NDArray[np.float32]  # (M, 2, 3) segments of the h_B path
    omega_scale: float  # arrow metres per rad/s
    h_scale: float  # arrow metres per N m s
    sphere_first: bool = False  # the sphere lies mostly inside the ellipsoid: draw it first
    marker_radius: float = MARKER_RADIUS_RANGE[1]  # scene m, relative to the path's extent
    prescribed: bool = False  # a prescribed rate history: momentum space does not apply
    path_t: NDArray[np.float64] | None = None  # (M + 1,) times [s] of the path's vertices


def _segments(points: NDArray[np.float64]) -> NDArray[np.float32]:
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


def prepare_geometry(
    traj: Trajectory,
    *,
    mesh_resolution: tuple[int, int] = SURFACE_RESOLUTION,
    prescribed: bool = False,
) -> DisplayGeometry:
    """Momentum-space geometry of ``traj`` (Vincenzi sec. 3): surfaces of the initial state.

    The ellipsoid ``h^T I^-1 h = 2 T0`` and sphere ``|h| = |h0|`` are built by
    :mod:`propagation.analysis.polhode` in principal axes and returned in body axes; under torque
    they
    remain those of the initial state and the path leaves them (Vincenzi Fig. 8). The scale
    fits the largest of them and of ``max |h_B|`` into :data:`MOMENTUM_RADIUS`. ``prescribed``:
    the rates are a prescribed history (Patera's kinematics), not torque-free dynamics, so the
    scene says the view does not apply instead of drawing the surfaces.
    """
    h_B = traj.h_B
    T0 = float(traj.T[0])
    h0 = float(traj.h_norm[0])
    inertia = traj.inertia_B
    moments = np.linalg.eigvalsh(inertia)
    semi_max = float(np.sqrt(2.0 * T0 * moments[-1])) if T0 > 0 else h0
    reach = max(h0, semi_max, float(np.max(traj.h_norm)))
    scale = MOMENTUM_RADIUS / reach if reach > 0 else 1.0
    n_lat, n_lon = mesh_resolution
    if T0 > 0 and h0 > 0:
        ev, ef = energy_ellipsoid_mesh(inertia, T0, n_lat=n_lat, n_lon=n_lon)
        sv, sf = momentum_sphere_mesh(h0, n_lat=n_lat, n_lon=n_lon)
        seps = separatrices(inertia, T0)
    else:  # a body at rest: nothing to draw in momentum space
        ev, ef = np.zeros((3, 3)), np.array([[0, 1, 2]])
        sv, sf = ev, ef
        seps = []
    sep_segments = (
        np.concatenate([_segments(c * scale) for c in seps])
        if seps
        else np.zeros((1, 2, 3), np.float32)
    )
    stride = max(1, int(np.ceil(h_B.shape[0] / PATH_POINTS)))
    path_pts = h_B[::stride]
    path_t = traj.t[::stride]
    if (h_B.shape[0] - 1) % stride:
        path_pts = np.vstack([path_pts, h_B[-1:]])
        path_t = np.concatenate([path_t, traj.t[-1:]])
    w_max = float(np.max(np.linalg.norm(traj.omega_B, axis=-1)))
    h_max = float(np.max(traj.h_norm))
    # Transparent meshes at one origin are drawn in creation order, each writing depth: a
    # surface drawn after one that encloses it is hidden. Draw the inner one first.
    sphere_first = False
    if T0 > 0 and h0 > 0:
        inv = np.linalg.inv(inertia)
        inside = np.einsum("ni,ij,nj->n", sv, inv, sv) < 2.0 * T0
        sphere_first = bool(np.mean(inside) > 0.5)
    extent = float(np.max(np.ptp(path_pts, axis=0))) * scale if path_pts.shape[0] > 1 else 0.0
    lo, hi = MARKER_RADIUS_RANGE
    return DisplayGeometry(
        scale=scale,
        ellipsoid=((ev * scale).astype(np.float32), ef.astype(np.uint32)),
        sphere=((sv * scale).astype(np.float32), sf.astype(np.uint32)),
        separatrices=sep_segments,
        path=_segments(path_pts * scale * PATH_LIFT)
        if path_pts.shape[0] > 1
        else np.zeros((1, 2, 3), np.float32),
        omega_scale=ARROW_LENGTH / w_max if w_max > 0 else 0.0,
        h_scale=ARROW_LENGTH / h_max if h_max > 0 else 0.0,
        sphere_first=sphere_first,
        marker_radius=float(np.clip(MARKER_FRACTION * extent, lo, hi)),
        prescribed=bool(prescribed),
        path_t=np.asarray(path_t, dtype=np.float64) if path_pts.shape[0] > 1 else None,
    )


def point_beyond(tip: Sequence[float], gap: float) -> tuple[float, float, float]:
    """The point ``gap`` [scene m] past ``tip`` (3,) along the segment from the origin: where
    an arrow's label goes. The origin itself for a zero ``tip``. Plain floats (per frame)."""
    x, y, z = (float(c) for c in tip)
    n = math.sqrt(x * x + y * y + z * z)
    k = 1.0 + gap / n if n > 0.0 else 0.0
    return (x * k, y * k, z * k)
