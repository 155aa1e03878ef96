"""Tiny data and models shared by the test modules.

``write_squares`` renders coloured squares on black (class = colour) that drift one pixel per step, with instance
masks, following ``data/datasets/schema.py``; ``tiny_config`` / ``tiny_fit`` make and run a 6-step
``daft-perception fit``; ``SLOT_ATTENTION_MODEL`` and ``AIR_MODEL`` are tiny model configs for 16x16 frames;
``toy_settings`` generates datasets of the tiny ``toy_scene`` environment; ``assert_refused`` runs a command on
bad input and checks that it ends in one line with nothing it was given changed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pytest
import yaml

from data.datasets import SCHEMA_VERSION, GenerationSettings, write_dataset
from perception.cli import main as cli_main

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


SLOT_ATTENTION_MODEL = {
    "class_path": "perception.SlotAttentionAutoEncoder",
    "init_args": {"resolution": [16, 16], "num_slots": 3, "slot_dim": 16, "slot_mlp_dim": 32, "feature_dim": 16,
                  "encoder_channels": [16, 16], "encoder_kernel": 3, "decoder_channels": [16], "decoder_kernel": 3,
                  "warmup_steps": 5, "classifier_hidden": 16},
}

AIR_MODEL = {
    "class_path": "perception.AIR",
    "init_args": {"resolution": [16, 16], "max_objects": 3, "glimpse_size": 6, "z_what_dim": 4, "encoder_channels": [8, 16],
                  "code_dim": 32, "hidden_dim": 32, "baseline_width": 16, "classifier_hidden": 16, "scale_prior_mean": 0.4},
}

TOY = "toy_scene:Toy-v0"


def toy_settings(**overrides) -> GenerationSettings:
    kwargs = dict(env_id=TOY, options={"max_steps": 12}, episodes=6, steps=10, seed=3, option_choices={"num_objects": [2, 3]})
    return GenerationSettings(**{**kwargs, **overrides})


def _digest(path: Path) -> str | None:
    if path.is_dir():
        return json.dumps({str(p.relative_to(path)): _digest(p) for p in sorted(path.rglob("*")) if p.is_file()})
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def assert_refused(main: Callable, argv: list[str], capfd: pytest.CaptureFixture, inputs: Iterable = (),
                   match: str = "", code: int = 2) -> str:
    """Run ``main(argv)`` in this process and assert the refusal of bad input: exit ``code``, exactly one line on
    stderr (containing ``match``; it is returned), no traceback, and every path of ``inputs`` (files or folders)
    byte-identical afterwards (an input that did not exist still does not)."""
    inputs = [Path(p) for p in inputs]
    before = [_digest(p) for p in inputs]
    capfd.readouterr()
    try:
        result = main(argv)
    except SystemExit as exit_:
        result = exit_.code
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert result == code, f"exit {result!r}, stderr: {err}"
    assert len(lines) == 1 and "Traceback" not in err, f"stderr is not one line: {err}"
    assert match in lines[0], f"{match!r} not in {lines[0]!r}"
    assert [_digest(p) for p in inputs] == before, f"an input changed: {lines[0]}"
    return lines[0]
