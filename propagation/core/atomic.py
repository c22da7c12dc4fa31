"""Atomic file output: a file is either written whole or not at all.

Every writer in the project (trajectory CSV/NPZ, scenario TOML, CCSDS AEM, benchmark tables,
screenshots) goes through :func:`atomic_write`, so an error half way never leaves a truncated
file behind. :mod:`propagation.io` re-exports both functions.

* Overwriting keeps the existing file's permission bits (a new file gets ``0666 & ~umask``).
* A symlink is written through: the link stays and its target is replaced (atomically, with
  the temporary file beside the target). A dangling symlink is refused
  (:class:`DanglingSymlinkError`): writing through it would create a file wherever the link
  points, which the caller never named.
* SIGTERM during the write (main thread) removes the temporary ``.part`` file before the
  process exits with status 143; Ctrl-C (``KeyboardInterrupt``) removes it too.
* The temporary file is ``.<name>.<pid>.<random>.part``. A writer killed outright (SIGKILL, out
  of memory, power loss) cannot remove it; the next write to the same path removes those whose
  writer process is gone and that are older than :data:`STALE_PART_S`, never a live writer's.
"""

from __future__ import annotations

import glob
import os
import re
import signal
import stat
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from attitude_lab.propagation.core.processes import process_gone

__all__ = [
    "STALE_PART_S",
    "DanglingSymlinkError",
    "atomic_path",
    "atomic_write",
    "remove_stale_parts",
]

#: Age beyond which a ``.part`` file of a process that no longer exists is removed [s]. The pid
#: alone is not enough: on a filesystem shared between machines (or pid namespaces) the pid is
#: another machine's, and pids are reused; a live writer touches its file far more often.
STALE_PART_S = 15 * 60.0


class DanglingSymlinkError(FileNotFoundError):
    """The destination is a symlink whose target does not exist."""


def remove_stale_parts(dest: Path, *, older_than_s: float = STALE_PART_S) -> list[Path]:
    """Remove the ``.part`` files a killed writer of ``dest`` left beside it; return them.

    Only files named as :func:`atomic_path` names them (``.<name>.<pid>.<random>.part``) whose
    pid is not a running process and whose last change is older than ``older_than_s``.
    """
    pattern = re.compile(re.escape(f".{dest.name}.") + r"(\d+)\.[A-Za-z0-9_]+\.part")
    parent = dest.parent if str(dest.parent) else Path(".")
    removed: list[Path] = []
    now = time.time()
    try:
        candidates = list(parent.glob(f".{glob.escape(dest.name)}.*.part"))
    except OSError:
        return removed
    for part in candidates:
        m = pattern.fullmatch(part.name)
        if m is None or int(m.group(1)) == os.getpid() or not process_gone(int(m.group(1))):
            continue
        try:
            st = part.lstat()
            if not stat.S_ISREG(st.st_mode) or now - st.st_mtime < older_than_s:
                continue
            part.unlink()
        except OSError:
            continue  # gone already, or not ours to remove
        removed.append(part)
    return removed


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary file lives in the destination directory so the final ``os.replace`` is an
    atomic rename on the same filesystem. On any exception the temporary file is removed and the
    destination is left untouched.
    """
    dest = Path(path)
    if dest.is_symlink():
        # Write through the link (replacing the link itself would silently cut it).
        target = Path(os.path.realpath(dest))
        if not target.exists():
            raise DanglingSymlinkError(
                f"{path} is a symlink to {os.readlink(dest)}, which does not exist; "
                "remove the link or point it at an existing file"
            )
        dest = target
    parent = dest.parent if str(dest.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"output directory does not exist: {parent}")
    try:
        mode = stat.S_IMODE(os.stat(dest).st_mode)  # overwriting: keep the file's permissions
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask  # what a plain open() would give a new file
    remove_stale_parts(dest)
    with _sigterm_as_exit():
        fd, tmp = tempfile.mkstemp(
            prefix=f".{dest.name}.{os.getpid()}.", suffix=".part", dir=parent
        )
        os.close(fd)
        tmp_path = Path(tmp)
        try:
            yield tmp_path
            os.chmod(tmp_path, mode)  # mkstemp creates 0600
            os.replace(tmp_path, dest)
        except BaseException:
            tmp_path.unlink(missing_ok=True)
            raise


class _Terminated(SystemExit):
    """SIGTERM arrived during an atomic write (exit status 128 + 15)."""


@contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """In the main thread, turn SIGTERM into ``SystemExit(143)`` so cleanup runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        previous = signal.getsignal(signal.SIGTERM)
    except (ValueError, OSError):  # pragma: no cover - no signals here
        yield
        return
    if previous not in (signal.SIG_DFL, None):
        yield  # the application handles SIGTERM itself (e.g. the viewer's shutdown)
        return

    def handler(signum: int, frame: Any) -> None:
        raise _Terminated(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], object], *, binary: bool = False
) -> Path:
    """Call ``write(file_object)`` on a temporary file and atomically move it to ``path``.

    ``write``'s return value is ignored (so ``lambda fh: fh.write(text)`` is fine).
    """
    with atomic_path(path) as tmp:
        fh: IO[Any]
        with open(tmp, "wb") if binary else open(tmp, "w", encoding="utf-8", newline="") as fh:
            write(fh)
    return Path(path)
