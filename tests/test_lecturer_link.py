"""Where the lecturer link goes (issue 19: "the lecturer link goes to stdout").

Oracles: the file system (the file's mode, owner and type, whether it exists), the text the
server prints (the token must not be in it when stdout is not a terminal), and the link the
running server itself reports (``ViewerApp.lecturer_link`` is what ``ServerProcess`` cannot
see, so the subprocess test checks the file's link against the server's address and that the
token appears nowhere else).
"""

from __future__ import annotations

import io
import os
import signal
import stat
from pathlib import Path

import pytest
from attitude_lab.viewer.server.lecturer_link import LinkFileError, LinkSink
from cli_helpers import run_cli
from server_process import ServerProcess

LINK = "http://127.0.0.1:8080/lecturer/tok3nTOKEN"


@pytest.fixture
def runtime_dir(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(run))
    return run


def _private_file(path: Path) -> None:
    st = path.lstat()
    assert stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid()
    assert stat.S_IMODE(st.st_mode) == 0o600, oct(st.st_mode)


def test_invariant_not_a_terminal_gets_a_private_file_and_its_path(runtime_dir):
    out = io.StringIO()  # not a terminal
    sink = LinkSink(None, port=8080, out=out)
    sink.publish(LINK)
    path = runtime_dir / "attitude-lab" / "lecturer-link-8080"
    assert out.getvalue() == (
        f"Lecturer link (claims the lecturer role once) written to {path}, readable by you only "
        "(stdout is not a terminal; --lecturer-link-file PATH chooses the file)\n"
    )
    assert "tok3n" not in out.getvalue()
    _private_file(path)
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert path.read_text() == LINK + "\n"
    sink.publish(LINK.replace("tok3n", "n3xt"), new=True)  # the lecturer's tab closed
    assert path.read_text() == LINK.replace("tok3n", "n3xt") + "\n"
    assert out.getvalue().splitlines()[-1] == (
        f"The lecturer's tab closed; new lecturer link written to {path}, readable by you only"
    )
    sink.close()
    assert not path.exists()


def test_invariant_dash_prints_and_a_terminal_prints(runtime_dir):
    out = io.StringIO()
    sink = LinkSink("-", port=8080, out=out)
    sink.publish(LINK)
    assert out.getvalue() == f"Lecturer link (claims the lecturer role once): {LINK}\n"
    sink.close()

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Terminal()
    LinkSink(None, port=8080, out=tty).publish(LINK, new=True)
    assert tty.getvalue() == f"The lecturer's tab closed; new lecturer link: {LINK}\n"
    assert not (runtime_dir / "attitude-lab").exists()


def test_invariant_named_file_is_new_private_and_never_followed(tmp_path):
    named = tmp_path / "link.txt"
    sink = LinkSink(str(named), port=8080, out=io.StringIO())
    sink.publish(LINK)
    _private_file(named)
    assert named.read_text() == LINK + "\n"
    sink.close()
    assert not named.exists()
    # An existing file, or a symlink planted where the file goes: refused, left as it was.
    named.write_text("someone else's")
    planted = tmp_path / "planted.txt"
    planted.symlink_to(tmp_path / "target.txt")
    for path in (named, planted):
        with pytest.raises(LinkFileError, match=r"--lecturer-link-file .*: already exists"):
            LinkSink(str(path), port=8080, out=io.StringIO())
    assert named.read_text() == "someone else's" and not (tmp_path / "target.txt").exists()


def test_invariant_a_shared_runtime_dir_is_not_used(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    state = tmp_path / "state"
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(shared))
    monkeypatch.setenv("XDG_STATE_HOME", str(state))
    sink = LinkSink(None, port=8081, out=io.StringIO())
    sink.publish(LINK)
    assert not (shared / "attitude-lab").exists()
    _private_file(state / "attitude-lab" / "lecturer-link-8081")
    sink.close()


def test_invariant_cli_refuses_a_bad_link_file_before_serving(tmp_path, capsys):
    existing = tmp_path / "link.txt"
    existing.write_text("keep")
    rc, out, err = run_cli(["view", "--lecturer", "--lecturer-link-file", existing], capsys)
    assert (rc, out) == (2, "")
    assert err == (
        f"attitude: error: --lecturer-link-file {existing}: already exists; the link is written "
        "only to a new file (remove it or name another)\n"
    )
    assert existing.read_text() == "keep"
    rc, out, err = run_cli(["view", "--lecturer-link-file", tmp_path / "new.txt"], capsys)
    assert rc == 2 and "needs --lecturer" in err and not (tmp_path / "new.txt").exists()


def test_invariant_redirected_server_writes_the_link_to_a_private_file(tmp_path):
    """A real ``attitude view --lecturer`` with stdout a pipe (what a log redirect is)."""
    run = tmp_path / "run"
    run.mkdir(mode=0o700)
    srv = ServerProcess("--lecturer", env={"XDG_RUNTIME_DIR": str(run)})
    path = run / "attitude-lab" / f"lecturer-link-{srv.port}"
    try:
        assert srv.proc.stdout is not None
        line = srv.proc.stdout.readline()
        assert line.startswith("Lecturer link (claims the lecturer role once) written to "), line
        assert f" {path}, readable by you only" in line
        _private_file(path)
        link = path.read_text().strip()
        assert link.startswith(f"{srv.url}/lecturer/") and len(link) > len(srv.url) + 20
    finally:
        srv.proc.send_signal(signal.SIGINT)
        status = srv.proc.wait(timeout=30)
        # The pipes close when the last child lets go (a fork server still preloading).
        out, err = srv.proc.communicate(timeout=120)
        srv.kill()
    token = link.rsplit("/", 1)[1]
    assert token not in line + out + err, (out, err)
    assert status == 0, err
    assert not path.exists(), err  # removed with its server
