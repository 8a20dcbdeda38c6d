"""Command-line interface: ``tacumi-transfer`` (:func:`entry`, the console script) over :mod:`.main`."""

from __future__ import annotations

import signal
import sys


def entry() -> None:
    """The console script: like :func:`main.main`, and an interrupt during start-up exits 130 quietly too.

    Ctrl-C is held while the heavy modules import: an interrupt inside a C extension's import
    surfaces as an ``ImportError`` with a traceback (numpy: "PyCapsule_Import could not import
    module"), not as ``KeyboardInterrupt``.
    """
    pressed = []
    try:
        previous = signal.signal(signal.SIGINT, lambda *_: pressed.append(True))
    except ValueError:  # not the main thread
        previous = None
    try:
        from .main import main
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if pressed:
        print("tacumi-transfer: interrupted", file=sys.stderr)
        sys.exit(130)
    try:
        code = main()
    except KeyboardInterrupt:
        print("tacumi-transfer: interrupted", file=sys.stderr)
        code = 130
    if previous is not None:  # the work is done: an interrupt during interpreter shutdown changes nothing
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)
