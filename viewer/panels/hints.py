"""Tooltips (viser ``hint``) of the panel's controls: what each one means, in which unit.

The table is keyed by the controls' stable labels (:data:`viewer.compute.labels.LABELS` and the
other labels :func:`viewer.panels.gui.build_gui` lays out), so it survives a re-ordering of the
panel. Each control gets its tooltip where it is created, through viser's public ``hint=``
argument of ``gui.add_*`` (``hint=hint_for(label)`` in :mod:`viewer.panels.gui`; the other
panels keep their tooltips beside their labels, e.g. :data:`viewer.panels.exports.EXPORT_HINTS`,
pass them the same way, and the table below merges them).

To give a new control its tooltip, add its label to :data:`HINTS` below (or to its panel's
table) and pass ``hint=`` when you create it. ``tests/test_hints.py`` connects a raw client to
the real app and names every input control that arrives without one.
"""

from __future__ import annotations

from collections.abc import Mapping

from attitude_lab.viewer.compute.labels import LABELS
from attitude_lab.viewer.compute.plots import PLOTS
from attitude_lab.viewer.panels.exports import EXPORT_HINTS
from attitude_lab.viewer.panels.presentation import PRESENTATION_HINTS
from attitude_lab.viewer.panels.reference import REFERENCE_HINTS
from attitude_lab.viewer.panels.results_map import RESULTS_HINTS
from attitude_lab.viewer.scene.views import ELEMENTS

__all__ = ["HINTS", "hint_for", "register_hints"]

_L = LABELS
_AXIS = ("x", "y", "z")

