"""``calibrate tracker --suggest``: do the suggested poses shrink the worst hand-eye uncertainty more than random ones?

    python benchmarks/bench_suggest_tracker.py [--first 40000] [--sessions 50] [--start-pairs 8] [--n 3]

Per session (``synthetic_hand_eye_session``: a Panda carrying the tracker, the tracking system's noise) a user
has recorded ``--start-pairs`` pose pairs. The fit's *worst uncertainty* is the largest 95 % half-width of its
own reported covariance over the 12 correction components of ``T_flange_tracker`` and ``T_base_world``, each
over its resolution (``calibration.suggest_hand_eye.RESOLUTION``: the quantity ``--suggest`` lowers). Then
``--n`` postures are

- suggested by :func:`suggest_hand_eye_poses` and recorded (the true tracker pose there, fresh noise), or
- drawn at random from the same reachable candidates (``reachable_candidates``), ``--random-draws`` times,

and the fit is repeated with them added. A session's *reduction* is the worst uncertainty before minus after;
its ratio is the suggested reduction over the random draws' median reduction. One JSON object: the median ratio
(issue 34's target: >= 1.3, "at least 30 % more"), the medians before and after, how often the suggestion beat
the random median, and what was achieved over what was predicted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from tacumi_transfer.calibration.hand_eye import HandEyeResult, solve_hand_eye
from tacumi_transfer.calibration.suggest_hand_eye import RESOLUTION, reachable_candidates, suggest_hand_eye_poses
from tacumi_transfer.sim.calibration_sessions import HandEyeSession, synthetic_hand_eye_session
from tacumi_transfer.stats import student_t
from tacumi_transfer.transforms import perturb_pose

NOISE = (1e-3, np.radians(0.1))
"""synthetic_hand_eye_session's tracker noise: the added pairs are recorded as its own were."""


def worst_uncertainty(result: HandEyeResult) -> float:
    """The fit's largest 95 % half-width over its resolution, from the fit's own covariance."""
    assert result.covariance is not None  # a session of 8+ spread pairs always has one
    half = student_t(0.95, result.dof) * np.sqrt(np.diag(result.covariance))
    scale = np.tile(np.r_[[1e3 / RESOLUTION["translation_mm"]] * 3,
                          [np.degrees(1.0) / RESOLUTION["rotation_deg"]] * 3], 2)
    return float((half * scale).max())


def record(session: HandEyeSession, flange: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The session's pairs plus the flange poses ``flange`` (K, 4, 4) recorded with fresh noise."""
    tracker = np.linalg.inv(session.Y_true) @ flange @ session.X_true
    tracker = np.stack([perturb_pose(T, rng, *NOISE) for T in tracker])
    return np.concatenate([session.T_base_flange, flange]), np.concatenate([session.T_world_tracker, tracker])


def one_session(seed: int, start_pairs: int, n: int, draws: int, candidates: int) -> dict:
    rng = np.random.default_rng(seed)
    session = synthetic_hand_eye_session(start_pairs, seed=seed)
    first = solve_hand_eye(session.T_base_flange, session.T_world_tracker)
    before = worst_uncertainty(first)
    suggested = suggest_hand_eye_poses(first, session.T_base_flange, session.T_world_tracker, n,
                                       candidates=candidates, seed=seed)
    after = worst_uncertainty(solve_hand_eye(*record(session, np.array([s.T_base_flange for s in suggested]), rng)))
    _, _, pool, _ = reachable_candidates(first, session.T_world_tracker, count=candidates, seed=seed)
    random = [worst_uncertainty(solve_hand_eye(*record(session, pool[rng.choice(len(pool), n, replace=False)], rng)))
              for _ in range(draws)]
    random_after = statistics.median(random)
    return {"seed": seed, "before": before, "suggested_after": after, "predicted_after": suggested[-1].worst_ratio,
            "random_after_median": random_after, "worst": suggested[-1].worst,
            "ratio": (before - after) / max(before - random_after, 1e-9)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first", type=int, default=40000, help="first session seed (fresh: never used in development)")
    ap.add_argument("--sessions", type=int, default=50)
    ap.add_argument("--start-pairs", type=int, default=8, help="pose pairs recorded before asking for more")
    ap.add_argument("--n", type=int, default=3, help="poses to add")
    ap.add_argument("--random-draws", type=int, default=20)
    ap.add_argument("--candidates", type=int, default=2000, help="reachable candidate postures searched")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = [one_session(seed, args.start_pairs, args.n, args.random_draws, args.candidates)
            for seed in range(args.first, args.first + args.sessions)]
    result = {"benchmark": "suggest_tracker", "first": args.first, "sessions": args.sessions, "n": args.n,
              "start_pairs": args.start_pairs,
              "ratio_median": statistics.median(r["ratio"] for r in rows),
              "before_median": statistics.median(r["before"] for r in rows),
              "suggested_after_median": statistics.median(r["suggested_after"] for r in rows),
              "random_after_median": statistics.median(r["random_after_median"] for r in rows),
              "beat_random_median": sum(r["suggested_after"] < r["random_after_median"] for r in rows),
              "achieved_over_predicted": [min(r["suggested_after"] / r["predicted_after"] for r in rows),
                                          statistics.median(r["suggested_after"] / r["predicted_after"] for r in rows),
                                          max(r["suggested_after"] / r["predicted_after"] for r in rows)],
              "wall_s": time.perf_counter() - t0}
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
