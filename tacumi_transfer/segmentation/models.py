"""Sequence models over per-frame feature windows ``(B, L, D) -> (B, L, C)`` logits.

- :class:`BiLSTM`: the seed paper's model, three layers of 128 per direction, dropout, linear.
- :class:`TCN`: stacked residual blocks of dilated 1-D convolutions (GELU, LayerNorm).
- :class:`TransformerSeg`: linear input projection, sinusoidal positional encoding, L encoder layers.
- :class:`MultiStageTCN` (beyond the paper): a TCN stage followed by refinement
  stages on the previous stage's probabilities, trained with the MS-TCN smoothing
  loss (truncated MSE of log-probabilities between neighbouring frames). ``mstcn``
  is a 3-stage, 6-block variant trained on 50-frame windows.
- :class:`SequenceMSTCN` (``mstcn_seq``, ours): MS-TCN as published, 3 stages of 10
  dilated residual layers (a receptive field of 2047 frames, two minutes at 16.67 Hz),
  trained on whole episodes with pace and jitter augmentation
  (:meth:`~tacumi_transfer.segmentation.train.TrainConfig.recipe`).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class BiLSTM(nn.Module):
    def __init__(self, in_dim: int, n_classes: int, hidden: int = 128, layers: int = 3, dropout: float = 0.3):
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=layers, batch_first=True, bidirectional=True,
                            dropout=dropout if layers > 1 else 0.0)
        self.drop = nn.Dropout(dropout)
        self.head = nn.Linear(2 * hidden, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.drop(self.lstm(x)[0]))


def dilated_conv(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """``conv`` (3 taps, ``padding == dilation``) applied time-major: ``(B, L, C_in) -> (B, L, C_out)``.

    ``y[t] = b + W[:, :, 0] x[t - d] + W[:, :, 1] x[t] + W[:, :, 2] x[t + d]`` with zeros outside the
    sequence, exactly ``conv`` on ``x`` channels first. As one matrix product over the three shifted
    copies it runs about 2.8x faster on CPU than ``nn.Conv1d`` at 32 channels (oneDNN's small-channel
    convolution is overhead-bound), and it needs no transposes around per-frame layers.
    """
    d = conv.dilation[0]
    n = x.shape[1]
    padded = nn.functional.pad(x, (0, 0, d, d))
    taps = torch.cat([padded[:, :n], padded[:, d:d + n], padded[:, 2 * d:2 * d + n]], dim=2)
    weight = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)  # [o, k * C_in + i] = W[o, i, k]
    return nn.functional.linear(taps, weight, conv.bias)


def pointwise(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """A 1x1 ``conv`` applied time-major: ``(B, L, C_in) -> (B, L, C_out)``."""
    return nn.functional.linear(x, conv.weight[:, :, 0], conv.bias)


class _ResidualBlock(nn.Module):
    """``x + 1x1(dropout(gelu(layernorm(dilated 3-tap conv(x)))))``, time-major ``(B, L, C)``."""

    def __init__(self, channels: int, dilation: int, dropout: float):
        super().__init__()
        self.conv = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.norm = nn.LayerNorm(channels)
        self.act = nn.GELU()
        self.drop = nn.Dropout(dropout)
        self.out = nn.Conv1d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, L, C)
        return x + pointwise(self.drop(self.act(self.norm(dilated_conv(x, self.conv)))), self.out)


class TCN(nn.Module):
    def __init__(self, in_dim: int, n_classes: int, channels: int = 64, blocks: int = 6, dropout: float = 0.2):
        super().__init__()
        self.inp = nn.Conv1d(in_dim, channels, 1)
        self.blocks = nn.Sequential(*[_ResidualBlock(channels, 2 ** i, dropout) for i in range(blocks)])
        self.head = nn.Conv1d(channels, n_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return pointwise(self.blocks(pointwise(x, self.inp)), self.head)


def sinusoidal_encoding(length: int, dim: int) -> torch.Tensor:
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div[: dim // 2])
    return pe


class TransformerSeg(nn.Module):
    def __init__(self, in_dim: int, n_classes: int, d_model: int = 64, layers: int = 2, heads: int = 4,
                 dropout: float = 0.1):
        super().__init__()
        self.proj = nn.Linear(in_dim, d_model)
        layer = nn.TransformerEncoderLayer(d_model, heads, 2 * d_model, dropout, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers)
        self.head = nn.Linear(d_model, n_classes)
        self.d_model = d_model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.proj(x) + sinusoidal_encoding(x.shape[1], self.d_model).to(x)
        return self.head(self.encoder(h))


class _MultiStage(nn.Module):
    """MS-TCN's refinement (Farha and Gall, 2019): stage 1 on the features, each later stage on the softmax of
    the one before. Subclasses build ``self.stages``; no parameters here, so checkpoints keep their keys."""

    stages: nn.ModuleList

    def forward_stages(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Every stage's ``(B, L, n_classes)`` logits for ``(B, L, D)`` features (each stage has a loss)."""
        outs = [self.stages[0](x)]
        for stage in self.stages[1:]:
            outs.append(stage(torch.softmax(outs[-1], dim=-1)))
        return outs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_stages(x)[-1]


