"""Sequence models over per-frame feature windows ``(B, L, D) -> (B, L, C)`` logits.

- :class:`BiLSTM`: the seed paper's model, three layers of 128 per direction, dropout, linear.
- :class:`TCN`: stacked residual blocks of dilated 1-D convolutions (GELU, LayerNorm).
- :class:`TransformerSeg`: linear input projection, sinusoidal positional encoding, L encoder layers.
- :class:`MultiStageTCN` (ours, beyond the paper): a TCN stage followed by refinement
  stages on the previous stage's probabilities, trained with the MS-TCN smoothing
  loss (truncated MSE of log-probabilities between neighbouring frames).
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


class _ResidualBlock(nn.Module):
    def __init__(self, channels: int, dilation: int, dropout: float):
        super().__init__()
        self.conv = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.norm = nn.LayerNorm(channels)
        self.act = nn.GELU()
        self.drop = nn.Dropout(dropout)
        self.out = nn.Conv1d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, L)
        h = self.conv(x).transpose(1, 2)
        h = self.drop(self.act(self.norm(h))).transpose(1, 2)
        return x + self.out(h)


class TCN(nn.Module):
    def __init__(self, in_dim: int, n_classes: int, channels: int = 64, blocks: int = 6, dropout: float = 0.2):
        super().__init__()
        self.inp = nn.Conv1d(in_dim, channels, 1)
        self.blocks = nn.Sequential(*[_ResidualBlock(channels, 2 ** i, dropout) for i in range(blocks)])
        self.head = nn.Conv1d(channels, n_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.blocks(self.inp(x.transpose(1, 2)))).transpose(1, 2)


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


class MultiStageTCN(nn.Module):
    """Stage 1 on the features, then refinement stages on softmax outputs; returns every stage's logits."""

    def __init__(self, in_dim: int, n_classes: int, stages: int = 3, channels: int = 64, blocks: int = 6):
        super().__init__()
        self.stages = nn.ModuleList([TCN(in_dim, n_classes, channels, blocks)] +
                                    [TCN(n_classes, n_classes, channels, blocks) for _ in range(stages - 1)])

    def forward_stages(self, x: torch.Tensor) -> list[torch.Tensor]:
        outs = [self.stages[0](x)]
        for stage in self.stages[1:]:
            outs.append(stage(torch.softmax(outs[-1], dim=-1)))
        return outs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_stages(x)[-1]


def smoothing_loss(logits: torch.Tensor, tau: float = 4.0) -> torch.Tensor:
    """MS-TCN's truncated MSE over neighbouring frames' log-probabilities (gradient stopped on the earlier)."""
    logp = torch.log_softmax(logits, dim=-1)
    diff = (logp[:, 1:] - logp[:, :-1].detach()) ** 2
    return torch.clamp(diff, max=tau ** 2).mean()


ARCHITECTURES = {"bilstm": BiLSTM, "tcn": TCN, "transformer": TransformerSeg, "mstcn": MultiStageTCN}


def build_model(name: str, in_dim: int, n_classes: int) -> nn.Module:
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {name!r} (choose {', '.join(ARCHITECTURES)})")
    return ARCHITECTURES[name](in_dim, n_classes)
