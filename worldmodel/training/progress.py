"""One printed line per validation (its headline metrics) and every ``every_n_steps`` optimiser steps (the
training loss): progress that reads in a log file, unlike a progress bar."""

from __future__ import annotations

import lightning.pytorch as pl

HEADLINE = ("val/loss", "val/state_mse", "val/open_loop_mse", "val/binding_acc", "val/shd", "val/edge_f1")


class ProgressLines(pl.Callback):
    """Print ``step S/N: train/loss ...`` every ``every_n_steps`` steps and the ``HEADLINE`` metrics that validation
    logged after each validation."""

    def __init__(self, every_n_steps: int = 500) -> None:
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be at least 1, got {every_n_steps}")
        self.every_n_steps = every_n_steps

    def _line(self, trainer: pl.Trainer, metrics: dict[str, float]) -> None:
        if not trainer.is_global_zero:  # one line per run, not per process; validation metrics are synced
            return
        total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else "?"
        shown = "  ".join(f"{k} {float(v):.4g}" for k, v in metrics.items())
        print(f"step {trainer.global_step}/{total} epoch {trainer.current_epoch}: {shown}", flush=True)

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs, batch, batch_idx: int) -> None:
        if trainer.global_step % self.every_n_steps == 0 and "train/loss" in trainer.callback_metrics:
            self._line(trainer, {"train/loss": trainer.callback_metrics["train/loss"]})

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        metrics = {k: trainer.callback_metrics[k] for k in HEADLINE if k in trainer.callback_metrics}
        if metrics:
            self._line(trainer, metrics)
