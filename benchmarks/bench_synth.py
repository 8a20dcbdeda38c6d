"""Time the handheld demonstration generator: seconds per episode and per simulated second.

    python benchmarks/bench_synth.py [--runs 3] [--no-camera] [--clips 3] [--out EPISODE.h5]

Runs each generation in this one process (one core; PyBullet is single-threaded)
and reports medians over ``--runs`` seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tacumi_transfer.episode import write_episode  # noqa: E402
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout  # noqa: E402
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--no-camera", action="store_true")
    parser.add_argument("--clips", type=int, default=3, help="clips on each board (1-3)")
    parser.add_argument("--out", help="write the last generated episode here (outside the timing)")
    args = parser.parse_args(argv)
    config = HandheldConfig(render_camera=not args.no_camera)
    wall, sim = [], []
    for seed in range(args.runs):
        layout = None if args.clips == 3 else sample_board_layout(np.random.default_rng(seed),
                                                                  LayoutRanges(clips=args.clips))
        t0 = time.perf_counter()
        ep = generate_handheld_episode(seed, config, layout)
        wall.append(time.perf_counter() - t0)
        assert ep.labels is not None  # the generator labels every episode
        sim.append(float(ep.labels.frame_timestamps[-1]))
    if args.out:
        write_episode(args.out, ep)
    per_70 = [w / s * 70.0 for w, s in zip(wall, sim, strict=True)]
    out = {"runs": args.runs, "camera": not args.no_camera, "clips": args.clips,
           "median_wall_s": statistics.median(wall), "median_episode_s": statistics.median(sim),
           "median_wall_s_per_70s_episode": statistics.median(per_70),
           "realtime_factor": statistics.median(s / w for w, s in zip(wall, sim, strict=True)),
           "target_s_per_70s_episode": 60.0}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
