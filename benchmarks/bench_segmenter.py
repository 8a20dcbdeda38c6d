"""Segmenter speed on 2 cores: training time per epoch on 30k frames, and inference frames/s.

    python benchmarks/bench_segmenter.py [--frames 30000] [--dim 532]

Uses random 532-D features (the feature extractor's cost is separate: its cache
makes it one-off) in 26 sequences, windows of 50 frames every 10, idle windows
kept; each architecture gets one timed epoch and a soft-voted inference pass.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from tacumi_transfer.segmentation.features import FeatureConfig
from tacumi_transfer.segmentation.train import Sequence, TrainConfig, train_segmenter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=30000)
    parser.add_argument("--dim", type=int, default=532)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    per = args.frames // 26
    seqs = [Sequence(f"s{i}", rng.normal(size=(per, args.dim)).astype(np.float32),
                     rng.integers(0, 5, per)) for i in range(26)]
    out = {"frames": per * 26, "dim": args.dim, "threads": args.threads}
    for arch in ("bilstm", "tcn", "transformer", "mstcn"):
        t0 = time.perf_counter()
        seg, info = train_segmenter(seqs, [], FeatureConfig(), TrainConfig(arch=arch, epochs=1, max_idle_fraction=None),
                                    progress=False)
        epoch_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s in seqs:
            seg.predict(s.features)
        infer = per * 26 / (time.perf_counter() - t0)
        out[arch] = {"train_s_per_epoch": epoch_s, "windows": info["train_windows"], "inference_frames_per_s": infer}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
