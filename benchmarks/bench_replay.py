"""Replay real-time factor in both engines: two Pandas handling the cable, one core.

    python benchmarks/bench_replay.py [--seconds 10] [--runs 3] [--engines pybullet,mujoco]

Per engine and configuration (physics = control rate, solver iterations) the ``cell``
scene is a replay's work: the right arm's jaw closes on the cable 0.6 m from the anchor, lifts it
15 cm while drawing it 15 cm towards the anchor (slack all the way, as in the task), then
sways it +-3 cm across the board, joint targets from the mapping's IK at 1 kHz; the left
arm holds still; the sensor recorder logs every step, as ``replay`` does. Beside it the
same loop for one bare Panda, for the cell's two Pandas without the cable and for the
cable scene without arms, so the cost splits into its parts. Reports the median wall time
per simulated second (``*_us_per_step``) and the real-time factor (``*_rtf``), both engines
in one run so that their ratio is read off one machine. (The PyBullet cell of earlier
runs held the cable's end at the arm's TCP 0.5 m away, a constraint pulling at its 60-N
cap all along; MuJoCo's grasp slips there, so the scene changed to one both engines can run.)
``bench_cable_models.py`` weighs the cable models PyBullet offers.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from tacumi_transfer.robots import IkSolver, load_robot  # noqa: E402
from tacumi_transfer.robots.placement import load_placement  # noqa: E402
from tacumi_transfer.sim import RecorderConfig, SensorRecorder, TaskWorld  # noqa: E402
from tacumi_transfer.sim.board import sample_board_layout  # noqa: E402
from tacumi_transfer.sim.engines import ENGINES, franka_pair  # noqa: E402

ROBOT = load_robot("panda")
Q_HOME = ROBOT.q_home
AMPLITUDE = np.array([0.15, 0.1, 0.15, 0.1, 0.15, 0.1, 0.15])
LAYOUT = sample_board_layout(np.random.default_rng(0))


def _targets(t: float) -> tuple[np.ndarray, np.ndarray]:
    return Q_HOME + AMPLITUDE * np.sin(0.5 * t), 0.5 * AMPLITUDE * np.cos(0.5 * t)


@functools.cache
def cell_path(seconds: float) -> np.ndarray:
    """(n, 7) right-arm joint targets at 1 kHz: down onto the cable, lift and draw, sway."""
    bases = load_placement()
    T_base_world = np.linalg.inv(bases["right"])
    grasp = np.array([0.75 * LAYOUT.cable_length, 0.0, LAYOUT.cable_radius])
    n = int(round(seconds * 1000)) + 1
    t = np.arange(n) * 1e-3
    s = np.clip(t / 1.5, 0.0, 1.0)
    s = s * s * (3 - 2 * s)  # smooth start and stop
    points = grasp + s[:, None] * [-0.15, 0.0, 0.15]
    points[:, 1] += 0.03 * np.sin(2 * np.pi * 0.4 * np.maximum(t - 1.5, 0.0))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]  # jaw down, closing across the cable
    T[:, :3, 3] = points
    q = IkSolver(ROBOT).solve_trajectory(T_base_world @ T, Q_HOME).q
    assert np.abs(np.diff(q, axis=0)).max() < 3e-3, "the cell path's IK jumps"  # < 3 rad/s
    return q


def cell_rtf(engine: str, rate: float, iterations: int, seconds: float) -> float:
    bases = load_placement()
    path = cell_path(seconds)
    body = franka_pair(engine, bases, {"left": Q_HOME, "right": path[0]})
    with TaskWorld(LAYOUT, body, physics_rate_hz=rate, solver_iterations=iterations, engine=engine) as world:
        recorder = SensorRecorder(world, RecorderConfig(), np.random.default_rng(0))
        world.close_jaw("right")
        n = int(seconds * rate)
        dq = np.gradient(path, 1e-3, axis=0)
        t0 = time.perf_counter()
        for i in range(n):
            k = min(int(round((i + 1) / rate * 1000)), len(path) - 1)
            world.step({"left": (Q_HOME, np.zeros(7)), "right": (path[k], dq[k])})
            recorder.record()
        return seconds / (time.perf_counter() - t0)


def bare_panda_rtf(engine: str, rate: float, iterations: int, seconds: float, arms: int = 1) -> float:
    """``arms`` bare Pandas (no cable, no board contacts) following smooth joint motions."""
    if engine == "mujoco":
        return _bare_mujoco_rtf(rate, iterations, seconds, arms)
    import pybullet
    from pybullet_utils import bullet_client

    from tacumi_transfer.sim import SimFranka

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


def _bare_mujoco_rtf(rate: float, iterations: int, seconds: float, arms: int) -> float:
    from tacumi_transfer.sim.mujoco_bodies import MujocoFrankaPair
    from tacumi_transfer.sim.mujoco_scene import MujocoCableWorld, mujoco

    world = MujocoCableWorld(LAYOUT, time_step=1 / rate, solver_iterations=iterations, settle_s=0.0)
    for j in range(LAYOUT.n_links):  # a cable that neither moves nor touches: the arms' cost alone
        world.spec.delete(world.spec.body(f"cable{j}").first_joint())
        world.spec.body(f"cable{j}").first_geom().contype = 0
    body = MujocoFrankaPair(load_placement(), {"left": Q_HOME, "right": Q_HOME})
    body.attach(world)
    world.finalize()
    body.bind()
    moving = ["right", "left"][:arms]
    n = int(seconds * rate)
    t0 = time.perf_counter()
    for i in range(n):
        body.apply({a: _targets(i / rate) for a in moving})
        mujoco.mj_step(world.model, world.data)
    return seconds / (time.perf_counter() - t0)


def cable_only_rtf(engine: str, rate: float, iterations: int, seconds: float) -> float:
    from tacumi_transfer.sim.engines import human_hands

    with TaskWorld(LAYOUT, human_hands(engine), physics_rate_hz=rate, solver_iterations=iterations,
                   engine=engine) as world:
        n = int(seconds * rate)
        t0 = time.perf_counter()
        for _ in range(n):
            world.cable.step()
        return seconds / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--configs", default="240:30,1000:30,1000:10",
                    help="physics rate (Hz):solver iterations pairs, comma-separated")
    ap.add_argument("--engines", default=",".join(ENGINES), help="comma-separated, of: " + ", ".join(ENGINES))
    ap.add_argument("--scenes", default="cell,bare_panda,two_bare_pandas,cable_only")
    args = ap.parse_args(argv)
    rows = []
    configs = [(float(r), int(i)) for r, i in (c.split(":") for c in args.configs.split(","))]
    scenes: dict[str, Callable[..., float]] = {"cell": cell_rtf, "bare_panda": bare_panda_rtf,
              "two_bare_pandas": functools.partial(bare_panda_rtf, arms=2), "cable_only": cable_only_rtf}
    for engine in args.engines.split(","):
        for rate, iterations in configs:
            row: dict = {"engine": engine, "physics_rate_hz": rate, "solver_iterations": iterations}
            for name in args.scenes.split(","):
                rtf = statistics.median(scenes[name](engine, rate, iterations, args.seconds)
                                        for _ in range(args.runs))
                row[f"{name}_rtf"] = rtf
                row[f"{name}_us_per_step"] = 1e6 / (rtf * rate)
            rows.append(row)
            print(json.dumps(row))
    out = {"benchmark": "replay", "seconds": args.seconds, "runs": args.runs, "rows": rows}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
