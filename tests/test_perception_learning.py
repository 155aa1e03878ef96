"""A tiny Slot Attention model learns on tiny generated scenes (two coloured squares on black)."""

from __future__ import annotations

import lightning.pytorch as pl
import pytest
import torch

from perception import SlotAttentionAutoEncoder
from perception.datamodule import TrajectoryFramesDataModule

from helpers import write_squares

TINY = dict(resolution=(16, 16), num_slots=3, slot_dim=8, slot_mlp_dim=64, feature_dim=32, encoder_channels=(32, 32, 32),
            encoder_kernel=5, decoder_channels=(16, 16), decoder_kernel=3, classifier_hidden=32, warmup_steps=20, lr=1e-3)


class LossTrace(pl.Callback):
    def __init__(self) -> None:
        self.mse: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.mse.append(float(trainer.callback_metrics["train/mse"]))


def train(path: str, steps: int) -> tuple[LossTrace, dict[str, float], float]:
    """Fit for ``steps``; returns the loss trace, held-out metrics and the MSE of an all-black prediction."""
    pl.seed_everything(0)
    dm = TrajectoryFramesDataModule(path, batch_size=16, sequence_length=3, val_fraction=0.1)
    model = SlotAttentionAutoEncoder(**TINY)
    trace = LossTrace()
    trainer = pl.Trainer(max_steps=steps, limit_val_batches=0, logger=False, enable_checkpointing=False,
                         enable_progress_bar=False, enable_model_summary=False, accelerator="cpu", callbacks=[trace])
    trainer.fit(model, dm)
    evaluator = pl.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False, accelerator="cpu")
    metrics = evaluator.validate(model, dm, verbose=False)
    held_out = {k: v for m in metrics for k, v in m.items()}
    dm.setup("validate")
    black = torch.stack([dm.val_sets[0][i]["image"] for i in range(len(dm.val_sets[0]))]).pow(2).mean().item()
    return trace, held_out, black


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> str:
    return write_squares(tmp_path_factory.mktemp("learn") / "squares.h5", episodes=64, steps=8, size=16, side=5)


def test_loss_falls_and_objects_separate_within_a_few_steps(scenes):
    trace, held_out, black = train(scenes, 150)
    first, last = trace.mse[0], sum(trace.mse[-10:]) / 10
    assert last < 0.6 * first, (first, last)
    assert held_out["val/mse"] < 1.1 * black  # at least as good as predicting the background everywhere
    # untrained models of this size score 0.05-0.06 on these scenes (seeds 0-2); seeded at 0, 150 steps reach 0.35
    # (seeds 1 and 2 are slower: 0.11-0.12)
    assert held_out["val/fg_ari"] >= 0.2, held_out
    # an object keeps its slot from frame to frame more often than chance (a slot drawn at random: 1/3); seeded at
    # 0, 150 steps reach 0.62
    assert held_out["val/tracking"] > 0.5, held_out


@pytest.mark.slow
def test_segments_objects_within_a_bounded_budget(scenes):
    _, held_out, black = train(scenes, 3000)
    assert held_out["val/mse"] < 0.5 * black  # reconstructs the squares, not just the background
    assert held_out["val/fg_ari"] >= 0.5  # an untrained model scores about 0.1
