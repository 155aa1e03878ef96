"""``daft-perception encode``: per-frame object features of a trajectory file, for the world model.

Output: one HDF5 file with the rows (frames) of the input, episode by episode, each episode encoded as one
sequence (slot k follows one object through the episode):

==================  ======================  =============================================================
dataset             shape / dtype           meaning
==================  ======================  =============================================================
``slots``           (N, K, D) float32       object feature vector of slot k
``slot_masks``      (N, K, H, W) uint8      mask of slot k, ``round(255 * alpha)``; sums to ~255 over K
``slot_classes``    (N, K) int64            predicted class (index into ``class_names``), -1 empty
``matched_objects`` (N, K) int64            ground-truth object matched to slot k (Hungarian on mask IoU),
                                            -1 none (or no ground truth in the input)
(the input's)       as in the input         every dataset of the input trajectory file, copied as it is
==================  ======================  =============================================================

So the output is itself a trajectory file (``data.datasets``) with the slots beside the frames, which the
world model reads in pixel mode (``--data.features_key slots``).

File attributes: the input's, and ``format`` ("daft-perception-features"), ``format_version``, ``checkpoint``
(path), ``model_class``, ``source`` (input path), ``num_slots``, ``slot_dim``, ``resolution`` (H, W),
``has_ground_truth``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import h5py
import numpy as np
import torch
from tqdm import tqdm

from data import TrajectoryDataset
from perception.datamodule import IMAGE_KEYS, TRUTH_KEYS, has_masks, resize_frames
from perception.metrics import match_slots
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput

FORMAT, FORMAT_VERSION = "daft-perception-features", 2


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
                checkpoint: str = "", resize: str | None = None) -> Path:
    """Write the features of every frame of ``data_path`` to ``out_path`` (atomically, creating its folder); returns
    ``out_path``."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    dataset = TrajectoryDataset(data_path, keys=IMAGE_KEYS)
    n = int(dataset.episode_ends[-1])
    _, h, w = model.image_shape
    with h5py.File(tmp, "w") as f, h5py.File(data_path, "r") as src:
        created = False
        episodes = tqdm(episode_frames(data_path, model, resize), total=dataset.num_episodes, desc="encode",
                        unit="episode", disable=None)  # None: shown on a terminal only
        for _, start, end, batch in episodes:
            out, matches = encode_episode(model, batch)
            k, d = out.slots.shape[-2:]
            if not created:
                f.create_dataset("slots", (n, k, d), np.float32, chunks=(min(n, 64), k, d))
                f.create_dataset("slot_masks", (n, k, h, w), np.uint8, chunks=(min(n, 16), k, h, w), compression="lzf")
                f.create_dataset("slot_classes", (n, k), np.int64)
                f.create_dataset("matched_objects", (n, k), np.int64)
                created = True
            empty = out.class_logits.shape[-1] - 1
            classes = out.class_logits.argmax(-1)
            f["slots"][start:end] = out.slots.float().numpy()
            f["slot_masks"][start:end] = (out.masks[:, :, 0].float() * 255).round().to(torch.uint8).numpy()
            f["slot_classes"][start:end] = torch.where(classes == empty, -1, classes).numpy()
            f["matched_objects"][start:end] = matches.numpy()
        for key in src:
            if key not in f:  # an encoded input's own slots are replaced
                src.copy(src[key], f, name=key)  # chunks and compression as they are, without decoding in memory
        f.attrs.update(src.attrs)
        f.attrs.update({
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "checkpoint": str(checkpoint),
            "model_class": f"{type(model).__module__}.{type(model).__qualname__}",
            "source": str(data_path),
            "num_slots": k,
            "slot_dim": d,
            "resolution": [h, w],
            "has_ground_truth": "masks" in src,
        })
    os.replace(tmp, out_path)
    return out_path
