"""A Lightning callback that writes training curves and the current class template graphs to a Rerun file.

    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --rerun.path outputs/step1.rrd
"""

from __future__ import annotations

import os

import lightning.pytorch as pl
import rerun as rr

from worldmodel.show import APP_ID, log_class_graphs
from worldmodel.training import WorldModelModule


class RerunTraining(pl.Callback):
    """Log the training losses and sparsity every ``every_n_steps`` optimiser steps, and at each validation the
    validation metrics, the edge count of every class and the hard class template graphs, on the ``step`` timeline.

    Args:
        path: the ``.rrd`` file to write; ``None`` switches the callback off.
        every_n_steps: optimiser steps between two logs of the training scalars.
    """

    def __init__(self, path: str | None = None, every_n_steps: int = 50) -> None:
        super().__init__()
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be at least 1, got {every_n_steps}")
        self.path, self.every_n_steps = path, every_n_steps
        self.rec: rr.RecordingStream | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if self.path is None or self.rec is not None or trainer.global_rank != 0:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        self.rec = rr.RecordingStream(APP_ID, recording_id=f"{stage}-{os.getpid()}")
        self.rec.save(self.path)  # before any log: a stream without a sink buffers in memory

    def _log_scalars(self, trainer: pl.Trainer, prefixes: tuple[str, ...]) -> None:
        assert self.rec is not None
        self.rec.set_time("step", sequence=trainer.global_step)
        for name, value in trainer.callback_metrics.items():
            if name.startswith(prefixes) and value.numel() == 1:
                self.rec.log(f"metrics/{name}", rr.Scalars(float(value)))

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs, batch, batch_idx) -> None:
        if self.rec is not None and trainer.global_step % self.every_n_steps == 0:
            self._log_scalars(trainer, ("train/",))

    def on_validation_end(self, trainer: pl.Trainer, pl_module: WorldModelModule) -> None:
        if self.rec is None or trainer.sanity_checking:
            return
        self._log_scalars(trainer, ("val/", "graph/"))
        log_class_graphs(self.rec, pl_module.graphs())
        self.rec.flush()

    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if self.rec is not None:
            self.rec.flush()
            self.rec.disconnect()
            self.rec = None
