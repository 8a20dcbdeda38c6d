"""``synth`` and ``demo``: the built-in simulated world's data, and the whole pipeline on it."""

from __future__ import annotations

from pathlib import Path

from ..conventions import ENGINES
from .common import EXIT_OK, number, out_folder, print_json


def cmd_synth(args) -> int:
    from ..pipeline import SynthStage

    report = SynthStage(args.domain, Path(args.out), args.episodes, args.seed, not args.no_camera,
                        args.workers, args.pairs, args.val_episodes, args.test_episodes,
                        args.engine).run(progress=not args.json)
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
    p.add_argument("--domain", default="handheld", choices=("handheld", "teleop", "calibration"),
                   help="handheld demos (default), teleop robot demos (simulated Franka pair, slower operator), "
                        "or calibration sessions")
    p.add_argument("--out", required=True, type=out_folder, help="output folder")
    p.add_argument("--episodes", type=number(1, 10000, integer=True), default=1,
                   help="demonstrations to generate (default 1)")
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="dataset seed; identical seeds give identical files")
    p.add_argument("--workers", type=number(1, 256, integer=True), default=1,
                   help="processes generating episodes (default 1); files are the same for any number")
    p.add_argument("--val-episodes", type=number(0, 10000, integer=True), default=None,
                   help="handheld: validation episodes (default ~10 %%), taken before the test episodes")
    p.add_argument("--test-episodes", type=number(0, 10000, integer=True), default=None,
                   help="handheld: test episodes, the last ones (default ~10 %%; the paper-scale evaluation uses 6)")
    p.add_argument("--no-camera", action="store_true", help="skip the third-person camera stream (faster)")
    p.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                   help="physics engine of the simulated world (default pybullet; mujoco needs the extra [mujoco])")
    p.add_argument("--pairs", type=number(3, 10000, integer=True), default=30,
                   help="calibration: hand-eye pose pairs (default 30)")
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
