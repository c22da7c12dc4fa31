"""Per-frame scene writes without viser's generic setter work: the classroom's hot path.

Every tab sends a few poses per frame (40 frames/s, 30 tabs: over a thousand writes a
second on one thread). viser's public setters are made for arbitrary input: each write
casts the value, compares it with the stored one (``np.allclose`` / ``np.array_equal``),
copies it twice and only then queues the message. The per-frame callers here already send
only what changed (``viewer.scene.views.SceneHandles`` keeps the last value sent), pass plain
floats or a fresh array, and own the handles, so these functions store the value in the
handle's state and queue the very message the public setter would queue
(``SetOrientationMessage``, ``SetPositionMessage``, ``SceneNodeUpdateMessage``, and
``GuiUpdateMessage`` for the plots' per-second ``data`` and ``series``).

The viser internals this needs are reached only through :mod:`viewer.server.viser_compat`
(hooks ``fast_pose``, ``fast_props``, ``connection_state``, ``frame_backlog``), which checks
them when the server starts; ``tests/test_fastpose.py`` checks the messages against the
public setters for the installed viser. Without a hook each function uses the public setter
(or answers False), so the scene stays right and only the speed-up is lost. A removed handle
is left alone, where the public setter would raise: a tab closing between two frames is not
an error.

* :func:`set_wxyz`, :func:`set_position`: a pose, skipped when exactly unchanged (viser's
  setter skips values within ``np.allclose``; the per-frame callers only send changed ones).
* :func:`set_prop`: a property computed afresh (line ``points``, a plot's ``data`` and
  ``series``); ``value`` must already have the types and dtypes the public setter would cast
  it to (``tests/test_fastpose.py`` compares the messages), is queued as it is and must not be
  changed afterwards. An array of the stored shape is written into the stored array in place,
  as the public setter does. Sent without comparison.
* :func:`connection_closed`: True once the tab's websocket is closed, before the app's
  disconnect callback has closed the session: writes then would only make viser warn.
* :func:`frame_pending`: True while the tab's last frame still waits for viser's event loop
  (or a slow connection). The animation loop then skips the tab's frame instead of queueing
  one that would only replace the unsent one: under load the event-loop thread, not the loop,
  limits the frames sent, and every frame computed beyond that was work taken from it.
"""

from __future__ import annotations

from attitude_lab.viewer.server.viser_compat import (
    connection_closed,
    frame_pending,
    set_position,
    set_prop,
    set_wxyz,
)

__all__ = ["connection_closed", "frame_pending", "set_position", "set_prop", "set_wxyz"]
