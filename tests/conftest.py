"""Fixtures shared by the test files of this folder (the browser tests add theirs in
``tests/browser/conftest.py``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture(scope="module")
def viewer() -> Iterator[Any]:
    """A running :class:`viewer.app.ViewerApp` on a free port, one per test module (imported
    here only when a test asks for it: most tests never load viser)."""
    from attitude_lab.viewer.app import ViewerApp

    app = ViewerApp(port=0)
    app.start()
    yield app
    app.stop()
