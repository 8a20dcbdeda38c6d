"""Atomic output files: write to a temporary sibling, then rename over the target.

An interrupted run therefore leaves either the old file or no file, never a
half-written one:

- an exception (or Ctrl-C) inside the write removes the temporary file;
- Ctrl-C is *deferred* while the body runs, because libraries such as h5py
  swallow a ``KeyboardInterrupt`` raised inside their callbacks ("Exception
  ignored ...") and would carry on to rename a file the user meant to abandon.
  The interrupt is re-raised once the body returns, before the rename;
- a ``SIGKILL`` cannot be caught, so the temporary name carries the writer's
  PID (``.<target>.<pid>.<random>.part``) and the next write of the same target
  removes the leftovers of writers that are no longer alive.
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path


def output_problem(target: str | os.PathLike) -> str | None:
    """Why ``target`` cannot receive an output file, or None: it is a folder, or what lies above it is a file.

    Checked before any work (by the CLI's argument types and the pipeline stages), so that a bad
    ``--out`` is not found only at the rename, minutes later.
    """
    path = Path(target)
    if not str(target) or path.is_dir():
        return "is a folder; give a file name"
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else f"lies under {str(parent)!r}, a file, not a folder"
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def stale_parts(target: str | os.PathLike) -> list[Path]:
    """Temporary files of earlier, dead writers of ``target`` (killed mid-write)."""
    target = Path(target)
    stale = []
    for part in target.parent.glob(f".{target.name}.*.part"):
        fields = part.name[len(target.name) + 2:].split(".")
        pid = int(fields[0]) if len(fields) >= 3 and fields[0].isdigit() else None
        if pid is None or (pid != os.getpid() and not _pid_alive(pid)):
            stale.append(part)
    return stale


@contextlib.contextmanager
def deferred_sigint() -> Iterator[list[bool]]:
    """Hold SIGINT while the block runs; yields a one-element flag that records whether it came."""
    got = [False]
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.default_int_handler:  # a user's own handler, or SIG_IGN: leave it alone
        yield got
        return

    def hold(signum, frame):
        got[0] = True

    signal.signal(signal.SIGINT, hold)
    try:
        yield got
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    On any exception, or a Ctrl-C during the body, the temporary file is removed,
    ``target`` is untouched and the exception (``KeyboardInterrupt``) propagates.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    for part in stale_parts(target):
        with contextlib.suppress(OSError):
            part.unlink()
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".part", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give outputs the usual mode
    try:
        with deferred_sigint() as interrupted:
            yield tmp
            if interrupted[0]:
                raise KeyboardInterrupt
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
            os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text_atomic(target: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)
