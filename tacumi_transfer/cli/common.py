"""What every command shares: strict JSON output, exit codes, argument types that refuse bad values."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .._atomic import output_problem
from ..errors import InputError
from ..jsonio import dumps

EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130


def print_json(obj) -> None:
    """Strict JSON on stdout (``null`` for what could not be computed; never NaN)."""
    print(dumps(obj))


def note(text: str) -> None:
    """A human-readable line on stderr (stdout stays machine-readable under ``--json``)."""
    print(text, file=sys.stderr)


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False, lo_open: bool = False):
    """An argparse type: a finite number within ``[lo, hi]`` (``lo`` exclusive with ``lo_open``)."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a{'n integer' if integer else ' number'}: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, got {text}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {text}")
        return value

    return parse


def out_file(text: str) -> Path:
    """An argparse type: an output *file* path (refused at once if it names a folder or lies under a file)."""
    problem = output_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return Path(text)


def out_folder(text: str) -> Path:
    """An argparse type: an output *folder* path (refused at once if it names a file)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a folder")
    return path


def episode_paths(path: str) -> list[Path]:
    """A file, or every ``.h5`` file of a folder."""
    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.glob("*.h5") if not f.name.startswith("."))
        if not files:
            raise InputError("folder holds no .h5 episodes", file=str(p))
        return files
    return [p]


def fmt_matrix(M) -> str:
    return "\n".join("  " + " ".join(f"{v:+.6f}" for v in row) for row in M)
