"""``daft-perception encode``: per-frame object features of a trajectory file, for the world model.

Each episode is encoded as one sequence (slot k follows one object through the episode) and written through
``data.datasets.features.FeatureWriter``: the output is the input trajectory file with the slot datasets beside
its frames (format, dtypes and layout in ``data/datasets/features.py``), which the world model reads in pixel
mode (``--data.features_key slots``).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from data import TrajectoryDataset
from data.datasets.features import FeatureLayout, FeatureWriter, default_attribute_dim
from perception.datamodule import IMAGE_KEYS, TRUTH_KEYS, has_masks, resize_frames
from perception.metrics import match_slots
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput


def episode_frames(path: str | os.PathLike, model: ObjectCentricModule, resize: str | None = None,
                   episodes: Sequence[int] | None = None) -> Iterator[tuple[int, int, int, dict[str, torch.Tensor]]]:
    """Yield (episode, start row, end row, batch) per episode (default all): ``image`` (T, C, H, W) at the model's
    size, plus ``masks`` (T, H, W), ``valid`` and ``classes`` (T, O) when the file has ground truth. Frames of
    another size are resized with the image interpolation ``resize`` (as in training), or refused when ``None``."""
    keys = IMAGE_KEYS + (TRUTH_KEYS if has_masks(path) else ())
    dataset = TrajectoryDataset(path, keys=keys)
    c, h, w = model.image_shape
    if tuple(dataset.image_shape) != (h, w) and resize is None:
        raise ValueError(f"the model expects {h}x{w} images but {path} holds {dataset.image_shape[0]}x"
                         f"{dataset.image_shape[1]} (give resize, an image interpolation, to resize them)")
    episodes = list(range(dataset.num_episodes)) if episodes is None else list(episodes)
    missing = [e for e in episodes if not 0 <= e < dataset.num_episodes]
    if missing:
        raise ValueError(f"{path} has {dataset.num_episodes} episodes; no episode {missing}")
    starts = np.concatenate([[0], dataset.episode_ends[:-1]])
    for episode in episodes:
        start, end = int(starts[episode]), int(dataset.episode_ends[episode])
        rows = [dataset[i] for i in range(start, end)]
        batch = {key: torch.stack([r[key] for r in rows]) for key in rows[0]}
        if resize is not None:
            batch = resize_frames(batch, (h, w), resize)
        model.check_images(batch["image"])
        yield episode, start, end, batch


@torch.no_grad()
def encode_episode(model: ObjectCentricModule, batch: dict[str, torch.Tensor]) -> tuple[ObjectsOutput, torch.Tensor]:
    """Encode one episode as a sequence; returns the (T, ...) output and the matched objects (T, K)."""
    device = next(model.parameters()).device
    out = model.encode_sequence(batch["image"][None].to(device))
    out = ObjectsOutput(**{k: (v[0].cpu() if v is not None else None) for k, v in vars(out).items()})
    num_slots = out.slots.shape[-2]
    if "masks" in batch:
        matches = match_slots(out.pred_ids, batch["masks"], num_slots, batch["classes"].shape[-1])
    else:
        matches = torch.full((out.slots.shape[0], num_slots), -1, dtype=torch.int64)
    return out, matches


def encode_file(model: ObjectCentricModule, data_path: str | os.PathLike, out_path: str | os.PathLike,
                checkpoint: str = "", resize: str | None = None, attribute_dim: int | None = None) -> Path:
    """Write the features of every frame of ``data_path`` to ``out_path`` (atomically, creating its folder); returns
    ``out_path``. ``attribute_dim``: numbers per attribute of a slot, recorded for the world model (default
    ``default_attribute_dim``)."""
    _, h, w = model.image_shape
    episodes = tqdm(episode_frames(data_path, model, resize), total=TrajectoryDataset(data_path, keys=IMAGE_KEYS).num_episodes,
                    desc="encode", unit="episode", disable=None)  # None: shown on a terminal only
    encoded = ((start, *encode_episode(model, batch)) for _, start, _, batch in episodes)
    first = next(encoded)
    k, d = first[1].slots.shape[-2:]
    layout = FeatureLayout(k, d, attribute_dim or default_attribute_dim(d), (h, w), "sequence",
                           f"{type(model).__module__}.{type(model).__qualname__}", str(checkpoint), str(data_path),
                           has_masks(data_path))
    with FeatureWriter(out_path, data_path, layout) as writer:
        for start, out, matches in itertools.chain([first], encoded):
            empty = out.class_logits.shape[-1] - 1
            classes = out.class_logits.argmax(-1)
            writer.write(start, out.slots.float().numpy(), out.masks[:, :, 0].float().numpy(),
                         torch.where(classes == empty, -1, classes).numpy(), matches.numpy())
    return Path(out_path)
