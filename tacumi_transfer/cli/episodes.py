"""``info``, ``validate``, ``sync``: episodes and their clocks."""

from __future__ import annotations

import sys
from dataclasses import asdict

import numpy as np

from ..errors import InputError
from ..pipeline import SyncStage
from ..pipeline.options import add_options, option_fields, options_from_args
from .common import EXIT_OK, episode_paths, out_file, print_json


def cmd_info(args) -> int:
    from ..episode.validate import validate_episode

    report = validate_episode(args.path, max_gap_frames=args.max_gap_frames)
    if args.json:
        print_json(asdict(report))
        return EXIT_OK
    print(f"{report.path}: platform {report.platform}, task {report.task}")
    print(f"{'stream':28s} {'samples':>8s} {'rate Hz':>8s} {'measured':>9s} {'dur s':>7s} {'dropped':>7s}  shape")
    for s in report.streams:
        print(f"{s.key:28s} {s.samples:8d} {s.rate_hz:8.2f} {s.measured_rate_hz:9.2f} {s.duration_s:7.2f} "
              f"{s.dropped_frames:7d}  {s.sample_shape}")
    if report.label_counts:
        counts = ", ".join(f"{k} {v}" for k, v in report.label_counts.items())
        print(f"labels: {counts}; {report.segments} segments")
    return EXIT_OK


def cmd_validate(args) -> int:
    from ..episode.validate import validate_episode
    from ..pipeline.checks import check_robot_limits

    results = []
    for p in episode_paths(args.path):
        results.append(validate_episode(p, max_gap_frames=args.max_gap_frames))
        check_robot_limits(p)  # robot episodes: joints inside the robot's limits
    if args.json:
        print_json({"valid": True, "episodes": [r.path for r in results]})
    else:
        for r in results:
            print(f"{r.path}: ok ({len(r.streams)} streams)")
    return EXIT_OK


def cmd_sync(args) -> int:
    from ..episode.io import EpisodeFile

    offsets = {}
    for item in args.offset or []:
        key, _, value = item.partition("=")
        try:
            offsets[key] = float(value)
        except ValueError:
            raise InputError(f"--offset expects STREAM=SECONDS, got {item!r}") from None
        if not np.isfinite(offsets[key]):
            raise InputError(f"--offset expects a finite number of seconds, got {item!r}")
    with EpisodeFile(args.path) as ep:
        if args.align:
            offsets.update(_estimate_alignment(ep, args.align))
        report = SyncStage(ep, args.out, offsets_s=offsets, **options_from_args(SyncStage, args)).run()
    summary = report.summary()
    if args.json:
        print_json(summary)
    else:
        r = report.report
        print(f"wrote {args.out}: {r.frames} frames at {r.rate_hz:.3f} Hz ({r.t_start:.3f}-{r.t_end:.3f} s)")
        for s in r.streams:
            age = "" if s.max_frame_age_s is None else f", max frame age {s.max_frame_age_s * 1e3:.1f} ms"
            print(f"  {s.key:28s} dropped {s.dropped_frames}, longest gap {s.longest_gap_s * 1e3:.1f} ms{age}")
    return EXIT_OK


def _estimate_alignment(ep, spec: str) -> dict[str, float]:
    """``--align A,B``: offset of stream B against A from speed (poses) or magnitude (others)."""
    from ..episode.checks import load_stream
    from ..episode.schema import STREAM_SPECS
    from ..sync import estimate_clock_offset, pose_speed, vector_magnitude

    keys = spec.split(",")
    if len(keys) != 2:
        raise InputError(f"--align expects two stream keys A,B, got {spec!r}")
    signals = []
    for key in keys:
        stream = ep.stream(key)
        kind = STREAM_SPECS[stream.name].kind if stream.name in STREAM_SPECS else None
        if kind == "image":
            raise InputError("cannot align on an image stream", file=str(ep.path), stream=key)
        ts, data = load_stream(ep, key)
        signals.append((ts, pose_speed(ts, data) if kind == "pose" else vector_magnitude(data.reshape(len(data), -1))))
    try:
        est = estimate_clock_offset(signals[0][0], signals[0][1], signals[1][0], signals[1][1])
    except ValueError as exc:
        raise InputError(f"--align: {exc}", file=str(ep.path)) from None
    print(f"estimated offset of {keys[1]} against {keys[0]}: {est.offset_s * 1e3:.1f} ms "
          f"(correlation {est.correlation:.2f})", file=sys.stderr)
    return {keys[1]: est.offset_s}


def _max_gap_frames(p) -> None:
    """The one gap rule of ``info``, ``validate`` and ``sync`` (``sync``'s own option, shared)."""
    add_options(p, SyncStage, exclude=[n for n, _, _ in option_fields(SyncStage) if n != "max_gap_frames"])


def register(sub) -> None:
    p = sub.add_parser("info", help="streams, rates, durations and labels of an episode")
    p.add_argument("path", help="episode file (.h5)")
    _max_gap_frames(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("validate", help="check an episode (or a folder of episodes) against the schema")
    p.add_argument("path", help="episode file or folder of .h5 files")
    _max_gap_frames(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("sync", help="resample every stream onto one common clock")
    p.add_argument("path", help="episode file (.h5)")
    p.add_argument("--out", required=True, type=out_file, help="output episode file")
    add_options(p, SyncStage)
    p.add_argument("--offset", action="append", metavar="STREAM=SECONDS",
                   help="subtract a known clock offset from a stream (repeatable)")
    p.add_argument("--align", metavar="A,B", help="estimate B's offset against A by cross-correlation and apply it")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sync)
