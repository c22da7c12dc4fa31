"""An in-process stand-in for one viser client (no server, no browser), for Session tests.

:class:`viewer.tab.session.Session` talks to its tab only through ``client.gui`` (controls with a
``value`` and ``on_update``/``on_click``/``on_upload`` callbacks), ``client.scene`` (nodes whose
attributes it sets), ``client.atomic()``, ``flush()``, ``camera``, ``add_notification`` and
``send_file_download``. This fake records all of it. :meth:`Handle.user_sets` does what the
browser does when a person changes a control: the value changes, then the callbacks run with an
event whose ``client`` is set (programmatic sets by the session run no callback here, as they
are ignored by the session anyway). Controls are found by their label
(``viewer.panels.gui.LABELS``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any


class Handle:
    """One GUI control or scene node: plain attributes plus the registered callbacks."""

    def __init__(self, kind: str, label: Any = None, **attrs: Any) -> None:
        self.kind = kind
        self.label = label
        self.visible = True
        self.callbacks: list[Any] = []
        for key, value in attrs.items():
            setattr(self, key, value)

    def on_update(self, callback: Any) -> Any:
        self.callbacks.append(callback)
        return callback

    on_click = on_upload = on_update

    def remove(self) -> None:
        self.removed = True

    def user_sets(self, value: Any) -> None:
        """A person changes this control in the browser."""
        self.value = value
        for callback in list(self.callbacks):
            callback(SimpleNamespace(client=object(), target=self))


class FakeGui:
    def __init__(self) -> None:
        self.by_label: dict[str, Handle] = {}
        self.markdown: list[Handle] = []

    def set_panel_label(self, label: str) -> None:
        pass

    @property
    def main_panel(self) -> Any:
        return SimpleNamespace(dock_right=lambda: None)

    @contextlib.contextmanager
    def add_folder(self, *args: Any, **kwargs: Any) -> Iterator[Handle]:
        yield Handle("folder")

    def _add(self, kind: str, label: Any, **attrs: Any) -> Handle:
        handle = Handle(kind, label, **attrs)
        if isinstance(label, str):
            self.by_label[label] = handle
        if kind == "markdown":
            self.markdown.append(handle)  # every markdown block, in creation order
        return handle

    def add_markdown(self, content: str = "", **kwargs: Any) -> Handle:
        return self._add("markdown", None, content=content)

    def add_progress_bar(self, value: float, **kwargs: Any) -> Handle:
        return self._add("progress", None, value=value, **kwargs)

    def add_button(self, label: str, **kwargs: Any) -> Handle:
        return self._add("button", label, **kwargs)

    def add_upload_button(self, label: str, **kwargs: Any) -> Handle:
        return self._add("upload", label, **kwargs)

    def add_slider(
        self,
        label: str,
        *,
        min: float,
        max: float,
        step: float,
        initial_value: float,
        hint: str | None = None,
    ) -> Handle:
        return self._add(
            "slider", label, min=min, max=max, step=step, value=initial_value, hint=hint
        )

    def add_number(self, label: str, initial_value: float, **kwargs: Any) -> Handle:
        attrs = {"min": None, "max": None, "step": None, **kwargs}
        return self._add("number", label, value=initial_value, **attrs)

    def add_dropdown(
        self, label: str, options: Any, *, initial_value: Any = None, hint: str | None = None
    ) -> Handle:
        return self._add("dropdown", label, options=tuple(options), value=initial_value, hint=hint)

    def add_checkbox(
        self, label: str, initial_value: bool, *, hint: str | None = None, **kwargs: Any
    ) -> Handle:
        return self._add("checkbox", label, value=initial_value, hint=hint)

    def add_text(
        self, label: str, initial_value: str, *, hint: str | None = None, **kwargs: Any
    ) -> Handle:
        return self._add("text", label, value=initial_value, hint=hint)

    def add_uplot(self, **kwargs: Any) -> Handle:
        return self._add("uplot", None, **kwargs)


class FakeScene:
    """Every ``add_*`` returns a node that accepts any attribute: it keeps the keyword arguments
    as attributes and the positional ones as ``args`` (``args[0]`` is the node's name)."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("add_"):
            return lambda *args, **kwargs: Handle(name, args=args, **kwargs)
        raise AttributeError(name)


class FakeClient:
    client_id = 1

    def __init__(self) -> None:
        self.gui = FakeGui()
        self.scene = FakeScene()
        self.camera = SimpleNamespace()
        self.notifications: list[tuple[str, str]] = []
        self.downloads: list[tuple[str, bytes]] = []

    @contextlib.contextmanager
    def atomic(self) -> Iterator[None]:
        yield

    def flush(self) -> None:
        pass

    def add_notification(self, title: str, body: str, **kwargs: Any) -> None:
        self.notifications.append((title, body))

    def send_file_download(self, name: str, data: bytes, **kwargs: Any) -> None:
        self.downloads.append((name, data))


def wait_shown(session: Any, timeout: float = 30.0) -> None:
    """``session.wait_ready`` while ticking it, as the app's loop thread would."""
    deadline = time.monotonic() + timeout
    while True:
        session.tick(time.perf_counter())
        try:
            session.wait_ready(0.05)
            return
        except TimeoutError:
            if time.monotonic() > deadline:
                raise
