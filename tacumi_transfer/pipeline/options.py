"""A stage's options, declared once: the dataclass field, its CLI flag, its default and its command text.

An option field of a stage dataclass is made by :func:`option`, which puts a :class:`Flag` in the
field's metadata. From that one declaration

- :func:`add_options` adds the flag to the stage's argparse parser, with the field's default, its
  type and choices, and ``(default X)`` appended to its help;
- :func:`option_args` writes the stage's ``command()`` text: each option whose value differs from
  its default, in declaration order, so a printed command reruns exactly that stage and a stage at
  its defaults prints no option;
- :func:`options_from_args` reads the parsed namespace back into the stage's keyword arguments.

So no default is written twice (``tests/test_stage_options.py`` checks every stage: parsed
defaults, help text, and each option changed, rendered and parsed back). Inputs and outputs
(paths, calibration lists, latency specs) stay plain fields the stage writes itself.
"""

from __future__ import annotations

import argparse
import math
import shlex
from collections.abc import Callable, Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, TypeVar

T = TypeVar("T")
_FLAG = "tacumi_flag"


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False, lo_open: bool = False,
           allow_inf: bool = False) -> Callable[[str], Any]:
    """An argparse type: a finite number within ``[lo, hi]`` (``lo`` exclusive with ``lo_open``; ``+inf`` too
    with ``allow_inf``)."""

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a{'n integer' if integer else ' number'}: {text!r}") from None
        if not math.isfinite(value) and not (allow_inf and value == math.inf):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, got {text}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {text}")
        return value

    return parse


def _text(value: Any) -> str:
    """A value as the command line writes it: floats short where that is exact, else in full (a printed
    command reruns the stage with the very value)."""
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    if isinstance(value, tuple):  # a list option (seeds, architectures): comma-separated
        return ",".join(_text(v) for v in value)
    return str(value)


@dataclass(frozen=True)
class Flag:
    """How one option field appears on the command line."""

    flag: str
    """``--rate``; a bool option is a switch (``store_true``, or ``store_false`` for a default of True)."""
    help: str
    """What it does, in the user's units; ``(default X)`` is appended from the field."""
    type: Callable[[str], Any] | None = None
    choices: Sequence[str] | Callable[[], Sequence[str]] | None = None
    """The allowed values, or a function giving them when the parser is built (the robots installed)."""
    metavar: str | None = None
    show_default: bool = True


def option(default: T, flag: str, help: str, **kw: Any) -> T:
    """A stage field with ``default`` and its CLI :class:`Flag` (``flag``, ``help``, ``type``, ``choices``, ...)."""
    return field(default=default, metadata={_FLAG: Flag(flag, help, **kw)})


def option_fields(cls: type) -> list[tuple[str, Any, Flag]]:
    """``(name, default, flag)`` of ``cls``'s option fields, in declaration order."""
    out = []
    for f in fields(cls):
        spec = f.metadata.get(_FLAG)
        if spec is not None:
            assert f.default is not MISSING, f"option {cls.__name__}.{f.name} needs a default"
            out.append((f.name, f.default, spec))
    return out


def add_options(parser: argparse.ArgumentParser, cls: type, *, exclude: Sequence[str] = ()) -> None:
    """Add ``cls``'s option flags to ``parser`` (``dest`` is the field's name)."""
    for name, default, spec in option_fields(cls):
        if name in exclude:
            continue
        if isinstance(default, bool):
            parser.add_argument(spec.flag, dest=name, action="store_false" if default else "store_true",
                                help=spec.help)
            continue
        choices = spec.choices() if callable(spec.choices) else spec.choices
        human = f"{default:g}" if isinstance(default, float) else _text(default)
        shown = f" (default {human})" if spec.show_default and default is not None else ""
        metavar = spec.metavar or (None if choices else spec.flag.lstrip("-").upper().replace("-", "_"))
        kw: dict[str, Any] = {} if spec.type is None else {"type": spec.type}
        parser.add_argument(spec.flag, dest=name, choices=list(choices) if choices else None, default=default,
                            metavar=metavar, help=spec.help.replace("%", "%%") + shown, **kw)


def option_args(stage: Any, *, exclude: Sequence[str] = ()) -> str:
    """The command-line text of ``stage``'s options that differ from their defaults (leading space each)."""
    out = ""
    for name, default, spec in option_fields(type(stage)):
        value = getattr(stage, name)
        if name in exclude or value == default:
            continue
        out += f" {spec.flag}" if isinstance(default, bool) else f" {spec.flag} {shlex.quote(_text(value))}"
    return out


def options_from_args(cls: type, args: argparse.Namespace, *, exclude: Sequence[str] = ()) -> dict[str, Any]:
    """``cls``'s option values from a namespace :func:`add_options` parsed."""
    return {name: getattr(args, name) for name, _, _ in option_fields(cls) if name not in exclude}
