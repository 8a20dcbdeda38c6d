"""The MuJoCo cable against the PyBullet chain it is calibrated on: tension against stretch, hanging load,
and the grasp force of a scripted pull, both engines side by side.

    python benchmarks/bench_engine_cable.py [--rate 240] [--cell-seconds 6]

Both cables are 20 capsules on ball joints with 0.004 N m of joint friction and no bending or
twist stiffness (:mod:`tacumi_transfer.sim.scene`, :mod:`tacumi_transfer.sim.mujoco_scene`):

- ``pull``: a hand closes on the cable's free end (at rest straight along the board) and draws it
  along the cable's line 3 % beyond the cable's length over 3 s. At each commanded extension
  (0.5, 1, 2, 3 % of the length): the hold force (N), the polyline's stretch and the grasp's give
  (mm: how far the held cable point lies from where the jaw holds it). Both chains are
  articulated, so neither stretches: the tension-against-extension curve is the grasp's
  compliance (PyBullet: rigid constraints capped at 60 N per pad point; MuJoCo: a constraint with a
  10-ms time constant, and the cable slips from the jaw beyond 60 N).
- ``hang``: a hand closes on the cable 0.5, 0.6 and 0.7 m from the anchor, lifts it 15 cm while
  drawing it 20 cm back and holds: the vertical force at rest (N). Part of the cable lies on the
  board, held by friction, so the split is statically indeterminate within the friction cone.
- ``cell``: the replay benchmark's arm scene (``bench_replay.cell_path``: the right arm's jaw
  closes on the cable, lifts and draws it, sways it across the board): the median and 95th
  percentile of the grasp force over the motion, and the mean while it sways.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np

from tacumi_transfer.conventions import ENGINES
from tacumi_transfer.robots.placement import load_placement
from tacumi_transfer.sim import TaskWorld
from tacumi_transfer.sim.board import sample_board_layout
from tacumi_transfer.sim.engines import franka_pair, human_hands
from tacumi_transfer.transforms import homogeneous

EXTENSIONS = (0.005, 0.01, 0.02, 0.03)
HANG_AT_M = (0.5, 0.6, 0.7)


def _jaw_down(point) -> np.ndarray:
    return homogeneous(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), np.asarray(point, float))


AWAY = _jaw_down([0.9, 0.4, 0.3])


def pull(engine: str, layout, rate: float) -> dict:
    with TaskWorld(layout, human_hands(engine), physics_rate_hz=rate, engine=engine) as world:
        L = layout.cable_length
        end = world.cable.link_point(layout.n_links - 1, 0.98)
        direction = end - np.asarray(layout.anchor)
        direction[2] = 0.0
        direction /= np.linalg.norm(direction)
        start = np.asarray(layout.anchor) + direction * 0.98 * L
        start[2] = end[2]
        world.step({"left": AWAY, "right": _jaw_down(end)})
        assert world.close_jaw("right")
        n = int(3.0 * rate)
        out: dict = {}
        marks = {int(round(e / 0.03 * (n - 1))): e for e in EXTENSIONS}
        for i in range(n):
            extension = 0.03 * i / (n - 1)
            world.step({"left": AWAY, "right": _jaw_down(start + direction * (end - start) @ direction
                                                         + direction * extension * L)})
            if i in marks:
                points = world.cable.cable_points()
                length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
                grasp = world.cable.grasps.get("right")
                gap = None
                if grasp is not None:
                    T = world.T_world_tcp("right")
                    held = T[:3, :3] @ grasp.points_tcp.mean(axis=0) + T[:3, 3]
                    gap = 1e3 * float(np.linalg.norm(world.cable.link_point(grasp.link, grasp.fraction) - held))
                out[f"{marks[i]:g}"] = {"force_n": float(np.linalg.norm(world.grasp_wrench_world("right")[:3])),
                                        "stretch": length / L - 1.0, "give_mm": gap, "held": grasp is not None}
        return out


def hang(engine: str, layout, rate: float, arclength: float) -> float:
    with TaskWorld(layout, human_hands(engine), physics_rate_hz=rate, engine=engine) as world:
        link, fraction = world.cable.link_at_arclength(arclength)
        p0 = world.cable.link_point(link, fraction)
        world.step({"left": AWAY, "right": _jaw_down(p0)})
        assert world.close_jaw("right")
        n, forces = int(2.5 * rate), []
        for i in range(n):
            s = min(1.0, (i + 1) / (1.5 * rate))
            world.step({"left": AWAY, "right": _jaw_down(p0 + np.array([-0.2, 0, 0.15]) * s)})
            forces.append(world.grasp_wrench_world("right")[2])
        return float(np.mean(forces[-int(0.5 * rate):]))


def cell(engine: str, rate: float, seconds: float = 6.0) -> dict:
    from bench_replay import LAYOUT, Q_HOME, cell_path

    path = cell_path(seconds)
    dq = np.gradient(path, 1e-3, axis=0)
    body = franka_pair(engine, load_placement(), {"left": Q_HOME, "right": path[0]})
    with TaskWorld(LAYOUT, body, physics_rate_hz=rate, engine=engine) as world:
        assert world.close_jaw("right")
        forces = []
        for i in range(int(seconds * rate)):
            k = min(int(round((i + 1) / rate * 1000)), len(path) - 1)
            world.step({"left": (Q_HOME, np.zeros(7)), "right": (path[k], dq[k])})
            forces.append(np.linalg.norm(world.grasp_wrench_world("right")[:3]))
        forces_ = np.array(forces)
        sway = forces_[int(2.0 * rate):]
        return {"median_n": float(np.median(forces_)), "p95_n": float(np.percentile(forces_, 95)),
                "sway_mean_n": float(sway.mean()), "held": world.is_grasped("right")}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=240.0)
    ap.add_argument("--cell-seconds", type=float, default=6.0)
    args = ap.parse_args(argv)
    layout = sample_board_layout(np.random.default_rng(0))  # clips collide with nothing: any board will do
    rows: dict[str, dict[str, Any]] = {}
    for engine in ENGINES:
        rows[engine] = {"pull": pull(engine, layout, args.rate),
                        "hang_n": [hang(engine, layout, args.rate, s) for s in HANG_AT_M],
                        "cell": cell(engine, args.rate, args.cell_seconds)}
        print(json.dumps({"engine": engine} | rows[engine]), flush=True)
    pb, mj = rows["pybullet"], rows["mujoco"]
    ratios = {"hang": [m / p for m, p in zip(mj["hang_n"], pb["hang_n"], strict=True)],
              "cell_median": mj["cell"]["median_n"] / pb["cell"]["median_n"],
              "cell_sway": mj["cell"]["sway_mean_n"] / pb["cell"]["sway_mean_n"]}
    out = {"benchmark": "engine_cable", "rate_hz": args.rate, "hang_at_m": HANG_AT_M, "engines": rows,
           "mujoco_over_pybullet": ratios}
    print(json.dumps(out), flush=True)
    return out


if __name__ == "__main__":
    main()
