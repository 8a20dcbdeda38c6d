"""``calibrate ft --suggest``: do the suggested poses shrink the worst uncertainty more than random ones?

    python benchmarks/bench_suggest.py [--first 30000] [--sessions 50] [--start-poses 6] [--n 3] [--random-draws 20]
                                       [--any-orientation]

Per session (``synthetic_ft_session``'s payload, bias and noise: a Panda holding the TacUMI gripper, each
reading the mean of 500 noisy 1-kHz samples) a user has recorded ``--start-poses`` orientations, by default
all within ``--cluster-deg`` 40 deg of one gravity direction (someone who stayed near one posture: the case
``--suggest`` is for; ``--cluster-deg 0``: the session's own orientations, spread 1.2 rad). The payload fit's
*worst uncertainty* is the largest 95 % half-width over mass, centre of mass and both biases, each in its
resolution (``calibration.suggest.RESOLUTION``; the quantity ``--suggest`` lowers). Then ``--n`` poses are

- suggested by :func:`suggest_ft_poses` and recorded (fresh noise, the same payload and bias), or
- drawn at random from the same reachable candidates (``candidate_poses``), ``--random-draws`` times
  (a draw the fit refuses as degenerate is drawn again and counted),

and the fit is repeated with them added. A session's *reduction* is the worst uncertainty before minus
after; its ratio is the suggested reduction over the random draws' median reduction (the other reading of
"30 % more", ``after_ratio``: the random draws' median worst uncertainty after over the suggested one's). Sessions
whose start poses do not span the orientations ``--suggest`` needs are refused by it and counted apart. One JSON
object: the median ratio (issue 34's target: >= 1.3, "at least 30 % more"), the medians before and after,
and how often the suggestion beat the random median, with the prediction's ratio to what was achieved.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from tacumi_transfer.calibration.ft_payload import identify_payload
from tacumi_transfer.calibration.suggest import RESOLUTION, candidate_poses, suggest_ft_poses
from tacumi_transfer.errors import DegenerateMotionError, InputError
from tacumi_transfer.sim.calibration_sessions import FtSession, payload_gravity_wrench, synthetic_ft_session

FORCE_NOISE_N, TORQUE_NOISE_NM, SAMPLES_PER_POSE = 0.05, 0.002, 500
"""synthetic_ft_session's defaults: the added poses are recorded as its own were."""


def worst_uncertainty(T: np.ndarray, W: np.ndarray, g: np.ndarray) -> float:
    """The largest 95 % half-width of the payload fit over every parameter, in that parameter's resolution."""
    iv = identify_payload(T, W, g).intervals()
    ratios = [(iv["mass"][1] - iv["mass"][0]) / 2 / RESOLUTION["mass"]]
    for key in ("com", "force_bias", "torque_bias"):
        ratios += [(hi - lo) / 2 / RESOLUTION[key] for lo, hi in iv[key]]
    return float(max(ratios))


