"""A frame of the offline tools: the scenario it shows, its caption, its colours composited.

Pure helpers (numpy; Pillow for the caption) shared by the screenshot, video and lesson page
tools and by the tab's video export.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, Scenario, load_scenario

__all__ = ["add_caption", "caption_text", "flatten_rgba", "resolve_scenario", "trajectory_caption"]


def resolve_scenario(scenario: Any) -> Scenario:
    """``scenario`` as a :class:`Scenario`: itself, a preset name or a TOML path (``None``: the
    default preset); else ``ValueError``."""
    if scenario is None:
        return load_scenario(DEFAULT_PRESET)
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | os.PathLike):
        return load_scenario(scenario)
    raise ValueError(
        f"scenario must be a Scenario, a preset name or a TOML path; got {type(scenario).__name__}"
    )


def flatten_rgba(
    frame: np.ndarray, background: tuple[int, int, int] = (255, 255, 255)
) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of an RGB or RGBA frame, alpha-composited over ``background``."""
    frame = np.asarray(frame)
    if frame.shape[-1] == 3:
        return frame.astype(np.uint8, copy=False)
    rgb = frame[..., :3].astype(np.float64)
    alpha = frame[..., 3:4].astype(np.float64) / 255.0
    # The PNG transport carries straight (not premultiplied) alpha: checked against the JPEG
    # transport of the same frame, which the browser composites over the white page.
    out = rgb * alpha + np.asarray(background, dtype=np.float64) * (1.0 - alpha)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def caption_text(scenario_name: str, method: str, t: float, T: float, h_norm: float) -> str:
    """The caption line of a frame: scenario, method, time [s], kinetic energy ``T`` [J] and
    ``|h|`` [N m s] (shown to 6 significant digits: their variation is the run's quality)."""
    return (
        f"{scenario_name}   method {method}   t = {t:.2f} s   "
        f"T = {T:.6g} J   |h| = {h_norm:.6g} N m s"
    )


def trajectory_caption(scenario_name: str, traj: Any, t: float) -> str:
    """:func:`caption_text` of ``traj`` (a :class:`~propagation.core.trajectory.Trajectory`) at
    time ``t`` [s], ``T`` and ``|h|`` linearly interpolated between samples."""
    T = float(np.interp(t, traj.t, traj.T))
    h = float(np.interp(t, traj.t, traj.h_norm))
    return caption_text(scenario_name, traj.method, float(t), T, h)


def add_caption(rgb: np.ndarray, text: str, *, size_px: int = 0) -> np.ndarray:
    """``(H, W, 3)`` uint8 copy of ``rgb`` with ``text`` on a white band in the lower left."""
    from PIL import Image, ImageDraw, ImageFont  # optional heavy: a captioned frame only

    h = rgb.shape[0]
    size = size_px or max(12, h // 40)
    image = Image.fromarray(np.ascontiguousarray(rgb[..., :3]))
    draw = ImageDraw.Draw(image)
    w = rgb.shape[1]
    try:
        font = ImageFont.load_default(size=size)
        x0, y0, x1, y1 = draw.textbbox((0, 0), text, font=font)
        if x1 - x0 > 0.96 * w and not size_px:  # a narrow frame: shrink the text to fit
            size = max(6, int(size * 0.96 * w / (x1 - x0)))
            font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed-size bitmap font
        font = ImageFont.load_default()
    pad = max(4, size // 3)
    x0, y0, x1, y1 = draw.textbbox((0, 0), text, font=font)
    top = h - (y1 - y0) - 3 * pad
    draw.rectangle([0, top, (x1 - x0) + 3 * pad, h], fill=(255, 255, 255))
    draw.text((pad - x0 + pad // 2, top + pad - y0), text, fill=(20, 20, 20), font=font)
    return np.asarray(image)
