"""The ``tacumi-transfer`` command: a thin shell over the API (:mod:`tacumi_transfer.pipeline`).

Commands live in one module per group (episodes, calibrate, kinematics, replay, execute,
learning, interop, synth). Every user mistake surfaces as :class:`~tacumi_transfer.errors.InputError` (or an
argument error) and is printed as one line on stderr with exit status 2; an interrupt
exits 130; no traceback.
"""

from __future__ import annotations

import argparse
import signal
import sys

from .. import __version__
from ..errors import InputError
from . import calibrate, episodes, execute, interop, kinematics, learning, replay, synth
from .common import EXIT_INTERRUPTED, EXIT_USAGE

GROUPS = (episodes, calibrate, kinematics, replay, execute, learning, interop, synth)


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line (``tacumi-transfer: error: ...``) and exit status 2."""

    def error(self, message: str):
        print(f"tacumi-transfer: error: {message.splitlines()[0] if message else 'bad arguments'} "
              f"(see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tacumi-transfer", description="Will handheld TacUMI demonstrations transfer to a robot?")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for group in GROUPS:
        group.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help, --version, or an argument error (already printed)
            return exc.code if isinstance(exc.code, int) else EXIT_USAGE
        return args.func(args)
    except InputError as exc:
        _close_progress_bars()
        print(f"tacumi-transfer: error: {exc.one_line()}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        _close_progress_bars()
        signum = getattr(exc, "signum", signal.SIGINT)  # execute also stops on SIGTERM and SIGHUP
        if signum == signal.SIGINT:
            print("tacumi-transfer: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        print(f"tacumi-transfer: interrupted by {signal.Signals(signum).name}", file=sys.stderr)
        return 128 + int(signum)


def _close_progress_bars() -> None:
    """Finish open progress bars first, so that the error line stands on a line of its own."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None:
        for bar in list(getattr(tqdm.tqdm, "_instances", ())):
            bar.close()


if __name__ == "__main__":
    sys.exit(main())
