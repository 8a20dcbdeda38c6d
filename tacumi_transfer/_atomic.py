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
  removes the leftovers of writers that are no longer alive;
- a full disk, a file-size limit (``ulimit -f``), a quota or a read-only folder is one
  :class:`~tacumi_transfer.errors.InputError` naming the target (exit 2), after the
  temporary file is removed; h5py reports these as a ``RuntimeError`` raised while it
  closes the file, with the ``OSError`` as its context, so the whole chain is read.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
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
def deferred_sigint(also: tuple[signal.Signals, ...] = ()) -> Iterator[list]:
    """Hold SIGINT (and the signals in ``also``, e.g. SIGTERM and SIGHUP) while the block runs; yields a flag
    list: ``got[0]`` whether one came, ``got[1:]`` the signal numbers that came, in order.

    A signal is held only where its handler is Python's default (``default_int_handler`` for SIGINT, ``SIG_DFL``
    for the others): a user's own handler, or ``SIG_IGN`` (``nohup``), is left alone."""
    got: list = [False]
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def hold(signum, frame):
        got[0] = True
        got.append(signum)

    held = {}
    for sig in (signal.SIGINT, *also):
        previous = signal.getsignal(sig)
        default = signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL
        if previous is default:
            held[sig] = previous
            signal.signal(sig, hold)
    try:
        yield got
    finally:
        for sig, previous in held.items():
            signal.signal(sig, previous)


_WRITE_ERRNOS = {errno.ENOSPC: "no space left on the device", errno.EFBIG: "the file-size limit was reached",
                 errno.EDQUOT: "the disk quota is exceeded", errno.EROFS: "the file system is read-only",
                 errno.EACCES: "permission denied", errno.EPERM: "permission denied"}


def write_failure(exc: BaseException) -> str | None:
    """Why a write failed, when ``exc`` (or an exception it arose from) is a storage error: a full disk, a size
    limit, a quota, a read-only or forbidden folder; None for any other exception."""
    seen: BaseException | None = exc
    for _ in range(8):  # the exception, its context and cause, a few levels deep
        if seen is None:
            return None
        if isinstance(seen, OSError) and seen.errno in _WRITE_ERRNOS:
            return _WRITE_ERRNOS[seen.errno]
        found = re.search(r"errno = (\d+)", str(seen))  # h5py's messages carry the C errno as text
        if found and int(found.group(1)) in _WRITE_ERRNOS:
            return _WRITE_ERRNOS[int(found.group(1))]
        seen = seen.__cause__ or seen.__context__
    return None


def _refuse_write(target: Path, reason: str) -> BaseException:
    from .errors import InputError

    return InputError(f"cannot write the output: {reason}; nothing was written (inputs are untouched)",
                      file=str(target))


def check_room(target: str | os.PathLike, needed: int) -> None:
    """Refuse, before it starts, a write of about ``needed`` bytes to ``target`` that cannot finish: past the free
    space of its device or the process's file-size limit (``ulimit -f``). For writers that a failure midway can
    harm (seen: HDF5 crashed with a segmentation fault after EFBIG); the same one line as a failure in
    :func:`atomic_path`."""
    import resource
    import shutil

    target = Path(target)
    folder = Path(os.path.abspath(target)).parent
    while not folder.exists() and folder != folder.parent:  # the folders a write would create
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    mib = 2 ** 20
    if needed > free:
        raise _refuse_write(target, f"it needs about {needed / mib:.1f} MiB and the device has {free / mib:.1f} "
                                    "MiB free")
    if soft != resource.RLIM_INFINITY and needed > soft:
        raise _refuse_write(target, f"it needs about {needed / mib:.1f} MiB, past the file-size limit of "
                                    f"{soft / mib:.2f} MiB (ulimit -f)")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    On any exception, or a Ctrl-C during the body, the temporary file is removed,
    ``target`` is untouched and the exception (``KeyboardInterrupt``) propagates.
    """
    target = Path(target)
    for part in stale_parts(target):
        with contextlib.suppress(OSError):
            part.unlink()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".part", dir=target.parent)
    except OSError as exc:
        reason = write_failure(exc)
        if reason is None:
            raise
        raise _refuse_write(target, reason) from None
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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        reason = None if isinstance(exc, KeyboardInterrupt) else write_failure(exc)
        if reason is not None:
            raise _refuse_write(target, reason) from None
        raise


def write_text_atomic(target: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text)


LOCK_NAME = ".tacumi.lock"


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[None]:
    """Hold ``folder`` (an output folder) for this process: a second run writing into it at the same time is
    refused with one line naming the holder's process id. The lock is a file ``.tacumi.lock`` holding the PID,
    created exclusively; a lock whose process is gone (killed) is taken over. Re-entrant within one process
    (the demo holds its workspace while its batches hold their folders)."""
    from .errors import InputError

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    for _ in range(3):  # a dead holder's lock is removed and the creation retried (another run may race us)
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                holder = int(lock.read_text().split()[0])
            except (OSError, ValueError, IndexError):
                holder = None  # unreadable or half-written: treated as a dead holder's
            if holder == os.getpid():
                yield  # ours already (re-entrant)
                return
            if holder is not None and _pid_alive(holder):
                raise InputError(f"another run (process {holder}) is writing into this folder; wait for it to "
                                 f"finish or stop it (its lock: {LOCK_NAME})", file=str(folder)) from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()
            continue
        with os.fdopen(fd, "w") as handle:
            handle.write(f"{os.getpid()}\n")
        break
    else:
        raise InputError(f"could not take the folder's lock {LOCK_NAME} (other runs keep creating it)",
                         file=str(folder))
    try:
        yield
    finally:
        with contextlib.suppress(OSError, ValueError, IndexError):
            if int(lock.read_text().split()[0]) == os.getpid():
                lock.unlink()
