"""The cable models PyBullet offers, weighed for the replay's speed target: cost and inextensibility.

    python benchmarks/bench_cable_models.py [--seconds 3] [--runs 3]

The replay's cost is the cable's (see ``bench_replay.py``). Each variant is the
shipped cable's geometry and mass (0.8 m, 20 capsules of 3 mm radius, 60 g, on the
board) built one way, with everything else equal:

- ``articulated``: the shipped model (``sim.scene.CableWorld`` itself, as are the next two),
  one Featherstone multibody of spherical joints (bending damping by weak joint motors,
  rolling friction against creep);
- ``articulated_no_rolling``: the same without rolling friction;
- ``articulated_10``: 10 links of 8 cm;
- ``maximal``: 20 rigid capsules joined by point constraints (maximal coordinates),
  at 10, 30 and 60 solver iterations (no joint motors exist for them: no bending damping).

Per variant: the median wall time of a physics step at 240 Hz with the cable at rest on
the board, and a pull test. One end is anchored, the other held by a 60-N point constraint
whose target moves from 10 cm short of the cable's length to 3 % beyond it over 4 s; at
the end the cable's polyline (anchor, every joint, the free end) should be no longer
than the nominal 0.8 m if it is inextensible, and the hold's force should climb towards
its cap. The figures decide which variants can serve force fidelity; the speed target
needs about 0.42 ms per step for everything.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from tacumi_transfer.sim.board import BOARD_CENTER, BOARD_HALF_EXTENTS, sample_board_layout
from tacumi_transfer.sim.scene import CableWorld

LAYOUT = sample_board_layout(np.random.default_rng(0))
LENGTH, RADIUS, MASS, Z0 = LAYOUT.cable_length, LAYOUT.cable_radius, LAYOUT.cable_mass, LAYOUT.anchor[2]


def articulated(iterations: int, n: int = 20, rolling: float | None = None):
    """The shipped cable (:class:`CableWorld`) with ``n`` links and, if given, another rolling friction.

    Returns (client, end body, end link, end point in that link's inertial frame, polyline fn).
    """
    world = CableWorld(dataclasses.replace(LAYOUT, n_links=n), solver_iterations=iterations)
    if rolling is not None:
        for j in range(n):
            world.bc.changeDynamics(world.cable, j, rollingFriction=rolling)
    return world.bc, world.cable, n - 1, world._com_offset(n - 1, 1.0), world.cable_points


def _client(iterations: int):
    """A client with the shipped board (``CableWorld``'s) and nothing else."""
    bc = bullet_client.BulletClient(pybullet.DIRECT)
    bc.setGravity(0, 0, -9.81)
    bc.setTimeStep(1 / 240)
    bc.setPhysicsEngineParameter(numSolverIterations=iterations, deterministicOverlappingPairs=1)
    board = bc.createMultiBody(0, bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(BOARD_HALF_EXTENTS)), -1,
                               basePosition=list(BOARD_CENTER))
    bc.changeDynamics(board, -1, lateralFriction=0.4)
    return bc


def maximal(iterations: int, n: int = 20):
    bc, L = _client(iterations), LENGTH / n
    q_x = bc.getQuaternionFromEuler([0, np.pi / 2, 0])
    col = bc.createCollisionShape(pybullet.GEOM_CAPSULE, radius=RADIUS, height=L - 2 * RADIUS,
                                  collisionFrameOrientation=q_x)
    links = [bc.createMultiBody(MASS / n, col, -1, basePosition=[L * (i + 0.5), 0, Z0], useMaximalCoordinates=True)
             for i in range(n)]
    for body in links:
        bc.changeDynamics(body, -1, lateralFriction=0.5, linearDamping=0.2, angularDamping=0.2)
        bc.changeDynamics(body, -1, rollingFriction=0.01)
    # A point constraint from a maximal body to the world fails in PyBullet: a static multibody anchors it.
    anchor = bc.createMultiBody(0, -1, -1, basePosition=[0, 0, Z0])
    bc.createConstraint(anchor, -1, links[0], -1, pybullet.JOINT_POINT2POINT, [0, 0, 0], [0, 0, 0], [-L / 2, 0, 0])
    for a, b in itertools.pairwise(links):
        cid = bc.createConstraint(a, -1, b, -1, pybullet.JOINT_POINT2POINT, [0, 0, 0], [L / 2, 0, 0], [-L / 2, 0, 0])
        bc.changeConstraint(cid, maxForce=1e4)
    for i in range(n):
        for j in range(i + 1, n):
            bc.setCollisionFilterPair(links[i], links[j], -1, -1, 0)

    def polyline():
        pts = [[0, 0, Z0]]
        for body in links:
            p, q = bc.getBasePositionAndOrientation(body)
            pts.append(np.array(p) + np.array(bc.getMatrixFromQuaternion(q)).reshape(3, 3)[:, 0] * L / 2)
        return np.array(pts)

    return bc, links[-1], -1, [L / 2, 0, 0], polyline


def measure(build, seconds: float) -> dict:
    bc, body, link, point, polyline = build()
    for _ in range(480):
        bc.stepSimulation()
    n = int(seconds * 240)
    t0 = time.perf_counter()
    for _ in range(n):
        bc.stepSimulation()
    rest_us = (time.perf_counter() - t0) / n * 1e6
    start = np.array([LENGTH - 0.10, 0.0, Z0])
    if link >= 0:  # a multibody link: held to a world point, as the handheld generator holds it
        hold = bc.createConstraint(body, link, -1, -1, pybullet.JOINT_POINT2POINT, [0, 0, 0], point,
                                   polyline()[-1].tolist())

        def move(target):
            bc.changeConstraint(hold, target.tolist(), maxForce=60.0)
    else:  # a maximal body cannot be tied to the world: a fixed-base hand body holds it and is moved
        hand = bc.createMultiBody(0, -1, -1, basePosition=polyline()[-1].tolist())
        hold = bc.createConstraint(hand, -1, body, -1, pybullet.JOINT_POINT2POINT, [0, 0, 0], [0, 0, 0], point)
        bc.changeConstraint(hold, maxForce=60.0)

        def move(target):
            bc.resetBasePositionAndOrientation(hand, target.tolist(), [0, 0, 0, 1])
    steps = 4 * 240
    for i in range(steps):
        move(start + [(0.10 + 0.03 * LENGTH) * i / (steps - 1), 0.0, 0.0])
        bc.stepSimulation()
    force = float(np.linalg.norm(bc.getConstraintState(hold)[:3]))
    length = float(np.sum(np.linalg.norm(np.diff(polyline(), axis=0), axis=1)))
    bc.disconnect()
    return {"rest_us_per_step": rest_us, "pulled_length_m": length, "stretch": length / LENGTH - 1.0,
            "hold_force_n": force}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--variants", help="comma-separated subset of the variants (default: all)")
    args = ap.parse_args(argv)
    variants = {
        "articulated": lambda: articulated(30),
        "articulated_no_rolling": lambda: articulated(30, rolling=0.0),
        "articulated_10": lambda: articulated(30, n=10),
        "maximal_it10": lambda: maximal(10),
        "maximal_it30": lambda: maximal(30),
        "maximal_it60": lambda: maximal(60),
    }
    if args.variants:
        unknown = set(args.variants.split(",")) - set(variants)
        if unknown:
            ap.error(f"unknown variants {sorted(unknown)}; known: {', '.join(variants)}")
        variants = {k: v for k, v in variants.items() if k in args.variants.split(",")}
    rows = []
    for name, build in variants.items():
        runs = [measure(build, args.seconds) for _ in range(args.runs)]
        row = {"variant": name} | {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = {"benchmark": "cable_models", "seconds": args.seconds, "runs": args.runs, "rows": rows}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
