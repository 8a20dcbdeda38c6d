"""``synth`` and ``demo``: the built-in simulated world's data, and the whole pipeline on it."""

from __future__ import annotations

from pathlib import Path

from ..conventions import ENGINES
from ..pipeline import SynthStage
from ..pipeline.options import add_options, options_from_args
from .common import EXIT_OK, number, out_folder, print_json


def cmd_synth(args) -> int:
    report = SynthStage(Path(args.out), **options_from_args(SynthStage, args)).run(progress=not args.json)
    result = report.summary()
    if args.json:
        print_json(result)
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return EXIT_OK


def cmd_demo(args) -> int:
    from ..demo import run_demo

    if args.json:  # stdout carries the JSON alone; the demo's human-readable summary goes to stderr
        import contextlib
        import sys

        with contextlib.redirect_stdout(sys.stderr):
            summary = run_demo(Path(args.out), seed=args.seed, full=args.full, workers=args.workers,
                               grid=args.grid, engine=args.engine)
    else:
        summary = run_demo(Path(args.out), seed=args.seed, full=args.full, workers=args.workers, grid=args.grid,
                           engine=args.engine)
    if args.json:
        print_json(summary)
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("synth", help="generate synthetic demonstrations or calibration sessions with ground truth")
    p.add_argument("--out", required=True, type=out_folder, help="output folder")
    add_options(p, SynthStage)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("demo", help="run the pipeline on the built-in simulated default")
    p.add_argument("--out", default="tacumi_demo", type=out_folder, help="output folder (default ./tacumi_demo)")
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0)
    p.add_argument("--full", action="store_true",
                   help="paper-scale dataset: 28 handheld demos (about 30k frames), 6 teleop demos, 4 models")
    p.add_argument(
        "--workers",
        type=number(1, 256, integer=True),
        default=None,
        help="processes for demo synthesis (default: up to 2)",
    )
    p.add_argument("--grid", action="store_true",
                   help="segmentation: train the paper's six modality sets, not only 'all four', so the report "
                        "carries the whole of Tables I and II (with --full: 73 min in all on 2 cores, 27 more)")
    p.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                   help="physics engine of the simulated world and the replays (default pybullet; mujoco needs the "
                        "extra [mujoco])")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_demo)
