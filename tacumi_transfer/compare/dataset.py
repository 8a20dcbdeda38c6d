"""A dataset's wrench comparison: every demo against its replay, pooled into one answer.

``compare DEMOS/ REPLAYS/ --out OUT/`` pairs each demo ``<name>.h5`` with the replay of the same
name (and, with ``--floor``, the nudged replay of that name) and compares each pair as ``compare``
does one (:func:`~tacumi_transfer.compare.api.compare_episodes`). Per demo it writes the report,
``OUT/<name>.json`` (what ``compare --json`` prints), and the paired samples the mount estimate was
fitted to, ``OUT/<name>.mount.npz``, so a resumed run pools demos it did not recompute.

The dataset summary (:func:`dataset_summary`):

- **verdicts**: how many demos transfer, are marginal or do not transfer, each with its first reason;
- **force NRMSE** (whole demo, and the per-skill median) over the demos: mean, sample sd (ddof 1),
  median, and the same for the repeatability floor where nudged replays were given;
- **task events**: how many of the demos' grasps, releases and clip captures the replays re-enact,
  and which demos lost one;
- **one F/T-mount estimate** from every demo's usable samples pooled
  (:func:`~tacumi_transfer.compare.mount.pooled_mount_estimate`): one rig has one mount, so the
  demos are repeated measurements of one correction. Each demo's samples keep their own bootstrap
  blocks, so the interval reflects the spread between demos as well as within them;
- **the rig's faults** (:mod:`.rig`): that mount estimate and the demos' force scales pooled, named once
  for the rig; a rig fault caps every demo's verdict in the answer at ``marginal`` and leads its
  calibration reasons (``per_demo``: ``overall`` as the dataset answers, ``own_overall`` as the demo alone
  did).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..errors import InputError
from ..stats import spread
from .mount import MountOptions, MountSamples, pooled_mount_estimate
from .rig import rig_faults, with_rig

SAMPLE_FIELDS = ("demo_tcp", "replay_tcp", "time", "T_tcp_G", "demo_bias_sd_G")
OPTIONAL_FIELDS = ("demo_bow_G", "demo_jacobian_G")
"""Saved where the samples carry them; files written before either existed load without (None)."""


def save_mount_samples(path: str | Path, samples: dict[str, MountSamples]) -> None:
    """``{comparison: samples}`` (``calibrated``, ``injected``) as one ``.npz``, atomically (no pickles); the drift
    bow (``demo_bow_G``) and the payload coupling (``demo_jacobian_G``) where the samples carry them."""
    arrays = {f"{name}.{f}": np.asarray(getattr(s, f), dtype=np.float64)
              for name, s in samples.items() for f in SAMPLE_FIELDS}
    for f in OPTIONAL_FIELDS:
        arrays |= {f"{name}.{f}": np.asarray(getattr(s, f), dtype=np.float64)
                   for name, s in samples.items() if getattr(s, f) is not None}
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as the allow_pickle flag


def load_mount_samples(path: str | Path) -> dict[str, MountSamples]:
    """What :func:`save_mount_samples` wrote; a damaged file is refused naming it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            names = sorted({k.split(".")[0] for k in data.files})
            # files written before demo_bias_sd_G existed load with an exact demo side (zeros)
            out = {}
            for n in names:
                fields = {f: np.asarray(data[f"{n}.{f}"]) if f"{n}.{f}" in data.files else np.zeros(6)
                          for f in SAMPLE_FIELDS}
                bow, jacobian = (np.asarray(data[f"{n}.{f}"]) if f"{n}.{f}" in data.files else None
                                 for f in OPTIONAL_FIELDS)
                out[n] = MountSamples(**fields, demo_bow_G=bow, demo_jacobian_G=jacobian)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"unreadable mount samples: {exc}", file=str(path)) from None
    for name, s in out.items():
        n = len(s.time)
        if (s.demo_tcp.shape != (n, 6) or s.replay_tcp.shape != (n, 6) or s.T_tcp_G.shape != (4, 4)
                or (s.demo_bow_G is not None and s.demo_bow_G.shape != (n, 6))
                or (s.demo_jacobian_G is not None and s.demo_jacobian_G.shape != (n, 6, 3))):
            raise InputError(f"mount samples of {name!r} are mis-shaped", file=str(path))
    return out


def _median(values: list[float | None]) -> float | None:
    v = np.array([x for x in values if x is not None], dtype=float)
    return float(np.median(v)) if len(v) else None


def dataset_summary(reports: dict[str, dict], samples: dict[str, dict[str, MountSamples]],
                    options: MountOptions | None = None) -> dict:
    """The dataset's answer from per-demo ``compare`` reports and their mount samples (module docstring).

    ``reports``: ``{demo name: CompareReport.summary()}``; ``samples``: ``{demo name: {comparison:
    MountSamples}}``. Strict-JSON data.
    """
    out: dict = {"demos": len(reports)}
    for comparison in ("calibrated", "injected"):
        parts = {n: r[comparison] for n, r in reports.items() if r.get(comparison)}
        if not parts:
            continue
        pooled = [samples[n][comparison] for n in sorted(parts) if comparison in samples.get(n, {})]
        estimate = pooled_mount_estimate(pooled, options or MountOptions()) if pooled else None
        rig = rig_faults([p["test"]["calibration"] for p in parts.values() if p.get("test")], estimate,
                         [p.get("payload_check") for p in parts.values()])
        verdicts = {n: with_rig(p.get("verdict"), rig) for n, p in parts.items()}
        overall = {n: v["overall"] for n, v in verdicts.items() if v}
        counts = {v: sum(o == v for o in overall.values()) for v in ("transfers", "marginal", "does_not_transfer")}
        nrmse = [p["overall"]["force_nrmse"] for p in parts.values()]
        skill = [p["skill_force_nrmse"]["median"] for p in parts.values()]
        events = [e for p in parts.values() for e in p.get("events", [])]
        lost = sorted(n for n, p in parts.items() if any(not e["ok"] for e in p.get("events", [])))
        block = {
            "verdicts": counts,
            "per_demo": {n: {"overall": overall.get(n),
                             "own_overall": (verdicts[n] or {}).get("own_overall", overall.get(n)),
                             "first_reason": next(iter((verdicts[n] or {}).get("reasons") or []), None),
                             "force_nrmse": parts[n]["overall"]["force_nrmse"],
                             "skill_median": parts[n]["skill_force_nrmse"]["median"]} for n in sorted(parts)},
            "force_nrmse": spread(nrmse) | {"median": _median(nrmse)},
            "skill_median_force_nrmse": spread(skill) | {"median": _median(skill)},
            "events": {"total": len(events), "re_enacted": sum(bool(e["ok"]) for e in events),
                       "demos_with_a_failed_event": lost},
            "rig": rig.as_dict(),
        }
        floors = [p["floor"]["force_nrmse"] for p in parts.values() if p.get("floor")]
        if floors:
            block["floor_force_nrmse"] = spread(floors) | {"median": _median(floors)}
        if estimate is not None:
            block["calibration_estimate"] = estimate.as_dict() | {"demos_pooled": len(pooled)}
        out[comparison] = block
    return out
