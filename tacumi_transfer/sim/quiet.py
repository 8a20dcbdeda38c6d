"""Silence PyBullet's C-level banner lines ("pybullet build time", "argv[0]=") on standard output.

They come from ``printf`` in the extension, so redirecting ``sys.stdout`` does
not catch them; file descriptor 1, where C writes whatever Python's ``sys.stdout``
is (``demo --json`` points it at stderr to keep the JSON alone on stdout), is
pointed at /dev/null for the call, and C's buffer is flushed before it is restored.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

STDOUT_FD = 1

_libc: ctypes.CDLL | None
try:
    _libc = ctypes.CDLL(None)
except (OSError, TypeError):  # no C library handle (Windows): buffered banner text may still appear
    _libc = None


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    try:
        os.fstat(STDOUT_FD)
    except OSError:  # no standard output at all: nothing to silence
        yield
        return
    for stream in (sys.stdout, sys.__stdout__):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            if stream is not None:
                stream.flush()
    saved = os.dup(STDOUT_FD)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), STDOUT_FD)
            yield
    finally:
        if _libc is not None:
            _libc.fflush(None)
        os.dup2(saved, STDOUT_FD)
        os.close(saved)
