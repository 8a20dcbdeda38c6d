"""A franky-sim (libfranka-protocol simulator, MuJoCo FR3) server for the execute tests.

    python tests/franka_sim_server.py HOST Q1,...,Q7

Binds HOST:1337 (a loopback address the test picked), starts the arm at the given joint
posture, prints ``ready HOST`` and serves until terminated. It runs in its own process: pylibfranka
(the client) and franky-sim must not share one.
"""

from __future__ import annotations

import signal
import sys


def main() -> None:
    host = sys.argv[1]
    q0 = tuple(float(x) for x in sys.argv[2].split(","))
    import franky_sim
    from franky_sim.mujoco_simulator import MujocoSimulator

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with MujocoSimulator(enable_visualization=False) as sim:
        sim.add_robot(initial_q=q0)
        with franky_sim.SimulationServer(sim, hostname_candidates=[host]) as server:
            print(f"ready {host}", flush=True)
            server.run_forever()


if __name__ == "__main__":
    main()
