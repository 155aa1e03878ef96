"""The divergence guard both training packages put on every ``fit``.

A run whose learning rate is far too high does not always reach a non-finite loss: it can end normally with a
loss of 1e34 and save that model. The guard stops such a run with a one-line error at the first training step
whose loss is ``factor`` times its early level beyond it (the lowest of the first ``warmup_steps`` losses, so a rate
that throws the loss up at the first step is caught at the second), or whose gradients are not finite, before the
optimizer applies them. The run stops inside that step, before any later checkpoint is written, so the last
checkpoint is the last good state, as it was.
"""

from __future__ import annotations

import math
from typing import Any

import lightning.pytorch as pl
import torch

from data.errors import UserError


class DivergenceError(UserError):
    """The training loss or its gradients ran away."""


class DivergenceGuard(pl.Callback):
    """Stop training with :class:`DivergenceError` on a runaway or non-finite loss, or non-finite gradients."""

    def __init__(self, factor: float = 1000.0, warmup_steps: int = 20) -> None:
        super().__init__()
        if factor <= 1 or warmup_steps < 1:
            raise UserError(f"divergence guard: factor must exceed 1 and warmup_steps be at least 1, got {factor} "
                            f"and {warmup_steps}")
        self.factor, self.warmup_steps = factor, warmup_steps
        self.early: list[float] = []  # the first losses of the run, kept across a resume

    def _stop(self, trainer: pl.Trainer, what: str) -> None:
        raise DivergenceError(f"training diverged at step {trainer.global_step}: {what}; lower the learning rate "
                              f"(the last checkpoint is kept as it was, from before this step)")

    def on_before_backward(self, trainer: pl.Trainer, pl_module: pl.LightningModule, loss: torch.Tensor) -> None:
        if not torch.isfinite(loss).all():  # the first sign, and the clearest to report
            self._stop(trainer, f"the loss is {float(loss.detach().float().sum())}")

    def on_before_optimizer_step(self, trainer: pl.Trainer, pl_module: pl.LightningModule, optimizer) -> None:
        if trainer.precision == "16-mixed":  # its grad scaler itself skips the steps of non-finite gradients
            return
        grads = [p.grad for p in pl_module.parameters() if p.grad is not None]
        if grads and not torch.isfinite(torch.nn.utils.get_total_norm(grads)):
            self._stop(trainer, "the gradients are not finite")

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        loss = outputs["loss"] if isinstance(outputs, dict) else outputs
        if loss is None:
            return
        value = float(loss.detach())
        if not math.isfinite(value):
            self._stop(trainer, f"the loss is {value}")
        if self.early:
            early = min(self.early)
            # a floor on the scale: an early loss near 0 would make every small rise look like a runaway
            limit = early + self.factor * max(abs(early), 1e-2)
            if value > limit:
                self._stop(trainer, f"the loss is {value:.3g}, {self.factor:g} times beyond its early level {early:.3g}")
        if len(self.early) < self.warmup_steps:
            self.early.append(value)

    def state_dict(self) -> dict[str, Any]:
        return {"early": list(self.early)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.early = list(state_dict.get("early", []))
