"""The GUI panel of one browser tab: every control, built with ``client.gui`` (per-tab state).

:class:`GuiHandles` holds the handles; :func:`build_gui` creates them with the stable labels
listed in :data:`LABELS` (browser tests find controls by these texts). Units are in the
labels: rates in deg/s, angles in deg, inertia in kg m^2, torque in N m, times in s.
Callbacks are wired by :mod:`viewer.tab.session` and values shown and read by
:mod:`viewer.panels.controls`; this module only lays the panel out.

The panel is docked on the right edge, so the 3D canvas is the area it leaves free and the
session frames the views in it. Values that can be very small or very large (torques,
tolerances, duration, step, mass, quaternion components) are text fields that the session
parses, scientific notation included: viser's number boxes drop the ``e`` of ``1e-3``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from attitude_lab.propagation.core.conversions import EULER_SEQUENCES
from attitude_lab.viewer.compute.labels import LABELS, Labels
from attitude_lab.viewer.compute.plots import PLOTS
from attitude_lab.viewer.panels.exports import add_exports_panel
from attitude_lab.viewer.panels.hints import hint_for
from attitude_lab.viewer.panels.lessons import add_dissipation_panel, add_lesson_panel
from attitude_lab.viewer.panels.presentation import add_presentation_panel
from attitude_lab.viewer.panels.readouts import add_readout_panels
from attitude_lab.viewer.panels.reference import add_reference_panel
from attitude_lab.viewer.panels.results_map import add_results_panel
from attitude_lab.viewer.scene.views import CAMERA_FRAMES, ELEMENTS, VIEWS

__all__ = ["LABELS", "GuiHandles", "Labels", "build_gui"]


@dataclass
class GuiHandles:
    """Handles of one tab's controls (viser ``Gui*Handle`` objects)."""

    status: Any
    progress: Any
    play: Any
    speed: Any
    time: Any
    loop: Any
    time_readout: Any
    view: Any
    camera_frame: Any
    preset: Any
    upload: Any
    moments: tuple[Any, Any, Any]
    axes: tuple[Any, Any, Any]
    tensor_readout: Any
    mesh_mass: Any
    mesh_inertia: Any
    rates: tuple[Any, Any, Any]
    attitude_input: Any
    euler_sequence: Any
    euler: tuple[Any, Any, Any]
    quat: tuple[Any, Any, Any, Any]
    attitude_note: Any
    torque: tuple[Any, Any, Any]
    method: Any
    rtol: Any
    atol: Any
    duration: Any
    step: Any
    display: dict[str, Any]
    plot_toggles: dict[str, Any]
    unwrap: Any
    plots: dict[str, Any]
    diagnostics: Any
    screenshot: Any
    csv: Any
    toml: Any
    extra: dict[str, Any] = field(default_factory=dict)


def _slider(gui: Any, label: str, lo: float, hi: float, value: float, step: float) -> Any:
    value = min(max(value, lo), hi)
    return gui.add_slider(
        label, min=lo, max=hi, step=step, initial_value=value, hint=hint_for(label)
    )


