"""The Rerun file recording that the training callbacks of every package share."""

from __future__ import annotations

import os

import lightning.pytorch as pl
import rerun as rr

from data.output import close_stream, file_stream


class RecordingCallback(pl.Callback):
    """A subclass sets ``application_id`` and logs to ``self.rec`` (None when switched off or on a non-zero rank).

    Opens a ``.rrd`` file stream at setup and closes it at teardown; ``path=None`` switches it off."""

    application_id = "daft-rl"

    def __init__(self, path: str | None = None) -> None:
        super().__init__()
        self.path = path
        self.rec: rr.RecordingStream | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if self.path is None or self.rec is not None or trainer.global_rank != 0:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        self.rec = file_stream(self.application_id, self.path, recording_id=f"{stage}-{os.getpid()}")

    def log_metrics(self, trainer: pl.Trainer, prefixes: tuple[str, ...] = ("",)) -> None:
        """Log the trainer's scalar metrics whose names start with one of ``prefixes`` at the current step."""
        assert self.rec is not None
        self.rec.set_time("step", sequence=trainer.global_step)
        for name, value in trainer.callback_metrics.items():
            if name.startswith(prefixes) and value.numel() == 1:
                self.rec.log(f"metrics/{name}", rr.Scalars(float(value)))

    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        if self.rec is not None:
            close_stream(self.rec)
            self.rec = None
