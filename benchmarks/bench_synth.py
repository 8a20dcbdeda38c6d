"""Time the handheld demonstration generator: seconds per episode and per simulated second.

    python benchmarks/bench_synth.py [--runs 3] [--no-camera]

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

from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--no-camera", action="store_true")
    args = parser.parse_args()
    config = HandheldConfig(render_camera=not args.no_camera)
    wall, sim = [], []
    for seed in range(args.runs):
        t0 = time.perf_counter()
        ep = generate_handheld_episode(seed, config)
        wall.append(time.perf_counter() - t0)
        sim.append(float(ep.labels.frame_timestamps[-1]))
    per_70 = [w / s * 70.0 for w, s in zip(wall, sim)]
    print(json.dumps({"runs": args.runs, "camera": not args.no_camera,
                      "median_wall_s": statistics.median(wall), "median_episode_s": statistics.median(sim),
                      "median_wall_s_per_70s_episode": statistics.median(per_70),
                      "realtime_factor": statistics.median(s / w for w, s in zip(wall, sim)),
                      "target_s_per_70s_episode": 60.0}))


if __name__ == "__main__":
    main()
