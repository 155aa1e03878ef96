"""Slot Attention (Locatello et al., 2020) with two optional stabilisers.

* ``implicit_grad``: run all but the last iteration without gradient and take one differentiable step from the
  detached slots (first-order implicit differentiation, Chang et al., 2022).
* ``learned_init``: learnable per-slot queries instead of samples from a shared Gaussian, trained with the
  straight-through trick of BO-QSA (Jia et al., 2023) so the gradient reaches the queries. That trick detaches
  the slots before the last iteration too, so in training ``learned_init`` implies ``implicit_grad`` (on
  sprites, seed 0, a run without ``implicit_grad`` gave the FG-ARI of the run with it at every validation).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from einops import repeat
from torch import Tensor, nn


@dataclass(frozen=True)
class SlotAttentionOutput:
    """Slots after the last iteration and that iteration's attention (softmax over slots)."""

    slots: Tensor  # (B, K, D)
    attn: Tensor  # (B, K, N)


class SlotAttention(nn.Module):
    """Iterative competitive attention of K slots over N input vectors.

    Args:
        num_slots: default K (another count can be passed to ``forward`` unless ``learned_init``).
        dim: slot size D.
        input_dim: size of the input vectors (defaults to ``dim``).
        iters: refinement iterations.
        hidden_dim: hidden width of the residual slot MLP.
        eps: added to the attention before the weighted mean, as in the paper.
        implicit_grad: detach the slots before the last iteration.
        learned_init: learnable per-slot initial queries (BO-QSA).
    """

    def __init__(
        self,
        num_slots: int = 7,
        dim: int = 64,
        input_dim: int | None = None,
        iters: int = 3,
        hidden_dim: int = 128,
        eps: float = 1e-8,
        implicit_grad: bool = False,
        learned_init: bool = False,
    ) -> None:
        super().__init__()
        if num_slots < 1 or iters < 1:
            raise ValueError(f"num_slots ({num_slots}) and iters ({iters}) must be at least 1")
        input_dim = input_dim or dim
        self.num_slots, self.dim, self.iters, self.eps = num_slots, dim, iters, eps
        self.implicit_grad, self.learned_init = implicit_grad, learned_init
        self.scale = dim**-0.5
        if learned_init:
            self.queries = nn.Parameter(nn.init.xavier_uniform_(torch.empty(1, num_slots, dim)))
        else:
            self.slots_mu = nn.Parameter(nn.init.xavier_uniform_(torch.empty(1, 1, dim)))
            self.slots_log_sigma = nn.Parameter(nn.init.xavier_uniform_(torch.empty(1, 1, dim)))
        self.norm_inputs = nn.LayerNorm(input_dim)
        self.norm_slots = nn.LayerNorm(dim)
        self.norm_mlp = nn.LayerNorm(dim)
        self.to_q = nn.Linear(dim, dim, bias=False)
        self.to_k = nn.Linear(input_dim, dim, bias=False)
        self.to_v = nn.Linear(input_dim, dim, bias=False)
        self.gru = nn.GRUCell(dim, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden_dim), nn.ReLU(inplace=True), nn.Linear(hidden_dim, dim))

    def initial_slots(self, batch_size: int, num_slots: int | None = None) -> Tensor:
        """Initial slots (B, K, D): the learned queries, or samples from N(mu, sigma^2) shared by all slots."""
        num_slots = num_slots or self.num_slots
        if self.learned_init:
            if num_slots != self.num_slots:
                raise ValueError(f"learned_init fixes the slot count to {self.num_slots}, got num_slots={num_slots}")
            return repeat(self.queries, "1 k d -> b k d", b=batch_size)
        mu = repeat(self.slots_mu, "1 1 d -> b k d", b=batch_size, k=num_slots)
        sigma = repeat(self.slots_log_sigma.exp(), "1 1 d -> b k d", b=batch_size, k=num_slots)
        return mu + sigma * torch.randn_like(mu)

    def step(self, slots: Tensor, k: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """One refinement: attention softmaxed over slots, weighted mean, GRU, residual MLP."""
        q = self.to_q(self.norm_slots(slots)) * self.scale  # (B, K, D)
        attn = torch.einsum("bkd,bnd->bkn", q, k).softmax(dim=1)  # (B, K, N), slots compete for each input
        weights = attn + self.eps
        weights = weights / weights.sum(dim=-1, keepdim=True)
        updates = torch.einsum("bkn,bnd->bkd", weights, v)  # (B, K, D)
        b, num_slots, d = slots.shape
        slots = self.gru(updates.reshape(b * num_slots, d), slots.reshape(b * num_slots, d)).reshape(b, num_slots, d)
        slots = slots + self.mlp(self.norm_mlp(slots))
        return slots, attn

    def forward(self, inputs: Tensor, num_slots: int | None = None, init_slots: Tensor | None = None,
                iters: int | None = None) -> SlotAttentionOutput:
        """Bind K slots to the inputs (B, N, input_dim); ``init_slots`` (B, K, D) replaces the initialisation and
        ``iters`` the number of iterations."""
        iters = self.iters if iters is None else iters
        if iters < 1:
            raise ValueError(f"iters must be at least 1, got {iters}")
        b = inputs.shape[0]
        if init_slots is None:
            init_slots = self.initial_slots(b, num_slots)
        elif init_slots.shape[0] != b or init_slots.shape[-1] != self.dim or init_slots.dim() != 3:
            raise ValueError(f"init_slots must be (B={b}, K, D={self.dim}), got {tuple(init_slots.shape)}")
        inputs = self.norm_inputs(inputs)
        k, v = self.to_k(inputs), self.to_v(inputs)  # (B, N, D)
        slots = init_slots
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.implicit_grad):
            for _ in range(iters - 1):
                slots, _ = self.step(slots, k, v)
        if self.implicit_grad:
            slots = slots.detach()
        if self.learned_init and self.training:
            # BO-QSA straight-through: the forward value is unchanged, the gradient also reaches the initial slots
            slots = slots.detach() + init_slots - init_slots.detach()
        slots, attn = self.step(slots, k, v)
        return SlotAttentionOutput(slots=slots, attn=attn)