class MultiStageTCN(_MultiStage):
    """Stage 1 on the features, then refinement stages on softmax outputs; returns every stage's logits."""

    def __init__(self, in_dim: int, n_classes: int, stages: int = 3, channels: int = 64, blocks: int = 6):
        super().__init__()
        self.stages = nn.ModuleList([TCN(in_dim, n_classes, channels, blocks)] +
                                    [TCN(n_classes, n_classes, channels, blocks) for _ in range(stages - 1)])


def smoothing_loss(logits: torch.Tensor, tau: float = 4.0) -> torch.Tensor:
    """MS-TCN's truncated MSE over neighbouring frames' log-probabilities (gradient stopped on the earlier)."""
    logp = torch.log_softmax(logits, dim=-1)
    diff = (logp[:, 1:] - logp[:, :-1].detach()) ** 2
    return torch.clamp(diff, max=tau ** 2).mean()


class _DilatedResidual(nn.Module):
    """MS-TCN's layer: ``x + 1x1(dropout(relu(dilated 3-tap conv(x))))``, time-major ``(B, L, C)``, no normalisation."""

    def __init__(self, channels: int, dilation: int, dropout: float):
        super().__init__()
        self.conv = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.out = nn.Conv1d(channels, channels, 1)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, L, C)
        return x + pointwise(self.drop(torch.relu(dilated_conv(x, self.conv))), self.out)


class _Stage(nn.Module):
    def __init__(self, in_dim: int, n_classes: int, channels: int, layers: int, dropout: float):
        super().__init__()
        self.inp = nn.Conv1d(in_dim, channels, 1)
        self.layers = nn.Sequential(*[_DilatedResidual(channels, 2 ** i, dropout) for i in range(layers)])
        self.head = nn.Conv1d(channels, n_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, L, D) -> (B, L, n_classes)
        return pointwise(self.layers(pointwise(x, self.inp)), self.head)


class SequenceMSTCN(_MultiStage):
    """Ours: MS-TCN as published (Farha and Gall, 2019) at 32 channels: 3 stages of 10 dilated residual layers.

    Dilations 1..512 give each frame 2047 frames of context (two minutes at 16.67 Hz). No
    LayerNorm, and every layer runs time-major as matrix products (:func:`dilated_conv`), so
    whole episodes are predicted in one pass. The weights are ``nn.Conv1d``'s, as published.
    """

    def __init__(self, in_dim: int, n_classes: int, stages: int = 3, channels: int = 32, layers: int = 10,
                 dropout: float = 0.2):
        super().__init__()
        self.stages = nn.ModuleList([_Stage(in_dim, n_classes, channels, layers, dropout)] +
                                    [_Stage(n_classes, n_classes, channels, layers, dropout)
                                     for _ in range(stages - 1)])


ARCHITECTURES = {"bilstm": BiLSTM, "tcn": TCN, "transformer": TransformerSeg, "mstcn": MultiStageTCN,
                 "mstcn_seq": SequenceMSTCN}


def build_model(name: str, in_dim: int, n_classes: int) -> nn.Module:
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {name!r} (choose {', '.join(ARCHITECTURES)})")
    return ARCHITECTURES[name](in_dim, n_classes)
