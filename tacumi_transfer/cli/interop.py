"""``inspect``, ``import rosbag|umi-zarr``, ``export mcap|rerun|lerobot``: real recordings in, datasets out."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..pipeline.options import add_options, options_from_args
from ..pipeline.segmentation import SegmentStage
from .common import (
    EXIT_OK,
    episode_paths,
    note,
    number,
    out_file,
    out_folder,
    print_json,
)


def cmd_inspect(args) -> int:
    from ..interop.rosbag import inspect_bag

    inv = inspect_bag(args.bag)
    if args.json:
        print_json(inv.as_dict())
        return EXIT_OK
    print(f"{inv.path}: {len(inv.topics)} topics over {inv.duration_s:.3f} s")
    print(f"{'topic':40s} {'type':36s} {'count':>7s} {'rate Hz':>8s}")
    for t in inv.topics:
        rate = "-" if t.rate_hz is None else f"{t.rate_hz:.2f}"
        frames = f"  child frames: {', '.join(t.child_frames)}" if t.child_frames else ""
        print(f"{t.topic:40s} {t.msgtype:36s} {t.count:7d} {rate:>8s}{frames}")
    import yaml

    print("\nproposed topic map (check it, save it, pass it to `import rosbag --topics`):")
    print(yaml.safe_dump(inv.proposed_map, sort_keys=False, default_flow_style=None).rstrip())
    return EXIT_OK


def cmd_import_rosbag(args) -> int:
    import time

    from ..episode.stages import read_scene_file
    from ..interop.rosbag import import_rosbag
    from ..interop.topic_map import read_topic_map

    topic_map = read_topic_map(args.topics)
    scene = read_scene_file(args.scene) if args.scene else None
    if args.into:
        return _merge_into(args, topic_map)
    t0 = time.perf_counter()
    _, report = import_rosbag(args.bag, topic_map, args.out, scene=scene, progress=not args.json)
    result = report.as_dict() | {"wall_s": time.perf_counter() - t0}
    if args.json:
        print_json(result)
        return EXIT_OK
    print(f"wrote {args.out}: {len(report.streams)} streams over {report.duration_s:.3f} s "
          f"({result['wall_s']:.2f} s)")
    for s in report.streams:
        offset = "" if s.header_minus_receive_ms is None else f", header-receive {s.header_minus_receive_ms:+.2f} ms"
        rate = "-" if s.rate_hz is None else f"{s.rate_hz:.2f} Hz"
        print(f"  {s.key:24s} <- {s.topic:36s} {s.samples:7d} samples {rate:>12s} ({s.stamp}{offset})")
    return EXIT_OK


def _merge_into(args, topic_map) -> int:
    """``import rosbag BAG --into EXECUTED``: the bag's wrist F/T merged into an executed recording."""
    from ..episode.io import write_episode
    from ..interop.merge import merge_wrist_ft
    from ..interop.rosbag import import_rosbag

    if args.scene:
        raise InputError("--scene is for a new episode; --into merges a wrist F/T into an executed recording")
    imported, _ = import_rosbag(args.bag, topic_map, None, progress=False)
    merged, report = merge_wrist_ft(args.into, imported, offset_s=args.ft_offset_s, max_lag_s=args.max_lag_s)
    write_episode(args.out, merged)
    result = report.as_dict() | {"out": str(args.out), "into": str(args.into)}
    if args.json:
        print_json(result)
    else:
        how = ("given" if report.correlation is None else
               f"measured from the tool's weight as the wrist turned, correlation {report.correlation:.3f}")
        print(f"wrote {args.out}: {args.into} with {report.stream} from {args.bag} ({report.samples} samples; the "
              f"F/T clock {report.offset_s:+.4f} s from the robot's, {how})")
    return EXIT_OK


def _hands(text: str | None) -> dict[str, str] | None:
    if not text:
        return None
    out = {}
    for item in text.split(","):
        robot, _, hand = item.partition("=")
        if hand not in ("left", "right") or not robot.startswith("robot"):
            raise InputError(f"--hands expects robot0=right,robot1=left, got {item!r}")
        out[robot] = hand
    return out


def cmd_import_umi(args) -> int:
    from ..interop.umi import import_umi_zarr

    result = import_umi_zarr(args.store, args.out, fps=args.fps, hands=_hands(args.hands), progress=not args.json)
    if args.json:
        print_json(result.as_dict())
    else:
        print(f"wrote {len(result.episodes)} episodes to {args.out} ({sum(result.frames)} frames; hands "
              f"{', '.join(f'{k}={v}' for k, v in result.hands.items())})")
    return EXIT_OK


def _export_counts(args, export, key: str, text) -> int:
    """An exporter that returns per-channel counts: ``{"out", key: counts}`` as JSON, else ``text(counts)``."""
    counts = export(args.episode, args.out, progress=not args.json)
    if args.json:
        print_json({"out": str(args.out), key: counts})
    else:
        print(f"wrote {args.out}: {text(counts)}")
    return EXIT_OK