def build_gui(
    gui: Any,
    *,
    presets: list[str],
    methods: list[str],
    preset: str | None,
    uplot: Any,
) -> GuiHandles:
    """Lay out the panel on ``gui`` (a client's ``GuiApi``); values are filled by the session.

    ``uplot`` is a callable ``(gui, spec) -> handle`` that adds one plot (see
    :func:`viewer.panels.plots.add_plot`), so this module stays free of plot data.
    """
    gui.set_panel_label("Attitude Lab")
    main_panel = getattr(gui, "main_panel", None)
    if main_panel is not None:  # the canvas then takes the width the panel leaves free
        main_panel.dock_right()
    status = gui.add_markdown("Starting…")
    progress = gui.add_progress_bar(0.0, visible=False, animated=True)
    with gui.add_folder("Playback"):
        play = gui.add_button(LABELS["pause"], icon="player-pause", hint=hint_for(LABELS["pause"]))
        speed = _slider(gui, LABELS["speed"], 0.1, 100.0, 1.0, 0.1)
        time = _slider(gui, LABELS["time"], 0.0, 1.0, 0.0, 0.01)
        loop = gui.add_checkbox(LABELS["loop"], True, hint=hint_for(LABELS["loop"]))
        time_readout = gui.add_markdown("t = 0 s")
    with gui.add_folder("View"):
        view = gui.add_dropdown(
            LABELS["view"], VIEWS, initial_value="both", hint=hint_for(LABELS["view"])
        )
        camera_frame = gui.add_dropdown(
            LABELS["camera_frame"],
            CAMERA_FRAMES,
            initial_value="inertial",
            hint=hint_for(LABELS["camera_frame"]),
        )
    presentation = add_presentation_panel(
        gui
    )  # presenter, theme, trail (viewer.panels.presentation)
    with gui.add_folder("Scenario"):
        options = presets if preset is None or preset in presets else [preset, *presets]
        preset_h = gui.add_dropdown(
            LABELS["preset"],
            options,
            initial_value=preset if preset in options else options[0],
            hint=hint_for(LABELS["preset"]),
        )
        upload = gui.add_upload_button(
            LABELS["upload"],
            icon="upload",
            mime_type=".toml,text/*",
            hint=hint_for(LABELS["upload"]),
        )
    lessons = add_lesson_panel(gui)  # the preset's lesson (viewer.panels.lessons)
    with gui.add_folder("Inertia"):
        moments = tuple(_slider(gui, lbl, 0.0, 1.0, 0.5, 0.001) for lbl in LABELS["moments"])
        axes = tuple(_slider(gui, lbl, -180.0, 180.0, 0.0, 0.01) for lbl in LABELS["axes"])
        tensor_readout = gui.add_markdown("")
        mesh_mass = gui.add_text(LABELS["mesh_mass"], "500", hint=hint_for(LABELS["mesh_mass"]))
        mesh_inertia = gui.add_button(
            LABELS["mesh_inertia"], icon="cube", hint=hint_for(LABELS["mesh_inertia"])
        )
    with gui.add_folder("Initial state"):
        rates = tuple(_slider(gui, lbl, -30.0, 30.0, 0.0, 0.01) for lbl in LABELS["rates"])
        attitude_input = gui.add_dropdown(
            LABELS["attitude_input"],
            ("Euler angles", "Quaternion"),
            initial_value="Euler angles",
            hint=hint_for(LABELS["attitude_input"]),
        )
        euler_sequence = gui.add_dropdown(
            LABELS["euler_sequence"],
            EULER_SEQUENCES,
            initial_value="123",
            hint=hint_for(LABELS["euler_sequence"]),
        )
        euler = tuple(_slider(gui, lbl, -180.0, 180.0, 0.0, 0.01) for lbl in LABELS["euler"])
        quat = tuple(
            gui.add_text(lbl, "0" if lbl != "qw" else "1", visible=False, hint=hint_for(lbl))
            for lbl in LABELS["quat"]
        )
        attitude_note = gui.add_markdown("")
    with gui.add_folder("Torque"):
        torque = tuple(gui.add_text(lbl, "0", hint=hint_for(lbl)) for lbl in LABELS["torque"])
    add_dissipation_panel(gui, lessons)  # [dissipation] rate (viewer.panels.lessons)
    with gui.add_folder("Integrator"):
        method = gui.add_dropdown(
            LABELS["method"], methods, initial_value=methods[0], hint=hint_for(LABELS["method"])
        )
        rtol = gui.add_text(LABELS["rtol"], "", hint=hint_for(LABELS["rtol"]))
        atol = gui.add_text(LABELS["atol"], "", hint=hint_for(LABELS["atol"]))
        duration = gui.add_text(LABELS["duration"], "100", hint=hint_for(LABELS["duration"]))
        step = gui.add_text(LABELS["step"], "0.1", hint=hint_for(LABELS["step"]))
    reference = add_reference_panel(
        gui
    )  # reference ghost and error plots (viewer.panels.reference)
    with gui.add_folder("Display", expand_by_default=False):
        display = {
            key: gui.add_checkbox(label, True, hint=hint_for(label))
            for key, label in ELEMENTS.items()
        }
    with gui.add_folder("Plots"):
        default_on = {"omega", "h", "conservation"}
        plot_toggles = {
            spec.key: gui.add_checkbox(
                f"Show {spec.title}",
                spec.key in default_on,
                hint=hint_for(f"Show {spec.title}"),
            )
            for spec in PLOTS
        }
        unwrap = gui.add_checkbox(LABELS["unwrap"], True, hint=hint_for(LABELS["unwrap"]))
        plots = {spec.key: uplot(gui, spec) for spec in PLOTS}
    readouts = add_readout_panels(gui)  # Physics, Conventions folders (viewer.panels.readouts)
    with gui.add_folder("Diagnostics"):
        diagnostics = gui.add_markdown("")
    with gui.add_folder("Export"):
        screenshot = gui.add_button(
            LABELS["screenshot"], icon="camera", hint=hint_for(LABELS["screenshot"])
        )
        csv = gui.add_button(LABELS["csv"], icon="table", hint=hint_for(LABELS["csv"]))
        toml = gui.add_button(LABELS["toml"], icon="file-text", hint=hint_for(LABELS["toml"]))
        exports = add_exports_panel(gui)  # AEM, lesson page, video (viewer.panels.exports)
    results_map = add_results_panel(gui)  # Sweep results folder (viewer.panels.results_map)
    return GuiHandles(
        status=status,
        progress=progress,
        play=play,
        speed=speed,
        time=time,
        loop=loop,
        time_readout=time_readout,
        view=view,
        camera_frame=camera_frame,
        preset=preset_h,
        upload=upload,
        moments=moments,
        axes=axes,
        tensor_readout=tensor_readout,
        mesh_mass=mesh_mass,
        mesh_inertia=mesh_inertia,
        rates=rates,
        attitude_input=attitude_input,
        euler_sequence=euler_sequence,
        euler=euler,
        quat=quat,
        attitude_note=attitude_note,
        torque=torque,
        method=method,
        rtol=rtol,
        atol=atol,
        duration=duration,
        step=step,
        display=display,
        plot_toggles=plot_toggles,
        unwrap=unwrap,
        plots=plots,
        diagnostics=diagnostics,
        screenshot=screenshot,
        csv=csv,
        toml=toml,
        extra={
            "reference": reference,
            "exports": exports,
            "results_map": results_map,
            "readouts": readouts,
            "presentation": presentation,
            "lessons": lessons,
        },
    )
