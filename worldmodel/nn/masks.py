"""Learnable binary masks: Bernoulli logits sampled with a (straight-through) Gumbel-sigmoid.

A mask entry is an edge of a graph. Training samples a relaxed Bernoulli (logistic noise added to the logit,
squashed with a temperature); evaluation thresholds the logit at zero, so a trained graph is a plain binary
matrix. The L1 penalty is the expected number of edges (the sum of the edge probabilities).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

FIXED_LOGIT = 10.0  # logit magnitude of a mask fixed on or off


def gumbel_sigmoid(
    logits: torch.Tensor, tau: float = 1.0, hard: bool = False, generator: torch.Generator | None = None,
    batch: int | None = None,
) -> torch.Tensor:
    """A relaxed Bernoulli sample of ``sigmoid(logits)``: shape ``logits.shape``, or ``(batch, *logits.shape)``
    with one independent draw per batch element.

    With ``hard=True`` the forward value is the thresholded sample and the gradient that of the soft one.
    """
    if tau <= 0:
        raise ValueError(f"tau must be positive, got {tau}")
    shape = logits.shape if batch is None else (batch, *logits.shape)
    u = torch.rand(shape, generator=generator, device=logits.device, dtype=logits.dtype)
    u = u.clamp(1e-6, 1 - 1e-6)
    soft = torch.sigmoid((logits + torch.log(u) - torch.log1p(-u)) / tau)
    if not hard:
        return soft
    return (soft > 0.5).to(soft.dtype) + soft - soft.detach()


class BernoulliMask(nn.Module):
    """A learnable binary mask of a fixed shape.

    Args:
        shape: shape of the mask, e.g. ``(k, n, n)`` for one ``n x n`` matrix per class.
        init_logit: starting logit of every entry; a positive value starts dense, so that every parent is seen
            before sparsity prunes it.
        tau: Gumbel-sigmoid temperature in training.
        straight_through: sample hard masks in training too (gradient of the soft sample).
    """

    def __init__(
        self, shape: tuple[int, ...], init_logit: float = 2.0, tau: float = 1.0, straight_through: bool = False
    ) -> None:
        super().__init__()
        self.logits = nn.Parameter(torch.full(shape, float(init_logit)))
        self.tau = tau
        self.straight_through = straight_through
        # a frozen mask always returns its hard value, in training too (later training steps)
        self.register_buffer("frozen", torch.tensor(False))
        # entries known to be on (``keep_on``); not saved: the model's constructor options set them again
        self.register_buffer("kept", torch.zeros(shape, dtype=torch.bool), persistent=False)
        # entries that cannot exist (``keep_off``, e.g. an attribute the class lacks); not saved, as ``kept``
        self.register_buffer("blocked", torch.zeros(shape, dtype=torch.bool), persistent=False)
        self.expected = False  # set by ``expected_masks``

    def keep_on(self, entries: torch.Tensor) -> None:
        """Fix ``entries`` (bool, the mask's shape) on for good, in every sample and outside the sparsity penalty."""
        self.kept |= entries.to(self.kept.device)

    def keep_off(self, entries: torch.Tensor) -> None:
        """Fix ``entries`` (bool, the mask's shape) off for good, in every sample and outside the sparsity penalty:
        edges that cannot exist, such as those of an attribute the class does not have."""
        self.blocked |= entries.to(self.blocked.device)

    def probs(self) -> torch.Tensor:
        """Edge probabilities ``sigmoid(logits)`` (1 where kept on, 0 where kept off), shape ``self.logits.shape``."""
        return torch.sigmoid(self.logits).masked_fill(self.kept, 1.0).masked_fill(self.blocked, 0.0)

    def hard(self) -> torch.Tensor:
        """The binary mask used in evaluation (``logit > 0`` or kept on, never kept off), float, ``logits.shape``."""
        return (((self.logits > 0) | self.kept) & ~self.blocked).to(self.logits.dtype)

    def l1(self) -> torch.Tensor:
        """Expected number of learned edges (the kept and blocked ones are not), a scalar: the sparsity penalty."""
        return (torch.sigmoid(self.logits) * ~(self.kept | self.blocked)).sum()

    def freeze(self) -> None:
        """Fix the mask at its hard value and stop its gradient."""
        self.frozen.fill_(True)
        self.logits.requires_grad_(False)

    def unfreeze(self, init_logit: float) -> None:
        """Learn the mask again, from every entry at ``init_logit`` (a later training step)."""
        self.frozen.fill_(False)
        with torch.no_grad():
            self.logits.fill_(float(init_logit))
        self.logits.requires_grad_(True)

    def fix(self, value: bool) -> None:
        """Fix every entry on (``True``) or off, for good: the ablations that drop a factorisation."""
        with torch.no_grad():
            self.logits.fill_(FIXED_LOGIT if value else -FIXED_LOGIT)
        self.freeze()

    def forward(self, batch: int | None = None) -> torch.Tensor:
        """A mask sample: soft (or straight-through) in training, hard in evaluation or when frozen.

        With ``batch``, shape ``(batch, *shape)``: one draw per sample in training, so that the mask gradient
        averages over the batch and no single draw removes a parent from a whole batch (which would reward
        the predictors for leaning on redundant, correlated inputs); the hard mask is broadcast.
        """
        if bool(self.frozen) or not (self.training or self.expected):
            hard = self.hard()
            return hard if batch is None else hard.expand(batch, *hard.shape)
        if self.expected:
            probs = self.probs()
            return probs if batch is None else probs.expand(batch, *probs.shape)
        sample = gumbel_sigmoid(self.logits, self.tau, hard=self.straight_through, batch=batch)
        return sample.masked_fill(self.kept, 1.0).masked_fill(self.blocked, 0.0)


@contextmanager
def expected_masks(module: nn.Module) -> Iterator[None]:
    """Within the block every unfrozen ``BernoulliMask`` of ``module`` returns its expected value, the edge
    probabilities ``sigmoid(logits)``, instead of a hard (evaluation) or sampled (training) mask."""
    masks = [m for m in module.modules() if isinstance(m, BernoulliMask)]
    for mask in masks:
        mask.expected = True
    try:
        yield
    finally:
        for mask in masks:
            mask.expected = False