#: Label -> tooltip. Say the quantity, its unit and frame, and what changing it does.
HINTS: dict[str, str] = {
    _L["preset"]: (
        "Built-in scenario to load (inertia, initial state, torque, integrator). "
        "Shows 'edited from ...' after you change a value."
    ),
    _L["upload"]: "Load a scenario TOML file (at most 1 MB); see README 'Scenario files'.",
    **{
        lbl: (
            f"Principal moment of inertia I{i + 1} [kg m^2]. The three must be positive and "
            "satisfy the triangle inequality (I1 + I2 >= I3 for every ordering)."
        )
        for i, lbl in enumerate(_L["moments"])
    },
    **{
        lbl: (
            f"Angle {i + 1} [deg] of the principal axes relative to the body frame B "
            "(Euler angles of the chosen Euler sequence); 0, 0, 0 = principal axes along B."
        )
        for i, lbl in enumerate(_L["axes"])
    },
    _L["mesh_mass"]: "Mass of the spacecraft mesh [kg] for 'Inertia from mesh' (uniform density).",
    _L["mesh_inertia"]: (
        "Replace the inertia by the mesh's mass properties (uniform density, the mass above), "
        "about its centre of mass, in body axes [kg m^2]."
    ),
    **{
        lbl: f"Initial body rate omega_{ax} [deg/s], body frame B components."
        for ax, lbl in zip(_AXIS, _L["rates"], strict=True)
    },
    _L["attitude_input"]: "Give the initial attitude q_BN as Euler angles or as a quaternion.",
    _L["euler_sequence"]: (
        "Euler sequence 'ijk' of the Euler angles: C_BN = Rk(a3) Rj(a2) Ri(a1) (frame "
        "rotations; see docs/conventions.md). Changing it keeps the attitude."
    ),
    **{
        lbl: (
            f"Initial attitude: Euler angle a{i + 1} [deg] of the chosen sequence "
            "(body B relative to inertial N)."
        )
        for i, lbl in enumerate(_L["euler"])
    },
    **{
        lbl: (
            f"Initial attitude quaternion q_BN component {c} [-] (scalar last, Hamilton "
            "product); normalised on use."
        )
        for c, lbl in zip("xyzw", _L["quat"], strict=True)
    },
    **{
        lbl: (
            f"Constant torque M_{ax} [N m], body frame B components (0, 0, 0: torque-free). "
            "Scientific notation, e.g. 1e-3, is accepted."
        )
        for ax, lbl in zip(_AXIS, _L["torque"], strict=True)
    },
    _L["method"]: (
        "Propagator: rk45 / dop853 (compiled Dormand-Prince), scipy-rk45 (reference), "
        "slewing and standard (Patera), exact (torque-free closed form)."
    ),
    _L["rtol"]: "Relative tolerance [-] of the integrator's error control; empty = method default.",
    _L["atol"]: "Absolute tolerance [-] of the integrator's error control; empty = method default.",
    _L["duration"]: "Simulated duration of the run [s] (> 0).",
    _L["step"]: "Output interval [s] between stored samples (> 0, at most the duration).",
    _L["play"]: "Start or pause the animation (simulated time = wall time x speed factor).",
    _L["speed"]: (
        "Playback speed factor [x]: simulated seconds per wall-clock second. A warning says "
        "when the body turns more than ~10 deg per frame (aliasing)."
    ),
    _L["time"]: "Playback time t [s]: drag to scrub (pauses playback).",
    _L["loop"]: "Restart from t = 0 at the end of the run.",
    _L["view"]: "Show the spacecraft, momentum space, or both side by side.",
    _L["camera_frame"]: (
        "Frame the spacecraft view is drawn in: inertial N, body B (the body looks fixed), or "
        "the momentum frame (h_N up)."
    ),
    _L["unwrap"]: "Euler-angle plot: continuous angles (unwrapped) instead of wrapped ranges.",
    _L["screenshot"]: "Download a PNG of the 3D view (1280 x 720).",
    _L["csv"]: (
        "Download the trajectory as CSV: t [s], q_BN (xyzw), omega_B [rad/s], Euler angles "
        "[deg], h_B [N m s], T [J]."
    ),
    _L["toml"]: "Download the current scenario as TOML (reload it with 'Load scenario file').",
    # Display toggles (viewer.scene.views.ELEMENTS).
    ELEMENTS["mesh"]: "Show the spacecraft mesh, posed by q_BN.",
    ELEMENTS["body_axes"]: "Show the body axes x_B, y_B, z_B (red, green, blue).",
    ELEMENTS["inertial_axes"]: "Show the inertial axes x_N, y_N, z_N (grey).",
    ELEMENTS["omega"]: "Show the angular velocity omega (magenta arrow), inertial components.",
    ELEMENTS["h"]: "Show the angular momentum h (orange arrow), inertial components.",
    ELEMENTS["ellipsoid"]: (
        "Show the kinetic-energy ellipsoid h^T I^-1 h = 2 T0 (green), momentum space, body axes."
    ),
    ELEMENTS["sphere"]: "Show the momentum sphere |h| = |h0| (blue), momentum space, body axes.",
    ELEMENTS["path"]: "Show the h_B path (red): the polhode, on the surfaces' intersection.",
    ELEMENTS["separatrices"]: (
        "Show the separatrices (dark green): the polhodes through the intermediate axis that "
        "divide the motions about the minor and the major axis."
    ),
    ELEMENTS["marker"]: "Show the current h_B (yellow marker and red arrow) at the playback time.",
    ELEMENTS["labels"]: "Show the axis labels and the view captions.",
    # Plot toggles: "Show <title>" (viewer.compute.plots.PLOTS).
    **{
        f"Show {spec.title}": f"Show the plot of {spec.title} ({spec.y_label}) against t [s]."
        for spec in PLOTS
    },
    # Poinsot view toggles (viewer.scene.poinsot_view.ELEMENTS), Vincenzi sec. 3 / Poinsot.
    "Poinsot ellipsoid (green)": (
        "Show the Poinsot ellipsoid omega^T I omega = 2T, fixed in the body, rolling on the "
        "invariable plane (inertial frame N)."
    ),
    "Invariable plane (grey)": (
        "Show the invariable plane, normal to h_N at distance 2T/|h| from the centre."
    ),
    "Polhode on the ellipsoid (red)": (
        "Show the polhode: the path of the contact point omega on the ellipsoid (body-fixed)."
    ),
    "Herpolhode on the plane (red)": (
        "Show the herpolhode: the path the contact point traces on the invariable plane."
    ),
    "Contact point ω_N (black)": (
        "Show the contact point omega_N [rad/s, scaled] where the ellipsoid touches the plane."
    ),
    "Body / space cones (blue / violet)": (
        "Axisymmetric body: show the body cone (swept by omega about the symmetry axis) and the "
        "space cone (about h_N) rolling on each other."
    ),
    # The other panels keep their tooltips beside their labels and pass them at creation too
    # (as do viewer.panels.lessons and viewer.server.broadcast, whose tables are not merged:
    # broadcast is imported before the panels).
    **PRESENTATION_HINTS,
    **EXPORT_HINTS,
    **REFERENCE_HINTS,
    **RESULTS_HINTS,
}


def register_hints(hints: Mapping[str, str]) -> None:
    """Add (or replace) tooltips: ``{label: hint}``; each hint must be a non-empty string."""
    for label, text in hints.items():
        if not isinstance(label, str) or not label:
            raise ValueError(f"hint label must be a non-empty string; got {label!r}")
        if not isinstance(text, str) or not text.strip():
            raise ValueError(f"hint for {label!r} must be a non-empty string; got {text!r}")
        HINTS[label] = text


def hint_for(label: str) -> str | None:
    """The tooltip of the control labelled ``label``, or None if the table has none."""
    # The play button shows "Pause" while playing: one hint for both labels.
    if label == LABELS["pause"]:
        label = LABELS["play"]
    return HINTS.get(label)
