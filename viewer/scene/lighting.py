"""The scene's lighting: viser's two default lights without shadows, no environment map, an
ambient fill in its place.

Why (issue 21): viser's defaults are a shadow-casting light split into three cascaded shadow
maps (three extra render passes a frame, and shadow code in every lit shader) plus an HDR
environment map (prefiltered on the GPU when the page loads, sampled by every lit fragment).
In headless Chromium (SwiftShader, software WebGL) those dominated the first frame and each
frame after it; the scene casts no shadow worth seeing (translucent surfaces, a small body
against a white background). What is left is diffuse shading: the two default directional
lights (from above and, dimmer, from below) and an ambient term where the environment map gave
its fill, so the side turned from the key light still shows its colour (Lambert-like; the
materials are rough and non-metallic).

:func:`configure_lighting` is called once on the server's scene when the app starts, so every
page gets the lighting in its first messages, before its first frame: a light added later
would make three.js recompile every lit shader.
"""

from __future__ import annotations

from typing import Any

__all__ = ["AMBIENT_INTENSITY", "configure_lighting"]

#: Ambient light intensity (three.js units; a diffuse surface returns intensity / pi of it):
#: the fill the environment map gave, so a face turned from the key light keeps about 40 % of
#: its colour (chosen by comparing screenshots with viser's defaults).
AMBIENT_INTENSITY = 1.2


def configure_lighting(scene: Any) -> None:
    """Light ``scene`` (viser's ``SceneApi`` of the server: every client gets it)."""
    scene.configure_environment_map(hdri=None)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    scene.add_light_ambient("/lighting/ambient", intensity=AMBIENT_INTENSITY)
