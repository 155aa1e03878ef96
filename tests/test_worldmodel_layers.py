"""The grouped layers compute what one torch layer per group would."""

import torch
from torch import nn

from worldmodel.nn.layers import FactoredPredictor, GroupedGRUCell


def test_grouped_gru_cell_matches_torch_gru_cell_per_group():
    torch.manual_seed(0)
    groups, batch, features, hidden = 3, 5, 4, 6
    grouped = GroupedGRUCell(groups, features, hidden)
    x, h = torch.randn(groups, batch, features), torch.randn(groups, batch, hidden)
    out, out_zero = grouped(x, h), grouped(x, None)
    for g in range(groups):
        cell = nn.GRUCell(features, hidden)
        with torch.no_grad():  # torch stores (3H, in); the grouped weights are (in, 3H)
            cell.weight_ih.copy_(grouped.input_map.weight[g].T)
            cell.bias_ih.copy_(grouped.input_map.bias[g])
            cell.weight_hh.copy_(grouped.hidden_map.weight[g].T)
            cell.bias_hh.copy_(grouped.hidden_map.bias[g])
        torch.testing.assert_close(out[g], cell(x[g], h[g]))
        torch.testing.assert_close(out_zero[g], cell(x[g], torch.zeros(batch, hidden)))


def test_factored_predictor_groups_are_independent_and_keep_leading_shape():
    torch.manual_seed(0)
    predictor = FactoredPredictor(groups=4, in_features=3, out_features=2, mlp_hidden=8, gru_hidden=5)
    x = torch.randn(2, 3, 4, 3)  # (B, K, G, in)
    y, h = predictor(x, None)
    assert y.shape == (2, 3, 4, 2) and h.shape == (2, 3, 4, 5)
    y2, h2 = predictor(x, h)
    assert y2.shape == y.shape and not torch.allclose(h2, h)
    changed = x.clone()
    changed[..., 1, :] += 1.0  # only group 1's inputs change
    y3, _ = predictor(changed, None)
    same = [0, 2, 3]
    torch.testing.assert_close(y3[..., same, :], y[..., same, :])
    assert not torch.allclose(y3[..., 1, :], y[..., 1, :])
