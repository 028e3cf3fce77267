"""The 1D CNN of the paper's Table 2 (nothing else lives here).

========  =====================  ===========  ========
layer     type                   kernel/pool  channels
========  =====================  ===========  ========
input     --                     --           2
conv1     Conv1D + ReLU          7            16
pool1     MaxPool1D              4            --
conv2     Conv1D + ReLU          5            32
pool2     MaxPool1D              4            --
conv3     Conv1D + ReLU          3            64
pool3     MaxPool1D              4            --
gap       global average pool    --           64
fc1       Linear + ReLU          --           32
dropout   Dropout(p)             --           --
fc2       Linear (logits)        --           4
========  =====================  ===========  ========

Convolutions use "same" zero padding (``k // 2``) and stride 1; pooling uses stride = window
(the paper gives neither). The dropout after ``fc1`` is the only stochastic layer, so the network
splits into a deterministic :meth:`Table2CNN.embed` (input -> 32 ReLU features) and a stochastic
:meth:`Table2CNN.head` (dropout -> logits). Monte Carlo dropout (:mod:`diagnostics.uncertainty`)
uses this split: the embedding is computed once and replicated ``K`` times before the dropout,
which is exactly equivalent to replicating the input batch ``K`` times.

Parameter count (closed form): conv ``c_in*c_out*k + c_out`` and linear ``n_in*n_out + n_out``:
240 + 2592 + 6208 + 2080 + 132 = 11,252.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["N_CLASSES", "TABLE2_N_PARAMS", "Table2CNN"]

N_CLASSES = 4
TABLE2_N_PARAMS = (2 * 16 * 7 + 16) + (16 * 32 * 5 + 32) + (32 * 64 * 3 + 64) + (64 * 32 + 32) + (32 * 4 + 4)


class Table2CNN(nn.Module):
    """Table-2 1D CNN: ``(B, 2, L)`` standardised spectra -> ``(B, 4)`` logits over H, O, I, B.

    Parameters
    ----------
    dropout:
        Drop probability of the dropout layer after ``fc1`` (paper: not given; default 0.5).
    in_channels, n_classes:
        2 (a_x, a_y) and 4 (H, O, I, B) in the paper.
    """

    def __init__(self, dropout: float = 0.5, in_channels: int = 2, n_classes: int = N_CLASSES) -> None:
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout: must lie in [0, 1) (got {dropout!r})")
        self.conv1 = nn.Conv1d(in_channels, 16, kernel_size=7, padding=3)
        self.pool1 = nn.MaxPool1d(4)
        self.conv2 = nn.Conv1d(16, 32, kernel_size=5, padding=2)
        self.pool2 = nn.MaxPool1d(4)
        self.conv3 = nn.Conv1d(32, 64, kernel_size=3, padding=1)
        self.pool3 = nn.MaxPool1d(4)
        self.gap = nn.AdaptiveAvgPool1d(1)
        self.fc1 = nn.Linear(64, 32)
        self.dropout = nn.Dropout(dropout)
        self.fc2 = nn.Linear(32, n_classes)
        self.relu = nn.ReLU()

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic part: ``(B, 2, L)`` -> ``(B, 32)`` ReLU features of ``fc1``."""
        x = self.pool1(self.relu(self.conv1(x)))
        x = self.pool2(self.relu(self.conv2(x)))
        x = self.pool3(self.relu(self.conv3(x)))
        x = self.gap(x).flatten(1)
        return self.relu(self.fc1(x))

    def head(self, h: torch.Tensor) -> torch.Tensor:
        """Stochastic part: ``(B, 32)`` -> dropout -> ``(B, 4)`` logits."""
        return self.fc2(self.dropout(h))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 2, L)`` standardised spectra -> ``(B, 4)`` logits (``head(embed(x))``)."""
        return self.head(self.embed(x))
