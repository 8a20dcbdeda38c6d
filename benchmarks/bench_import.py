"""Importing a 70-s ROS 2 bag: the issue's budget is <= 5 s plus image decoding.

    python benchmarks/bench_import.py [--seconds 70] [--storage mcap|sqlite3] [--repeats 3] [--workdir DIR]

The bag is written once with rosbags' own writer, at TacUMI's rates: 1 kHz WrenchStamped,
two 60-Hz PoseStamped trackers, a 16.67-Hz GelSight ``Image`` (rgb8, 240x320) and a 30-Hz
third-person ``CompressedImage`` (JPEG, 480x640). Then, median of ``--repeats`` runs on one core:

- ``non_image_s``: import of the wrench and both trackers (every message read, converted,
  checked and written);
- ``full_s``: the whole map, images decoded and written (gzip, one frame per chunk);
- ``image_share_s``: the difference, what image decoding and compression cost.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))

import numpy as np  # noqa: E402
from bag_builders import EPOCH_NS, NS, Msgs, ros2_types, write_ros2_bag  # noqa: E402

from tacumi_transfer.interop.rosbag import import_rosbag  # noqa: E402

STREAMS = {
    "right/ft_wrench": {"topic": "/bota/wrench"},
    "right/tracker_pose": {"topic": "/vive/right/pose"},
    "left/tracker_pose": {"topic": "/vive/left/pose"},
}
IMAGES = {"left/tactile_image": {"topic": "/gelsight/image_raw"},
          "scene/camera_rgb": {"topic": "/camera/color/image_raw/compressed"}}


def build_bag(path: Path, seconds: float, storage: str) -> Path:
    rng = np.random.default_rng(0)
    m = Msgs(ros2_types())
    t_ft = EPOCH_NS + np.arange(int(seconds * 1000)) * 1_000_000
    t_pose = EPOCH_NS + (np.arange(int(seconds * 60)) * (NS / 60)).astype(np.int64)
    t_tac = EPOCH_NS + (np.arange(int(seconds * 1000 / 60)) * (NS * 0.06)).astype(np.int64)
    t_cam = EPOCH_NS + (np.arange(int(seconds * 30)) * (NS / 30)).astype(np.int64)
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    tactile = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:480, 0:640]
    camera = np.stack([(xx // 3) % 256, (yy // 2) % 256, (xx + yy) % 256], axis=2).astype(np.uint8)
    topics = {
        "/bota/wrench": ("geometry_msgs/msg/WrenchStamped",
                         [(int(t), m.wrench(int(t), rng.normal(size=6))) for t in t_ft]),
        "/vive/right/pose": ("geometry_msgs/msg/PoseStamped",
                             [(int(t), m.pose(int(t), np.r_[rng.uniform(-1, 1, 3), quat])) for t in t_pose]),
        "/vive/left/pose": ("geometry_msgs/msg/PoseStamped",
                            [(int(t), m.pose(int(t), np.r_[rng.uniform(-1, 1, 3), quat])) for t in t_pose]),
        "/gelsight/image_raw": ("sensor_msgs/msg/Image", [(int(t), m.image(int(t), tactile, "rgb8")) for t in t_tac]),
        "/camera/color/image_raw/compressed": ("sensor_msgs/msg/CompressedImage",
                                               [(int(t), m.compressed(int(t), camera, "jpeg")) for t in t_cam]),
    }
    return write_ros2_bag(path, topics, storage)


def timed(bag: Path, streams: dict, out: Path, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        import_rosbag(bag, {"streams": streams}, out)
        times.append(time.perf_counter() - t0)
        out.unlink()
    return statistics.median(times)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=70.0)
    ap.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workdir", default="/tmp/tacumi_bench_import")
    args = ap.parse_args(argv)
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    bag = work / f"bag_{args.storage}_{int(args.seconds)}s"
    if not bag.exists():
        t0 = time.perf_counter()
        build_bag(bag, args.seconds, args.storage)
        print(f"built {bag} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    size = sum(f.stat().st_size for f in bag.iterdir())
    non_image = timed(bag, STREAMS, work / "ep.h5", args.repeats)
    full = timed(bag, {**STREAMS, **IMAGES}, work / "ep.h5", args.repeats)
    out = {"seconds": args.seconds, "storage": args.storage, "bag_mib": size / 2**20,
           "messages": {"wrench": int(args.seconds * 1000), "poses": 2 * int(args.seconds * 60),
                        "tactile": int(args.seconds * 1000 / 60), "camera": int(args.seconds * 30)},
           "non_image_s": non_image, "full_s": full, "image_share_s": full - non_image,
           "repeats": args.repeats}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
