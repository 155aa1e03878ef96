"""Action binding by soft attention (paper Section 3, Step 2.1, after Biza et al. 2022).

Keys come from the objects, the query and the value from the action; ``alpha^t`` is the softmax over the
valid objects of ``k_i . q / sqrt(d)``, and object ``i`` receives ``alpha_i^t f_v(a^t)`` as its action input.
"""

from __future__ import annotations

import math

import torch
from einops import rearrange
from torch import nn

from worldmodel.nn.layers import mlp


class ActionBinding(nn.Module):
    """Soft attention from the action to the objects.

    Args:
        object_features: size of an object's input to the key network (its attributes and class one-hot).
        action_features: size of the action features.
        hidden: width of the single hidden layer of ``f_k``, ``f_q`` and ``f_v`` (paper: 128).
        key_dim: size of keys and queries.
    """

    def __init__(self, object_features: int, action_features: int, hidden: int = 128, key_dim: int = 32) -> None:
        super().__init__()
        self.key = mlp(object_features, hidden, key_dim)
        self.query = mlp(action_features, hidden, key_dim)
        self.value = mlp(action_features, hidden, action_features)
        self.scale = 1 / math.sqrt(key_dim)

    def forward(self, objects: torch.Tensor, valid: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``objects`` (B, K, F), ``valid`` (B, K) bool, ``action`` (B, A) -> ``(alpha (B, K), bound action (B, K, A))``."""
        logits = torch.einsum("bkd,bd->bk", self.key(objects), self.query(action)) * self.scale
        alpha = logits.masked_fill(~valid, float("-inf")).softmax(-1)
        alpha = torch.nan_to_num(alpha)  # a scene without any valid object binds nothing
        return alpha, rearrange(alpha, "b k -> b k 1") * rearrange(self.value(action), "b a -> b 1 a")
