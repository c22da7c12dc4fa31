"""Where ``attitude view --lecturer`` puts the lecturer link: the terminal, or a private file.

The link carries a one-time token: whoever opens it first becomes the lecturer. On a terminal
it is printed (as before). When stdout is not a terminal (redirected to a log file, a pipe, a
service manager's journal) printing it would leave the token wherever that output ends up, so
it is written to a file only its owner can read and the output says where:

* ``--lecturer-link-file PATH``: that file, which must not exist yet (created with
  ``O_CREAT | O_EXCL | O_NOFOLLOW`` and mode 0600: never an existing file or a planted
  symlink, never readable by others);
* otherwise, when stdout is not a terminal, ``lecturer-link-PORT`` in the user's private
  runtime directory, ``$XDG_RUNTIME_DIR/attitude-lab/`` (per user, mode 0700, in memory and
  emptied at logout: the token never reaches a disk), else ``$XDG_STATE_HOME/attitude-lab/``
  (``~/.local/state``, created 0700). Never a shared directory such as ``/tmp``.
* ``--lecturer-link-file -``: print it to stdout even if it is not a terminal (the operator
  asked for it, e.g. to pipe it on).

The file holds the current link (rewritten when the lecturer's tab closes and a new link is
made) and is removed when the server stops: a link is useless once its server is gone.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
from pathlib import Path
from typing import TextIO

__all__ = ["STDOUT", "LinkFileError", "LinkSink", "default_link_dir"]

#: The ``--lecturer-link-file`` value that prints the link to stdout.
STDOUT = "-"
_OPTION = "--lecturer-link-file"
_CLAIM = "claims the lecturer role once"


class LinkFileError(Exception):
    """The lecturer link file cannot be created safely (the message names the option)."""


def default_link_dir() -> Path:
    """The user's private directory for the link file (module docstring), created 0700."""
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    if runtime and _private_dir(Path(runtime)):
        base = Path(runtime)
    else:
        base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    folder = base / "attitude-lab"
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise LinkFileError(
            f"cannot create {folder} for the lecturer link: {exc.strerror or exc}; "
            f"name a file with {_OPTION} PATH"
        ) from exc
    if not _private_dir(folder):
        raise LinkFileError(
            f"{folder} is not a directory of yours that only you can read (mode 0700); "
            f"fix it, or name a file with {_OPTION} PATH"
        )
    return folder


def _private_dir(path: Path) -> bool:
    try:
        st = path.lstat()
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o077


def _create_private(path: Path) -> int:
    """A new file at ``path`` only its owner can read; its descriptor."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), 0o600)
    os.fchmod(fd, 0o600)  # whatever the umask
    return fd


class LinkSink:
    """Writes each lecturer link where :func:`open` chose; :meth:`close` removes the file.

    ``option``: the ``--lecturer-link-file`` value (None: not given); ``port``: the server's
    port (the default file's name); ``out``: the terminal-or-not stream (stdout).
    """

    def __init__(self, option: str | None, *, port: int, out: TextIO | None = None) -> None:
        self._out = out if out is not None else sys.stdout
        self._fd: int | None = None
        self.path: Path | None = None
        self._default = False
        if option == STDOUT or (option is None and _is_terminal(self._out)):
            return
        if option is None:
            self._default = True
            self.path = default_link_dir() / f"lecturer-link-{port}"
            # The directory is ours alone and the port is bound by this server: a file there
            # is a killed server's, whose link is dead.
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
        else:
            self.path = Path(option)
        try:
            self._fd = _create_private(self.path)
        except FileExistsError as exc:
            raise LinkFileError(
                f"{_OPTION} {self.path}: already exists; the link is written only to a new "
                "file (remove it or name another)"
            ) from exc
        except OSError as exc:
            raise LinkFileError(
                f"{_OPTION} {self.path}: cannot create it: {exc.strerror or exc}"
            ) from exc

    def publish(self, link: str, *, new: bool = False) -> None:
        """Show ``link`` (``new``: the lecturer's tab closed and this one replaces it)."""
        lead = (
            "The lecturer's tab closed; new lecturer link" if new else f"Lecturer link ({_CLAIM})"
        )
        if self._fd is None:
            print(f"{lead}: {link}", file=self._out, flush=True)
            return
        data = (link + "\n").encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data, 0)
        os.fsync(self._fd)
        why = " (stdout is not a terminal; " + _OPTION + " PATH chooses the file)"
        print(
            f"{lead} written to {self.path}, readable by you only"
            + (why if self._default and not new else ""),
            file=self._out,
            flush=True,
        )

    def close(self) -> None:
        """Remove the file this sink created (if it is still that file)."""
        if self._fd is None or self.path is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            mine = os.fstat(fd)
            there = self.path.lstat()
            if (mine.st_dev, mine.st_ino) == (there.st_dev, there.st_ino):
                self.path.unlink()
        os.close(fd)


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
