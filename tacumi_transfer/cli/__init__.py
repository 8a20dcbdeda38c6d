"""Command-line interface: ``tacumi-transfer`` (:func:`entry`, the console script) over :mod:`.main`."""

from __future__ import annotations

import sys


def entry() -> None:
    """The console script: like :func:`main.main`, and an interrupt during start-up exits 130 quietly too."""
    try:
        from .main import main

        code = main()
    except KeyboardInterrupt:
        print("tacumi-transfer: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)
