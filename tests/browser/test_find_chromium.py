"""``viewer.offline.browser``: where Chromium is looked for, and what the error says when it is
missing.

Oracle: the documented lookup order (ATTITUDE_CHROMIUM, /usr/bin/chromium, PATH names) on fake
executables in a temporary directory, and the install hints in the error message. No browser is
started here.
"""

from __future__ import annotations

import os
import stat
import sys

import pytest
from attitude_lab.viewer.offline import browser as vb


def _fake_executable(path):
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


@pytest.fixture
def no_system_chromium(monkeypatch, tmp_path):
    empty = tmp_path / "empty_bin"
    empty.mkdir()
    monkeypatch.setattr(vb, "_DEFAULT_PATH", str(tmp_path / "no" / "chromium"))
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv(vb.ENV_VAR, raising=False)
    return empty


def test_invariant_env_var_wins(monkeypatch, tmp_path, no_system_chromium):
    exe = _fake_executable(tmp_path / "my-chrome")
    _fake_executable(no_system_chromium / "chromium")
    monkeypatch.setenv(vb.ENV_VAR, str(exe))
    assert vb.find_chromium() == str(exe)
    assert vb.require_chromium() == str(exe)


def test_invariant_path_names_are_searched_in_order(no_system_chromium):
    _fake_executable(no_system_chromium / "google-chrome")
    assert vb.find_chromium() == str(no_system_chromium / "google-chrome")
    _fake_executable(no_system_chromium / "chromium-browser")
    assert vb.find_chromium() == str(no_system_chromium / "chromium-browser")


def test_invariant_missing_chromium_says_how_to_install(no_system_chromium):
    assert vb.find_chromium() is None
    with pytest.raises(vb.BrowserNotFoundError) as info:
        vb.require_chromium()
    message = str(info.value)
    assert "apt-get install -y chromium" in message
    assert f"{vb.ENV_VAR}=/path/to/chrome" in message


def test_invariant_bad_env_var_is_an_error_not_a_fallback(monkeypatch, tmp_path):
    monkeypatch.setenv(vb.ENV_VAR, str(tmp_path / "nothing-here"))
    assert vb.find_chromium() is None  # even though /usr/bin/chromium may exist
    with pytest.raises(vb.BrowserNotFoundError, match=vb.ENV_VAR):
        vb.require_chromium()


def test_invariant_missing_playwright_says_pip_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "playwright.sync_api", None)  # import now fails
    with pytest.raises(vb.BrowserNotFoundError, match="pip install playwright"):
        vb.start_playwright()


def test_invariant_launch_flags_are_headless_software_gl():
    for flag in ("--headless", "--no-sandbox", "--use-angle=swiftshader", "--disable-gpu"):
        assert flag in vb.CHROMIUM_ARGS
    assert os.path.basename(vb._DEFAULT_PATH) == "chromium"
