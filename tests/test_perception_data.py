"""Tiny trajectory files for the perception tests, and tests of the perception DataModule.

``write_squares`` renders coloured squares on black (class = colour) that drift one pixel per step, with
instance masks, following ``data/datasets/schema.py``; other perception test modules import it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml
from einops import rearrange

from data.datasets import SCHEMA_VERSION, write_dataset
from perception.cli import main as cli_main
from perception.datamodule import TrajectoryFramesDataModule

COLOURS = np.array([(230, 40, 40), (40, 230, 40), (60, 90, 240)], np.uint8)  # class 0, 1, 2
CLASS_NAMES = ("red", "green", "blue")


def write_squares(path, episodes: int = 6, steps: int = 8, size: int = 16, side: int = 5, num_objects: int = 2,
                  seed: int = 0, masks: bool = True) -> str:
    """Write a trajectory file of ``num_objects`` squares; returns the path as a string."""
    rng = np.random.default_rng(seed)
    k = num_objects
    rows = []
    for _ in range(episodes):
        pos = rng.integers(0, size - side + 1, size=(k, 2))
        vel = rng.choice([-1, 1], size=(k, 2))
        classes = rng.permutation(len(COLOURS))[:k]
        ep = {key: [] for key in ("images", "masks", "objects", "valid", "classes", "actions", "rewards")}
        for t in range(steps + 1):
            m = np.zeros((size, size), np.uint8)
            for i, (x, y) in enumerate(pos):
                m[y : y + side, x : x + side] = i + 1  # later squares occlude earlier ones
            image = np.concatenate([np.zeros((1, 3), np.uint8), COLOURS[classes]])[m]
            ep["images"].append(image)
            ep["masks"].append(m)
            ep["objects"].append(pos.astype(np.float32))
            ep["valid"].append(np.ones(k, bool))
            ep["classes"].append(classes.astype(np.int64))
            ep["actions"].append(rng.integers(4) if t < steps else 0)
            ep["rewards"].append(0.0)
            bounce = (pos + vel < 0) | (pos + vel > size - side)
            vel = np.where(bounce, -vel, vel)
            pos = pos + vel
        n = steps + 1
        row = {key: np.asarray(v) for key, v in ep.items()}
        row["actions"] = row["actions"].astype(np.int64)
        row["rewards"] = row["rewards"].astype(np.float32)
        row["terminated"] = np.zeros(n, bool)
        row["truncated"] = np.arange(n) == steps - 1
        row["contacts"] = np.zeros((n, k, k), bool)
        row["action_targets"] = np.where(np.arange(n) < steps, 0, -1).astype(np.int64)
        if not masks:
            del row["masks"]
        rows.append(row)
    attrs = {
        "schema_version": SCHEMA_VERSION,
        "env_id": "test/Squares-v0",
        "env_options": json.dumps({"num_objects": k}),
        "seed": seed,
        "attribute_names": json.dumps(["x", "y"]),
        "class_names": json.dumps(list(CLASS_NAMES)),
        "generator": json.dumps({"policy": "random", "steps": steps, "episodes": episodes}),
    }
    write_dataset(path, rows, attrs)
    return str(path)


@pytest.fixture(scope="module")
def squares(tmp_path_factory) -> str:
    return write_squares(tmp_path_factory.mktemp("squares") / "squares.h5")


def tiny_config(root, model: dict):
    """Squares in ``root`` and the config of a 6-step ``daft-perception fit`` of ``model`` on them (validations at
    steps 3 and 6, checkpoints in ``root/ckpt``); returns (config path, data path)."""
    data = write_squares(root / "squares.h5", episodes=6)
    config = {
        "model": model,
        "data": {"train_path": data, "test_path": data, "batch_size": 8, "sequence_length": 3, "val_fraction": 0.34},
        "trainer": {"max_steps": 6, "val_check_interval": 3, "check_val_every_n_epoch": None, "logger": False,
                    "enable_progress_bar": False, "accelerator": "cpu", "default_root_dir": str(root / "out")},
        "checkpoint": {"dirpath": str(root / "ckpt")},
    }
    path = root / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    return path, data


def tiny_fit(root, model: dict, *extra_args: str):
    """A 6-step ``daft-perception fit`` of ``model`` on squares in ``root``; returns (config path, data path, root)."""
    path, data = tiny_config(root, model)
    cli_main(["fit", "--config", str(path), *extra_args])
    return path, data, root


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
