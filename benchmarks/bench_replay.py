"""Replay real-time factor: two Pandas following joint trajectories in the cable scene, one core.

    python benchmarks/bench_replay.py [--seconds 10] [--runs 3]

Per configuration (physics = control rate, solver iterations) the right arm
holds the cable end and both arms follow smooth joint motions, as in a replay;
reports the median wall time per simulated second, the real-time factor, and
beside it the same loop for a bare Panda (no cable, one arm), for the cell's two
Pandas without the cable, and for the cable scene without arms, so the cost splits
into its parts. ``bench_cable_models.py`` weighs the cable models PyBullet offers.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pybullet  # noqa: E402
from pybullet_utils import bullet_client  # noqa: E402

from tacumi_transfer.robots import load_robot  # noqa: E402
from tacumi_transfer.robots.placement import load_placement  # noqa: E402
from tacumi_transfer.sim import FrankaPair, RecorderConfig, SensorRecorder, SimFranka, TaskWorld  # noqa: E402
from tacumi_transfer.sim.board import sample_board_layout  # noqa: E402
from tacumi_transfer.sim.scene import CableWorld  # noqa: E402

Q_HOME = load_robot("panda").q_home

AMPLITUDE = np.array([0.15, 0.1, 0.15, 0.1, 0.15, 0.1, 0.15])


def _targets(t: float) -> tuple[np.ndarray, np.ndarray]:
    return Q_HOME + AMPLITUDE * np.sin(0.5 * t), 0.5 * AMPLITUDE * np.cos(0.5 * t)


def cell_rtf(rate: float, iterations: int, seconds: float) -> float:
    layout = sample_board_layout(np.random.default_rng(0))
    bases = load_placement()
    body = FrankaPair(bases, {a: Q_HOME for a in bases})
    with TaskWorld(layout, body, physics_rate_hz=rate, solver_iterations=iterations) as world:
        recorder = SensorRecorder(world, RecorderConfig(), np.random.default_rng(0))
        world.cable.grasp("right", layout.n_links - 1, 0.5, world.T_world_tcp("right"), holder=body.holder("right"))
        n = int(seconds * rate)
        t0 = time.perf_counter()
        for i in range(n):
            q, dq = _targets(i / rate)
            world.step({"left": (Q_HOME, np.zeros(7)), "right": (q, dq)})
            recorder.record()
        return seconds / (time.perf_counter() - t0)


def bare_panda_rtf(rate: float, iterations: int, seconds: float, arms: int = 1) -> float:
    bc = bullet_client.BulletClient(pybullet.DIRECT)
    bc.setGravity(0, 0, -9.81)
    bc.setTimeStep(1 / rate)
    bc.setPhysicsEngineParameter(numSolverIterations=iterations)
    robots = [SimFranka.load(bc, T, Q_HOME) for T in list(load_placement().values())[:arms]]
    n = int(seconds * rate)
    t0 = time.perf_counter()
    for i in range(n):
        for robot in robots:
            robot.command(*_targets(i / rate))
        bc.stepSimulation()
    wall = time.perf_counter() - t0
    bc.disconnect()
    return seconds / wall


def cable_only_rtf(rate: float, iterations: int, seconds: float) -> float:
    with CableWorld(sample_board_layout(np.random.default_rng(0)), time_step=1 / rate,
                    solver_iterations=iterations) as world:
        n = int(seconds * rate)
        t0 = time.perf_counter()
        for _ in range(n):
            world.step()
        return seconds / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--configs", default="240:30,240:10,1000:30,1000:10",
                    help="physics rate (Hz):solver iterations pairs, comma-separated")
    args = ap.parse_args(argv)
    rows = []
    configs = [(float(r), int(i)) for r, i in (c.split(":") for c in args.configs.split(","))]
    for rate, iterations in configs:
        row = {"physics_rate_hz": rate, "solver_iterations": iterations}
        two_pandas = functools.partial(bare_panda_rtf, arms=2)  # the cell's arms without the cable
        for name, fn in (("cell", cell_rtf), ("bare_panda", bare_panda_rtf), ("two_bare_pandas", two_pandas),
                         ("cable_only", cable_only_rtf)):
            rtf = statistics.median(fn(rate, iterations, args.seconds) for _ in range(args.runs))
            row[f"{name}_rtf"] = rtf
            row[f"{name}_us_per_step"] = 1e6 / (rtf * rate)
        rows.append(row)
        print(json.dumps(row))
    out = {"benchmark": "replay", "seconds": args.seconds, "runs": args.runs, "rows": rows}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