def cmd_export_mcap(args) -> int:
    from ..interop.mcap import export_mcap

    return _export_counts(args, export_mcap, "topics", lambda c: f"{len(c)} topics, {sum(c.values())} messages")


def cmd_export_rerun(args) -> int:
    from ..interop.rerun_export import export_rerun

    return _export_counts(args, export_rerun, "entities",
                          lambda c: f"{len(c)} entities (open with `rerun {args.out}`)")


def cmd_export_lerobot(args) -> int:
    from ..interop.lerobot import export_lerobot

    paths = [p for item in args.dataset for p in episode_paths(item)]
    result = export_lerobot(paths, args.out, fps=args.fps, robot_type=args.robot_type, progress=not args.json)
    if args.json:
        print_json(result.as_dict())
    else:
        print(f"wrote {args.out}: {result.episodes} episodes, {result.frames} frames at {result.fps} fps")
    return EXIT_OK


def cmd_segment(args) -> int:
    result = SegmentStage(Path(args.episode), Path(args.model), args.out,
                          **options_from_args(SegmentStage, args)).run().result
    if args.json:
        print_json(result.as_dict())
    else:
        counts = ", ".join(f"{k} {v}" for k, v in result.class_frames.items())
        trig = "" if result.trigger_intervals is None else f"; {result.trigger_intervals} trigger intervals"
        print(f"wrote {result.out}: {result.frames} predicted frames ({counts}), {result.segments} segments{trig}")
        note("labels are marked predicted (metadata extra 'labels', with the checkpoint's SHA-256)")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("inspect", help="list a ROS bag's topics, types, counts, rates and span; propose a topic map")
    p.add_argument("bag", help="ROS 1 .bag, ROS 2 bag folder (sqlite3 or MCAP) or .mcap file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("import", help="import a recording into the episode format")
    kinds = p.add_subparsers(dest="kind", required=True, metavar="KIND")
    q = kinds.add_parser("rosbag", help="a ROS bag through a topic map (see `inspect`)")
    q.add_argument("bag")
    q.add_argument("--topics", required=True, help="topic map YAML (stream: {topic: ..., child_frame: ...})")
    q.add_argument("--out", required=True, type=out_file, help="episode file (.h5)")
    q.add_argument("--scene", help="board layout YAML (clips, anchor, cable) for the replay; a bag has none")
    q.add_argument("--into", metavar="EXECUTED",
                   help="merge the bag's wrist F/T (the topic map's ARM/ft_wrench) into this executed recording on "
                        "the robot's clock, the clocks' offset measured from the tool's weight; --out is the merged "
                        "recording (compare DEMO MERGED reads it)")
    q.add_argument("--ft-offset-s", type=number(-1e6, 1e6), metavar="S",
                   help="with --into: the known offset added to the F/T's timestamps (default: measured)")
    q.add_argument("--max-lag-s", type=number(0.01, 600.0), default=5.0,
                   help="with --into: search the offset this far either way of the starts lined up (default 5)")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_import_rosbag)
    q = kinds.add_parser("umi-zarr", help="a UMI replay buffer (zarr folder or .zarr.zip): one episode per demo")
    q.add_argument("store")
    q.add_argument("--out", required=True, type=out_folder, help="folder for the episodes")
    q.add_argument("--fps", type=number(0, 10000, lo_open=True), default=59.94,
                   help="frame rate when the store has no data/timestamp (default 59.94, UMI's GoPro)")
    q.add_argument("--hands", help="which hand each gripper is (default robot0=right,robot1=left)")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_import_umi)

    p = sub.add_parser("export", help="export episodes to MCAP, rerun or a LeRobot v3 dataset")
    kinds = p.add_subparsers(dest="kind", required=True, metavar="KIND")
    q = kinds.add_parser("mcap", help="ROS 2 MCAP (WrenchStamped, PoseStamped, tf, JointState, Image) for Foxglove")
    q.add_argument("episode")
    q.add_argument("--out", required=True, type=out_file, help="output .mcap file")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_export_mcap)
    q = kinds.add_parser("rerun", help="a rerun recording (.rrd)")
    q.add_argument("episode")
    q.add_argument("--out", required=True, type=out_file, help="output .rrd file")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_export_rerun)
    q = kinds.add_parser("lerobot", help="a LeRobot v3 dataset from handheld, teleop or replayed episodes")
    q.add_argument("dataset", nargs="+", help="episode files or folders of episodes")
    q.add_argument("--out", required=True, type=out_folder, help="new (or empty) dataset folder")
    q.add_argument("--fps", type=number(1, 1000, integer=True), default=30, help="frame rate (default 30)")
    q.add_argument("--robot-type", default=None, help="info.json robot_type (e.g. panda, tacumi_handheld)")
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=cmd_export_lerobot)

    p = sub.add_parser("segment", help="label a recording with a trained segmenter (labels marked as predicted)")
    p.add_argument("episode")
    p.add_argument("--model", required=True, help="event segmenter checkpoint (.safetensors)")
    p.add_argument("--out", required=True, type=out_file, help="new episode file with the predicted labels")
    add_options(p, SegmentStage)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_segment)

