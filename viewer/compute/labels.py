"""The stable labels of a tab's controls: one text per control (the browser tests' contract).

Pure data: the settings parser (:mod:`viewer.compute.settings`) names a refused field by its
label, and :func:`viewer.panels.gui.build_gui` creates the controls with them. Units are in
the labels: rates in deg/s, angles in deg, inertia in kg m^2, torque in N m, times in s.
"""

from __future__ import annotations

from typing import TypedDict

__all__ = ["LABELS", "Labels"]

Labels3 = tuple[str, str, str]


class Labels(TypedDict):
    """Labels of :data:`LABELS`: one text per control, a tuple per group of components."""

    preset: str
    upload: str
    moments: Labels3
    axes: Labels3
    mesh_mass: str
    mesh_inertia: str
    rates: Labels3
    attitude_input: str
    euler_sequence: str
    euler: Labels3
    quat: tuple[str, str, str, str]
    torque: Labels3
    method: str
    rtol: str
    atol: str
    duration: str
    step: str
    play: str
    pause: str
    speed: str
    time: str
    loop: str
    view: str
    camera_frame: str
    unwrap: str
    screenshot: str
    csv: str
    toml: str


#: Stable labels of the key controls (the browser tests' contract).
LABELS: Labels = {
    "preset": "Preset",
    "upload": "Load scenario file",
    "moments": ("I1 [kg m^2]", "I2 [kg m^2]", "I3 [kg m^2]"),
    "axes": ("Axes a1 [deg]", "Axes a2 [deg]", "Axes a3 [deg]"),
    "mesh_mass": "Mesh mass [kg]",
    "mesh_inertia": "Inertia from mesh",
    "rates": ("ωx [deg/s]", "ωy [deg/s]", "ωz [deg/s]"),
    "attitude_input": "Attitude input",
    "euler_sequence": "Euler sequence",
    "euler": ("Euler a1 [deg]", "Euler a2 [deg]", "Euler a3 [deg]"),
    "quat": ("qx", "qy", "qz", "qw"),
    "torque": ("Mx [N m]", "My [N m]", "Mz [N m]"),
    "method": "Method",
    "rtol": "rtol",
    "atol": "atol",
    "duration": "Duration [s]",
    "step": "Output step [s]",
    "play": "Play",
    "pause": "Pause",
    "speed": "Speed factor [x]",
    "time": "Time [s]",
    "loop": "Loop",
    "view": "View",
    "camera_frame": "Camera frame",
    "unwrap": "Unwrap Euler angles",
    "screenshot": "Screenshot (PNG)",
    "csv": "Download trajectory (CSV)",
    "toml": "Download scenario (TOML)",
}
