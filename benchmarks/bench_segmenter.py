"""Segmenter speed on 2 cores: training time per epoch on 30k frames, and inference frames/s.

    python benchmarks/bench_segmenter.py [--frames 30000] [--dim 532]

Uses random 532-D features (the feature extractor's cost is separate: its cache
makes it one-off; see bench_features.py) in 26 sequences. Each architecture is
trained for one timed epoch with its recipe (``TrainConfig.recipe``: the paper's
models on windows of 50 frames every 10, idle windows kept; ours, ``mstcn_seq``, on
whole sequences with pace augmentation), then timed on inference as ``predict`` runs
it (soft-voted windows, or one pass per sequence): the median of ``--repeats``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from tacumi_transfer.segmentation.features import FeatureConfig
from tacumi_transfer.segmentation.train import Sequence, TrainConfig, train_segmenter


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=30000)
    parser.add_argument("--dim", type=int, default=532)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--archs", default="bilstm,tcn,transformer,mstcn,mstcn_seq")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    per = args.frames // 26
    seqs = [Sequence(f"s{i}", rng.normal(size=(per, args.dim)).astype(np.float32),
                     rng.integers(0, 5, per)) for i in range(26)]
    out = {"frames": per * 26, "dim": args.dim, "threads": args.threads}
    for arch in args.archs.split(","):
        t0 = time.perf_counter()
        seg, info = train_segmenter(
            seqs, [], FeatureConfig(), TrainConfig.recipe(arch, epochs=1, max_idle_fraction=None), progress=False
        )
        epoch_s = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            for s in seqs:
                seg.predict(s.features)
            times.append(time.perf_counter() - t0)
        infer = per * 26 / statistics.median(times)
        out[arch] = {"train_s_per_epoch": epoch_s, "windows": info["train_windows"], "inference_frames_per_s": infer}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
