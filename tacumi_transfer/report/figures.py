"""Report figures for the segmentation results (matplotlib, Agg; PNG bytes)."""

from __future__ import annotations

import io

import numpy as np

from ..conventions import EVENT_CLASSES

CLASS_COLOURS = ["#cccccc", "#4c9be8", "#e8a04c", "#c05ad6", "#48b36b"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    _plt().close(fig)
    return buf.getvalue()


def confusion_png(confusions: dict[str, np.ndarray]) -> bytes:
    """Row-normalised confusion matrices side by side, one per domain."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(confusions), figsize=(4.2 * len(confusions), 3.8), squeeze=False)
    for ax, (name, cm) in zip(axes[0], confusions.items(), strict=True):
        cm = np.asarray(cm, dtype=float)
        rows = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
        ax.imshow(rows, vmin=0, vmax=1, cmap="Blues")
        for i in range(len(cm)):
            for j in range(len(cm)):
                ax.text(j, i, f"{rows[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if rows[i, j] > 0.5 else "black")
        ax.set_xticks(range(len(EVENT_CLASSES)), EVENT_CLASSES, rotation=40, ha="right", fontsize=7)
        ax.set_yticks(range(len(EVENT_CLASSES)), EVENT_CLASSES, fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("predicted", fontsize=8)
    axes[0][0].set_ylabel("ground truth", fontsize=8)
    fig.tight_layout()
    return _png(fig)


def timelines_png(rows: list[tuple[str, np.ndarray, np.ndarray]], rate_hz: float) -> bytes:
    """Ground truth vs prediction strips, one pair per ``(title, truth, prediction)``."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    plt = _plt()
    fig, axes = plt.subplots(len(rows), 1, figsize=(12, 1.3 * len(rows) + 0.6), squeeze=False)
    cmap = ListedColormap(CLASS_COLOURS)
    for ax, (title, truth, pred) in zip(axes[:, 0], rows, strict=True):
        ax.imshow(np.stack([truth, pred]), aspect="auto", cmap=cmap, vmin=0, vmax=len(EVENT_CLASSES) - 1,
                  interpolation="nearest", extent=(0, len(truth) / rate_hz, 1.5, -0.5))
        ax.set_yticks([0, 1], ["truth", "predicted"], fontsize=8)
        ax.set_title(title, fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.legend(handles=[Patch(color=c, label=n) for c, n in zip(CLASS_COLOURS, EVENT_CLASSES, strict=True)], ncol=5,
               loc="lower center", fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _png(fig)


def per_class_f1_png(rows: list[tuple[str, list[float]]]) -> bytes:
    plt = _plt()
    data = np.array([r[1] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(rows) + 1.4))
    im = ax.imshow(data, vmin=0, vmax=100, cmap="viridis", aspect="auto")
    for i in range(data.shape[0]):
        for j in range(data.shape[1]):
            ax.text(j, i, f"{data[i, j]:.0f}", ha="center", va="center", fontsize=7, color="white")
    ax.set_xticks(range(len(EVENT_CLASSES)), EVENT_CLASSES, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=8)
    fig.colorbar(im, ax=ax, label="per-class F1 (%)")
    fig.tight_layout()
    return _png(fig)
