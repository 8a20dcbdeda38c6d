"""Image-encoder speed on CPU: frames/s of the tactile (ResNet-50) and camera (ResNet-18 GroupNorm)
encoders, the way :class:`FeatureExtractor` runs them, beside the variants that were weighed.

    python benchmarks/bench_features.py [--frames 512] [--size 64] [--threads 2] [--repeats 3]

Inputs are random uint8 images of the synthetic streams' sizes (tactile 40x32, camera 48x64),
resized to ``--size`` as the extractor does. Variants: ``baseline`` (no_grad, NCHW, batch 64:
the extractor before this change), ``inference_mode``, ``channels_last``, batch sizes, and
``shipped`` (what ``FeatureExtractor._images`` runs now). Each variant's output is checked
against the baseline's (max abs difference), so a faster variant cannot be a different feature.
Prints one JSON line: median frames/s per encoder and variant.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch
from torch import nn

from tacumi_transfer.segmentation.features import FeatureConfig, FeatureExtractor, camera_encoder, tactile_encoder


def _encode(encoder: nn.Module, images: np.ndarray, size: int, batch: int = 64, channels_last: bool = False,
            mode=torch.inference_mode) -> np.ndarray:
    """The extractor's resize-normalise-encode loop, with the levers weighed (``mode``: autograd off how)."""
    out = []
    with mode():
        for i in range(0, len(images), batch):
            x = torch.as_tensor(images[i:i + batch]).permute(0, 3, 1, 2).float() / 255.0
            x = nn.functional.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
            x = (x - 0.45) / 0.225
            if channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            out.append(encoder(x).numpy())
    return np.concatenate(out)


def _timed(fn, repeats: int) -> tuple[float, np.ndarray]:
    times, result = [], np.empty(0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=512)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    inputs = {"tactile": rng.integers(0, 256, (args.frames, 40, 32, 3), dtype=np.uint8),
              "camera": rng.integers(0, 256, (args.frames, 48, 64, 3), dtype=np.uint8)}
    out: dict = {"frames": args.frames, "size": args.size, "threads": args.threads, "repeats": args.repeats}
    for name, build in (("tactile", tactile_encoder), ("camera", camera_encoder)):
        torch.manual_seed(0 if name == "tactile" else 1)  # as FeatureExtractor seeds each encoder
        enc = build().eval()
        images = inputs[name]
        base_s, ref = _timed(lambda enc=enc, images=images: _encode(enc, images, args.size, mode=torch.no_grad),
                             args.repeats)
        res = {"baseline": {"frames_per_s": args.frames / base_s}}
        for label, batch, cl in (("inference_mode", 64, False), ("batch_256", 256, False),
                                 ("channels_last", 64, True), ("channels_last_batch_256", 256, True)):
            if cl:
                enc = enc.to(memory_format=torch.channels_last)
            s, y = _timed(lambda b=batch, c=cl, enc=enc, images=images: _encode(enc, images, args.size, b, c),
                          args.repeats)
            res[label] = {"frames_per_s": args.frames / s, "max_abs_diff": float(np.abs(y - ref).max())}
            enc = enc.to(memory_format=torch.contiguous_format)
        extractor = FeatureExtractor(FeatureConfig(modalities=(name,), image_size=args.size))
        shipped = getattr(extractor, name)
        s, y = _timed(lambda e=shipped, x=extractor, images=images: x._images(e, images), args.repeats)
        res["shipped"] = {"frames_per_s": args.frames / s, "max_abs_diff": float(np.abs(y - ref).max()),
                          "speedup": base_s / s}
        out[name] = res
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