def record(session: FtSession, T_new: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Readings of the session's payload and bias at the sensor poses ``T_new``, with the session's noise."""
    W = np.stack([payload_gravity_wrench(session.payload, T[:3, :3], session.gravity_base) for T in T_new])
    W += np.concatenate([session.force_bias, session.torque_bias])
    scale = 1.0 / np.sqrt(SAMPLES_PER_POSE)
    W[:, :3] += rng.normal(0, FORCE_NOISE_N * scale, (len(W), 3))
    W[:, 3:] += rng.normal(0, TORQUE_NOISE_NM * scale, (len(W), 3))
    return W


def any_orientation_pool(count: int, seed: int, position: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` uniformly random sensor rotations at one position, reachable or not: a candidate pool whose
    suggestions bound what any reachable pool can give (joint positions and TCP poses are placeholders)."""
    from scipy.spatial.transform import Rotation

    T = np.tile(np.eye(4), (count, 1, 1))
    T[:, :3, :3] = Rotation.random(count, random_state=seed).as_matrix()
    T[:, :3, 3] = position
    return np.zeros((count, 7)), T.copy(), T


def one_session(seed: int, start_poses: int, n: int, draws: int, candidates: int, cluster_deg: float,
                any_orientation: bool = False) -> dict:
    session = synthetic_ft_session(start_poses, seed)
    T0, W0, g = session.T_base_sensor, session.wrench, session.gravity_base
    rng = np.random.default_rng(seed + 1)
    _, _, sensor = candidate_poses("panda", candidates, seed)
    pool = any_orientation_pool(2 * candidates, seed, sensor[0, :3, 3]) if any_orientation else None
    if cluster_deg > 0:  # a user who stayed near one posture: gravity within cluster_deg of its first direction
        g_dir = -sensor[:, 2, :3]
        first = rng.integers(len(sensor))
        near = np.flatnonzero(g_dir @ g_dir[first] > np.cos(np.radians(cluster_deg)))
        if len(near) < start_poses:
            return {"seed": seed, "refused": f"only {len(near)} candidates within {cluster_deg} deg"}
        T0 = sensor[rng.choice(near, start_poses, replace=False)]
        W0 = record(session, T0, rng)
    t0 = time.perf_counter()
    try:
        before = worst_uncertainty(T0, W0, g)  # the fit itself refuses orientations that cannot separate it
        poses = suggest_ft_poses(identify_payload(T0, W0, g), T0, g, n, candidates=candidates, seed=seed, pool=pool)
    except (InputError, DegenerateMotionError) as exc:
        return {"seed": seed, "refused": str(exc)}
    suggest_s = time.perf_counter() - t0
    T_s = np.array([p.T_base_sensor for p in poses])
    after = worst_uncertainty(np.concatenate([T0, T_s]), np.concatenate([W0, record(session, T_s, rng)]), g)
    random_after: list[float] = []
    random_refused = 0
    while len(random_after) < draws and random_refused < 10 * draws:
        pick = sensor[rng.choice(len(sensor), n, replace=False)]
        try:
            random_after.append(worst_uncertainty(np.concatenate([T0, pick]),
                                                  np.concatenate([W0, record(session, pick, rng)]), g))
        except DegenerateMotionError:  # the fit refuses these orientations: a user would draw again
            random_refused += 1
    random_median = float(np.median(random_after))
    gain_random = before - random_median
    return {"seed": seed, "before": before, "suggested_after": after, "predicted_after": poses[-1].worst_ratio,
            "random_after_median": random_median,
            "ratio": (before - after) / gain_random if gain_random > 0 else None,
            "after_ratio": random_median / after,
            "beats_random_median": after < random_median, "random_refused": random_refused,
            "suggest_s": suggest_s}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first", type=int, default=30000, help="first session seed (fresh: never used in development)")
    ap.add_argument("--sessions", type=int, default=50)
    ap.add_argument("--start-poses", type=int, default=6, help="orientations recorded before asking for more")
    ap.add_argument("--n", type=int, default=3, help="poses to add")
    ap.add_argument("--random-draws", type=int, default=20)
    ap.add_argument("--candidates", type=int, default=2000, help="reachable candidate poses searched")
    ap.add_argument("--cluster-deg", type=float, default=40.0,
                    help="start poses with gravity within this angle of one direction (0: random orientations "
                         "spread 1.2 rad, synthetic_ft_session's own)")
    ap.add_argument("--any-orientation", action="store_true",
                    help="suggest from 2 x --candidates uniformly random sensor rotations, reachable or not (the "
                         "random draws stay reachable): the most any candidate pool can give")
    args = ap.parse_args(argv)
    rows = [one_session(s, args.start_poses, args.n, args.random_draws, args.candidates, args.cluster_deg,
                        args.any_orientation)
            for s in range(args.first, args.first + args.sessions)]
    for row in rows:
        print(json.dumps(row), file=sys.stderr)
    done = [r for r in rows if "refused" not in r]
    ratios = [r["ratio"] for r in done if r["ratio"] is not None]
    achieved = [r["suggested_after"] / r["predicted_after"] for r in done]
    out = {"benchmark": "suggest", "first": args.first, "sessions": args.sessions, "start_poses": args.start_poses,
           "n": args.n, "random_draws": args.random_draws, "cluster_deg": args.cluster_deg,
           "any_orientation": args.any_orientation,
           "refused": len(rows) - len(done),
           "median_ratio": statistics.median(ratios) if ratios else None,
           "median_after_ratio": statistics.median(r["after_ratio"] for r in done) if done else None,
           "median_before": statistics.median(r["before"] for r in done) if done else None,
           "median_suggested_after": statistics.median(r["suggested_after"] for r in done) if done else None,
           "median_random_after": statistics.median(r["random_after_median"] for r in done) if done else None,
           "beats_random_median": sum(r["beats_random_median"] for r in done),
           "achieved_over_predicted": [min(achieved), max(achieved)] if done else None,
           "suggest_s_median": statistics.median(r["suggest_s"] for r in done) if done else None}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
