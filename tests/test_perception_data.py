"""The perception DataModule: splits, shapes, resizing, bad arguments (on the squares of ``helpers.write_squares``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from einops import rearrange

from perception.datamodule import TrajectoryFramesDataModule

from helpers import CLASS_NAMES, COLOURS, write_squares


@pytest.fixture(scope="module")
def squares(tmp_path_factory) -> str:
    return write_squares(tmp_path_factory.mktemp("squares") / "squares.h5")


def test_split_by_episode_and_shapes(squares):
    dm = TrajectoryFramesDataModule(squares, val_fraction=0.34, batch_size=4, sequence_length=3, max_val_frames=None)
    dm.setup("fit")
    assert len(dm.train_set) == 4 * 9 and len(dm.val_sets[0]) == 2 * 9
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape == (4, 3, 16, 16) and batch["image"].dtype == torch.float32
    assert batch["masks"].shape == (4, 16, 16) and batch["masks"].dtype == torch.int64
    assert batch["classes"].shape == (4, 2)
    frames, windows = dm.val_dataloader()
    window = next(iter(windows))
    assert window["image"].shape[1:] == (4, 3, 16, 16) and window["masks"].shape[1:] == (4, 16, 16)
    assert dm.class_names == CLASS_NAMES


def test_resolution_resizes_images_and_masks(squares):
    dm = TrajectoryFramesDataModule(squares, resolution=(8, 12), batch_size=2, sequence_length=0)
    dm.setup("fit")
    item = dm.train_set[0]
    assert item["image"].shape == (3, 8, 12) and item["masks"].shape == (8, 12)
    assert set(item["masks"].unique().tolist()) <= {0, 1, 2}
    assert len(dm.val_sets) == 1


def test_nearest_interpolation_keeps_image_and_masks_agreeing(squares):
    def agreement(interpolation: str) -> float:
        dm = TrajectoryFramesDataModule(squares, resolution=(7, 7), image_interpolation=interpolation, sequence_length=0)
        dm.setup("fit")
        item = dm.train_set[0]
        palette = torch.from_numpy(np.concatenate([np.zeros((1, 3)), COLOURS[item["classes"].numpy()]])).float() / 255
        expected = rearrange(palette[item["masks"]], "h w c -> c h w")  # each pixel the colour of its mask label
        return (item["image"] - expected).abs().amax(0).lt(1e-6).float().mean().item()

    assert agreement("nearest-exact") == 1.0
    assert agreement("area") < 0.9  # averaging blends object borders with the background


def test_bad_arguments(squares, tmp_path):
    with pytest.raises(ValueError, match="val_fraction"):
        TrajectoryFramesDataModule(squares, val_fraction=1.0)
    with pytest.raises(ValueError, match="unknown image interpolation 'bicubic'"):
        TrajectoryFramesDataModule(squares, image_interpolation="bicubic")
    with pytest.raises(ValueError, match="no such trajectory file"):
        TrajectoryFramesDataModule(str(tmp_path / "missing.h5"))
    dm = TrajectoryFramesDataModule(squares)
    with pytest.raises(ValueError, match="test_path"):
        dm.setup("test")
