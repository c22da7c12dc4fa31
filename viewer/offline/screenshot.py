"""Headless screenshots of the app: the real WebGL frame rendered by Chromium, saved as PNG.

:func:`take_screenshot` starts a :class:`viewer.app.ViewerApp` on a free 127.0.0.1 port, opens
the app in headless Chromium (Playwright, :mod:`viewer.offline.browser`), waits for the browser's
session and its scene, sets the view and the time, and asks the browser for a render of its
canvas (``ClientHandle.get_render``: three.js draws the frame with the session's camera, without
the GUI panel). Everything it started is stopped again, also on error. The ``attitude
screenshot`` command calls it.
"""

from __future__ import annotations

import contextlib
import io
import os
import time as _time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from attitude_lab.propagation.io import atomic_path
from attitude_lab.viewer.app import ViewerApp
from attitude_lab.viewer.offline.browser import launch_browser, require_chromium, start_playwright
from attitude_lab.viewer.offline.encode import MAX_SIDE
from attitude_lab.viewer.offline.frames import (
    add_caption,
    flatten_rgba,
    resolve_scenario,
    trajectory_caption,
)
from attitude_lab.viewer.server.security import render

if TYPE_CHECKING:
    from attitude_lab.propagation.scenarios.scenario import Scenario

__all__ = [
    "VIEWS",
    "Renderer",
    "render_to_png",
    "rendering_session",
    "take_screenshot",
]

VIEWS = ("spacecraft", "momentum", "both", "poinsot")  # poinsot: viewer.scene.poinsot_view
_HOST = "127.0.0.1"


def _scenario_duration(scenario: Scenario) -> float:
    return float(scenario.duration)


