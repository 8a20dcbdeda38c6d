"""Overlay and per-skill plots of a wrench comparison (matplotlib, Agg, PNG written atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .metrics import AXES


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_comparison(results: dict, out_dir: Path) -> list[Path]:
    """``overlay.png`` (demo vs replay per axis over demo time, skills shaded by verdict) and ``skills.png``
    (per-skill force NRMSE, true and injected calibration, with the repeatability floor when given)."""
    plt = _figure()
    out_dir = Path(out_dir)
    cal = results["calibrated"]
    colours = {"match": "#d8f0d8", "marginal": "#f7ecc8", "mismatch": "#f5d0d0"}
    fig, axes = plt.subplots(6, 1, figsize=(12, 11), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, AXES, strict=True)):
        for s in cal.skills:
            ax.axvspan(s.demo_start, s.demo_end, color=colours[s.verdict], lw=0)
        ax.plot(cal.demo_time, cal.demo[:, i], ".", ms=1.5, color="k", label="demo (mapped to {R})")
        ax.plot(cal.demo_time, cal.replay[:, i], ".", ms=1.5, color="tab:blue", label="replay (simulated)")
        if "injected" in results:
            ax.plot(results["injected"].demo_time, results["injected"].demo[:, i], ".", ms=1, color="tab:red",
                    alpha=0.5, label="demo, injected calibration error")
        ax.set_ylabel(f"{name} ({'N' if i < 3 else 'Nm'})")
    axes[0].legend(loc="upper right", markerscale=6, fontsize=8)
    axes[-1].set_xlabel("demo time (s); background: per-skill verdict (green match, yellow marginal, red mismatch)")
    fig.tight_layout()
    paths = [out_dir / "overlay.png"]
    with atomic_path(paths[0]) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(12, 3.5))
    x = np.arange(len(cal.skills))
    ax.bar(x - 0.2, [s.force_nrmse for s in cal.skills], 0.4, label="true calibration")
    if "injected" in results:
        ax.bar(x + 0.2, [s.force_nrmse for s in results["injected"].skills], 0.4, label="injected error")
    if "floor" in results:
        floor = {s.index: s.force_nrmse for s in results["floor"].skills}
        ax.plot(x, [floor.get(s.index, np.nan) for s in cal.skills], "k_", ms=12, mew=2,
                label="repeatability floor (nudged replay)")
    ax.set_xticks(x, [f"{s.index}:{s.class_name[:8]}" for s in cal.skills], rotation=70, fontsize=7)
    ax.set_ylabel("force NRMSE")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "skills.png")
    with atomic_path(paths[1]) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    return paths
