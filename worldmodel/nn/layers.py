"""Grouped layers: one independent set of weights per group (attribute), applied as one batched matmul.

Inside a predictor the activations are kept group-major, ``(G, N, features)``, so that every layer is a single
``baddbmm`` without the permute-and-copy an einsum over ``(N, G, features)`` would make at each layer; the
predictor converts from and to ``(..., G, features)`` once per call.
"""

from __future__ import annotations

import math

import torch
from einops import rearrange
from torch import nn


class GroupedLinear(nn.Module):
    """``G`` independent linear maps: ``(G, N, in) -> (G, N, out)``."""

    def __init__(self, groups: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1 / math.sqrt(max(in_features, 1))
        self.weight = nn.Parameter(torch.empty(groups, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(groups, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias[:, None, :], x, self.weight)


class GroupedGRUCell(nn.Module):
    """``G`` independent GRU cells (the ``torch.nn.GRUCell`` equations): inputs ``(G, N, in)``, state ``(G, N, H)``."""

    def __init__(self, groups: int, in_features: int, hidden: int) -> None:
        super().__init__()
        self.input_map = GroupedLinear(groups, in_features, 3 * hidden)
        self.hidden_map = GroupedLinear(groups, hidden, 3 * hidden)

    def forward(self, x: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        """``h=None`` is a zero state, computed without the hidden-to-hidden product."""
        xr, xz, xn = self.input_map(x).chunk(3, dim=-1)
        hr, hz, hn = (self.hidden_map.bias[:, None, :] if h is None else self.hidden_map(h)).chunk(3, dim=-1)
        r, z = torch.sigmoid(xr + hr), torch.sigmoid(xz + hz)
        n = torch.tanh(xn + r * hn)
        return (1 - z) * n if h is None else (1 - z) * n + z * h


class FactoredPredictor(nn.Module):
    """Per-group predictor of the paper's shape: 2-layer MLP, GRU, 2-layer MLP (hidden 64, GRU 128 by default).

    Each group sees only its own inputs and keeps its own recurrent state, so masking a group's inputs
    removes their influence on that group entirely.
    """

    def __init__(self, groups: int, in_features: int, out_features: int, mlp_hidden: int = 64, gru_hidden: int = 128) -> None:
        super().__init__()
        self.gru_hidden = gru_hidden
        self.encode = nn.Sequential(
            GroupedLinear(groups, in_features, mlp_hidden), nn.ELU(), GroupedLinear(groups, mlp_hidden, mlp_hidden), nn.ELU()
        )
        self.gru = GroupedGRUCell(groups, mlp_hidden, gru_hidden)
        self.decode = nn.Sequential(
            GroupedLinear(groups, gru_hidden, mlp_hidden), nn.ELU(), GroupedLinear(groups, mlp_hidden, out_features)
        )

    def forward(self, x: torch.Tensor, h: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` (..., G, in), ``h`` (..., G, H) or None (zero state) -> ``(y (..., G, out), h' (..., G, H))``."""
        lead = x.shape[:-2]
        x = rearrange(x.reshape(-1, *x.shape[-2:]), "n g i -> g n i")
        if h is not None:
            h = rearrange(h.reshape(-1, *h.shape[-2:]), "n g h -> g n h")
        h = self.gru(self.encode(x), h)  # (G, N, H)
        y = self.decode(h)  # (G, N, out)
        return (
            rearrange(y, "g n o -> n g o").reshape(*lead, *y.shape[::2]),
            rearrange(h, "g n h -> n g h").reshape(*lead, *h.shape[::2]),
        )


def mlp(*sizes: int, activation: type[nn.Module] = nn.ReLU, last_activation: bool = False) -> nn.Sequential:
    """Linear layers of ``sizes`` (in, hidden..., out) with ``activation`` between them (and after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if last_activation or i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)