def _validate(
    scenario: Scenario,
    *,
    time: float,
    out: str | os.PathLike[str],
    width: int,
    height: int,
    view: str,
    timeout: float,
) -> Path:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be an integer number of pixels; got {value!r}")
        if not 0 < value <= MAX_SIDE:
            raise ValueError(f"{name} must be in 1..{MAX_SIDE} px; got {value}")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    try:
        t = float(time)
    except (TypeError, ValueError):
        raise ValueError(f"time must be a number of seconds; got {time!r}") from None
    duration = _scenario_duration(scenario)
    if not (np.isfinite(t) and 0.0 <= t <= duration):
        raise ValueError(f"time must be within [0, duration] = [0, {duration:g}] s; got {time!r}")
    try:
        timeout_s = float(timeout)
    except (TypeError, ValueError):
        raise ValueError(f"timeout must be a positive number of seconds; got {timeout!r}") from None
    if not (np.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout must be a positive number of seconds; got {timeout!r}")
    path = Path(out)
    if path.suffix.lower() != ".png":
        raise ValueError(f"out must be a .png file; got {str(path)!r}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"out: output directory does not exist: {str(parent)!r}")
    return path


def render_to_png(image: np.ndarray, out: str | os.PathLike[str]) -> Path:
    """Write an ``(H, W, 3|4)`` uint8 frame to ``out`` as PNG, atomically.

    An RGBA frame (viser's PNG transport leaves the background transparent) is composited over
    white, the page's background, so the file shows what the browser shows.
    """
    import imageio.v3 as iio  # optional heavy (the PNG writer): imported by a screenshot only

    frame = np.asarray(image)
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3|4); got {frame.shape}")
    frame = flatten_rgba(frame)
    with atomic_path(out) as tmp:
        iio.imwrite(tmp, frame, extension=".png")
    return Path(out)


def _remaining(deadline: float, what: str) -> float:
    left = deadline - _time.monotonic()
    if left <= 0:
        raise TimeoutError(f"screenshot timed out before {what}")
    return left


def take_screenshot(
    scenario: Scenario | str | os.PathLike[str] | None,
    *,
    time: float,
    out: str | os.PathLike[str],
    width: int = 1280,
    height: int = 720,
    view: str = "both",
    timeout: float = 60.0,
    caption: bool = False,
    verbose: bool = False,
) -> Path:
    """Render ``scenario`` at ``time`` [s] in headless Chromium and write a PNG to ``out``.

    The views are framed for the ``width`` x ``height`` frame as in the app (the render has no
    panel, so the whole frame is the free area). ``caption``: write the scenario's name, the
    method, the time, ``T`` and ``|h|`` (:func:`caption_text`) in the lower left corner.
    ``verbose``: let the viser server print its own messages (quiet by default: the caller
    prints one line).

    ``scenario``: a :class:`~propagation.scenarios.scenario.Scenario`, a preset name or a TOML path
    (``None``: the default preset). ``view``: ``"spacecraft"``, ``"momentum"``, ``"both"`` or
    ``"poinsot"`` (Poinsot's construction, :mod:`viewer.scene.poinsot_view`).
    ``width`` x ``height`` is both the browser viewport and the rendered frame [px]. ``timeout``
    bounds the whole capture [s] (``TimeoutError`` beyond it).

    Raises ``ValueError`` (naming the field) before starting anything if ``time`` is outside
    ``[0, duration]``, a size is not a positive integer, the view is unknown, ``out`` is not a
    ``.png`` or its directory does not exist; :class:`~viewer.offline.browser.BrowserNotFoundError`
    if
    Chromium or Playwright is missing. Returns the written path.
    """
    scn = resolve_scenario(scenario)
    path = _validate(
        scn, time=time, out=out, width=width, height=height, view=view, timeout=timeout
    )
    require_chromium()  # fail before starting a server when there is no browser
    deadline = _time.monotonic() + float(timeout)
    quiet = contextlib.nullcontext() if verbose else _silenced()
    with quiet:
        image, text = _capture(
            scn, time=float(time), width=width, height=height, view=view, deadline=deadline
        )
    if caption:
        image = add_caption(flatten_rgba(image), text)
    return render_to_png(image, path)


@contextlib.contextmanager
def _silenced() -> Any:
    """Swallow what the server prints (banner, "Server stopped") while the capture runs."""
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        yield


def _start_app(scenario: Scenario, *, width: int, height: int) -> Any:
    # Port 0: the OS picks a free port at bind time (no probe-then-bind race); app.port is it.
    # max_render: the websocket max_size must let this size's render reply through.
    app = ViewerApp(
        scenario, host=_HOST, port=0, compute_processes=False, max_render=(width, height)
    )
    app.start()
    return app


class Renderer:
    """Frames of one scenario from one headless Chromium page (see :func:`rendering_session`).

    ``render(t)`` poses the scene at simulation time ``t`` [s] and returns the browser's frame,
    ``(height, width, 4)`` uint8 RGBA (straight alpha: :func:`flatten_rgba` composites it).
    """

    def __init__(self, session: Any, *, width: int, height: int, deadline: float) -> None:
        self._session = session
        self.width, self.height = width, height
        self.deadline = deadline
        self._warm = False

    @property
    def trajectory(self) -> Any:
        """The :class:`~propagation.core.trajectory.Trajectory` on screen."""
        return self._session.trajectory

    def caption(self, scenario_name: str, t: float) -> str:
        """:func:`trajectory_caption` of the trajectory on screen at ``t`` [s]."""
        return trajectory_caption(scenario_name, self.trajectory, t)

    def render(self, t: float) -> np.ndarray:
        s = self._session
        s.set_time(float(t))
        if not self._warm:
            # get_render flushes pending scene messages before its request, and the browser
            # answers in order; a first (discarded) frame makes sure the pose, the view's
            # camera and any shader compilation are done before the frames we keep.
            render(
                s.client,
                height=self.height,
                width=self.width,
                timeout=_remaining(self.deadline, "the first frame"),
            )
            self._warm = True
        return render(
            s.client,
            height=self.height,
            width=self.width,
            transport_format="png",
            timeout=_remaining(self.deadline, "the frame was rendered"),
        )


@contextlib.contextmanager
def rendering_session(
    scenario: Scenario, *, width: int, height: int, view: str, deadline: float
) -> Iterator[Renderer]:
    """Start the app on a free 127.0.0.1 port and one headless Chromium page of ``width`` x
    ``height`` px showing ``view`` (framed for that size: the render has no panel); yield a
    :class:`Renderer`. Everything started is stopped again on exit, also on error.
    ``deadline`` (``time.monotonic()``) bounds the start-up and every frame (``TimeoutError``).
    ``attitude screenshot`` and ``attitude video`` (:mod:`viewer.offline.video`) both render here.
    """
    app = _start_app(scenario, width=width, height=height)
    playwright = browser = None
    try:
        playwright = start_playwright()
        browser = launch_browser(playwright)
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(app.url, timeout=_remaining(deadline, "the page loaded") * 1000.0)
        session = app.wait_for_session(timeout=_remaining(deadline, "the browser connected"))
        session.wait_ready(timeout=_remaining(deadline, "the scene was ready"))
        session.set_view(view)
        session.frame_view(aspect=width / height)  # the render has no panel: all is free
        yield Renderer(session, width=width, height=height, deadline=deadline)
    except Exception as exc:
        # Playwright's own errors (a binary that is not Chromium, a crashed page) derive from
        # Exception only: say it as a RuntimeError, which the command reports with exit 2.
        if type(exc).__module__.startswith("playwright"):
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise RuntimeError(f"headless Chromium failed: {first}") from exc
        raise
    finally:
        if browser is not None:
            try:
                browser.close()
            except Exception:  # noqa: BLE001 - best-effort cleanup; the server must still stop
                pass
        if playwright is not None:
            try:
                playwright.stop()
            except Exception:  # noqa: BLE001
                pass
        # Let viser handle the tab's disconnect before its server (and thread pool) stops.
        drain = _time.monotonic() + 5.0
        while app.sessions and _time.monotonic() < drain:
            _time.sleep(0.05)
        app.stop()


def _capture(
    scenario: Scenario, *, time: float, width: int, height: int, view: str, deadline: float
) -> tuple[np.ndarray, str]:
    """The frame at ``time`` and its caption text."""
    with rendering_session(
        scenario, width=width, height=height, view=view, deadline=deadline
    ) as renderer:
        return renderer.render(time), renderer.caption(scenario.name, time)
