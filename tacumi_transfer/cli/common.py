"""What every command shares: strict JSON output, exit codes, argument types that refuse bad values."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .._atomic import output_problem
from ..errors import InputError
from ..jsonio import dumps
from ..pipeline.options import number as number  # the commands' argument type, declared beside the stage options

EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130


def print_json(obj) -> None:
    """Strict JSON on stdout (``null`` for what could not be computed; never NaN)."""
    print(dumps(obj))


def note(text: str) -> None:
    """A human-readable line on stderr (stdout stays machine-readable under ``--json``)."""
    print(text, file=sys.stderr)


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
    """A file; the episodes a folder's ``manifest.yaml`` lists (a dataset from ``synth``, whose folder may
    also hold files derived from its episodes); else every ``.h5`` file of the folder."""
    from ..episode.manifest import MANIFEST_NAME, read_manifest

    p = Path(path)
    if p.is_dir() and (p / MANIFEST_NAME).is_file():
        return read_manifest(p).files(p)
    if p.is_dir():
        files = sorted(f for f in p.glob("*.h5") if not f.name.startswith("."))
        if not files:
            raise InputError("folder holds no .h5 episodes", file=str(p))
        return files
    return [p]


def fmt_matrix(M) -> str:
    return "\n".join("  " + " ".join(f"{v:+.6f}" for v in row) for row in M)


def is_dataset(path: str) -> bool:
    """Whether a stage's input is a dataset folder (batch mode) rather than one episode file."""
    return Path(path).is_dir()


def check_single_out(out) -> None:
    """The ``--out`` of a one-episode run: a file path (checked before any work, like :func:`out_file`)."""
    problem = None if out is None else output_problem(out)
    if problem:
        raise InputError(f"--out {str(out)!r} {problem}")


def run_dataset(stage: str, template, source: str, args) -> int:
    """Batch mode of ``map``/``retime``/``replay``: every episode of the folder ``source`` into the folder ``--out``."""
    from ..pipeline.batch import run_batch

    out = dataset_out(args, stage, source)
    report = run_batch(
        stage,
        template,
        episode_paths(source),
        out,
        workers=getattr(args, "workers", 1),
        progress=not args.json,
        ray=getattr(args, "ray", None),
    )
    return finish_batch(report, args, out)


def dataset_out(args, stage: str, source: str) -> Path:
    """The ``--out`` folder of a batch run over the dataset folder ``source``, checked before any work."""
    if args.out is None:
        raise InputError(f"a dataset folder needs --out FOLDER for the {stage} outputs", file=source)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} is a file; a dataset's outputs go to a folder", file=source)
    return out


def finish_batch(report, args, out: Path, lines: list[str] | None = None) -> int:
    """A batch's outcome: each failure in one line, then its summary (``--json``) or a line and ``lines``;
    exit 2 when an episode failed (the others are written)."""
    summary = report.summary()
    for e in report.failed:
        note(f"{e.name}: {e.error}")
    summary_file = out / f"batch_{report.stage}.json"
    if args.json:
        print_json(summary)
    else:
        print(f"{report.stage}: {summary['done']} done, {summary['skipped']} already done, {summary['failed']} failed "
              f"of {summary['episodes']} episodes in {summary['wall_s']:.1f} s; summary in {summary_file}")
        for line in lines or []:
            print(line)
    if report.failed:
        raise InputError(f"{len(report.failed)} of {len(report.episodes)} episodes failed (reasons above and in "
                         f"{summary_file}); the others are written; rerun to retry only the failed")
    return EXIT_OK


def add_dataset_args(p) -> None:
    """``--workers`` and ``--ray``: how a dataset folder given to ``map``/``retime``/``replay`` runs."""
    p.add_argument("--workers", type=number(1, 256, integer=True), default=1,
                   help="processes for a dataset folder (default 1)")
    p.add_argument("--ray", metavar="auto|ADDRESS", help="run a dataset folder on Ray: auto starts a local Ray "
                   "(--workers CPUs), ADDRESS joins a cluster ([ray] extra)")
