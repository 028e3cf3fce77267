"""The Table-2 CNN: layer types, kernels, channels, shapes and the closed-form parameter count."""

from __future__ import annotations

import torch
from torch import nn

from diagnostics.model import TABLE2_N_PARAMS, Table2CNN

#: Table 2 of the paper: (kernel, channels) of the three Conv1D blocks; pool 4 after each.
TABLE2_CONV = [(7, 16), (5, 32), (3, 64)]


def test_layers_match_table_2():
    net = Table2CNN()
    convs = [m for m in net.modules() if isinstance(m, nn.Conv1d)]
    assert [(c.kernel_size[0], c.out_channels) for c in convs] == TABLE2_CONV
    assert convs[0].in_channels == 2
    pools = [m for m in net.modules() if isinstance(m, nn.MaxPool1d)]
    assert [p.kernel_size for p in pools] == [4, 4, 4]
    lin = [m for m in net.modules() if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(64, 32), (32, 4)]
    assert sum(isinstance(m, nn.Dropout) for m in net.modules()) == 1


def test_parameter_count_closed_form():
    expected = 0
    c_in = 2
    for k, c in TABLE2_CONV:
        expected += c_in * c * k + c
        c_in = c
    expected += 64 * 32 + 32 + 32 * 4 + 4
    net = Table2CNN()
    assert sum(p.numel() for p in net.parameters()) == expected == TABLE2_N_PARAMS == 11252


def test_shapes_for_any_input_length():
    net = Table2CNN().eval()
    for length in (64, 1000, 2000):
        x = torch.randn(3, 2, length)
        assert net(x).shape == (3, 4)
        assert net.embed(x).shape == (3, 32)
        assert torch.all(net.embed(x) >= 0)  # ReLU features
