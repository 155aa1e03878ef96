"""``TrajectoryDataset``: frames (for perception) or windows of T steps (for world models) of a trajectory file."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from data.datasets.schema import EPISODE_ENDS, FRAME_KEYS, RGB_KEYS, STEP_KEYS
from data.datasets.store import DatasetError, open_checked

#: Item names of the file's datasets (the rest keep their file name).
_ITEM_NAMES = {"images": "image", "goal_images": "goal_image"}


class TrajectoryDataset(Dataset):
    """Frames or windows of a daft-rl trajectory file, as dicts of torch tensors.

    With ``window=None`` an item is one frame: ``image`` (3, H, W) float32 in [0, 1], ``masks`` (H, W) int64,
    ``objects`` (K, A) float32, ``valid`` (K,) bool, ``classes`` (K,) int64, and ``goal_image`` when the file has
    goal images; ``image`` and ``masks`` only where the file has them (a symbolic dataset has neither). With
    ``window=T`` an item is T steps inside one episode: the frame keys over T + 1 frames (a leading time axis) and ``actions`` (T, ...), ``rewards``, ``terminated``, ``truncated`` (T,), ``contacts``
    (T, K, K), ``action_targets`` (T,).

    Args:
        path: the HDF5 file.
        window: None for frames, else the number of steps per item.
        keys: the file datasets to read (default: all); e.g. ``("objects", "valid", "classes", "actions")``
            for a symbolic world model, which then never decompresses an image.
        episodes: indices of the episodes to use (default: all), e.g. for a split by episode.
        stride: distance in steps between the starts of consecutive windows.
    """

    def __init__(self, path: str | os.PathLike, window: int | None = None, keys: Sequence[str] | None = None, episodes: Sequence[int] | None = None, stride: int = 1) -> None:
        self.path = Path(path)
        with open_checked(self.path) as f:
            available = [k for k in (*FRAME_KEYS, *STEP_KEYS) if k in f] + [k for k in f if k not in (*FRAME_KEYS, *STEP_KEYS, EPISODE_ENDS)]
            self.episode_ends = f[EPISODE_ENDS][()]
            self.attrs = dict(f.attrs)
            #: (H, W) of the frames, None for a symbolic dataset (no ``images``).
            self.image_shape = tuple(f["images"].shape[1:3]) if "images" in f else None
            self.max_objects = f["objects"].shape[1]
        unknown = sorted(set(keys or ()) - set(available))
        if unknown:
            raise DatasetError(f"{self.path}: no datasets {unknown}; it has {available}")
        if window is not None and window < 1:
            raise ValueError(f"window must be None or >= 1, got {window}")
        self.keys = tuple(keys) if keys else tuple(available)
        self.window = window
        starts = np.concatenate([[0], self.episode_ends[:-1]])
        chosen = np.arange(self.num_episodes) if episodes is None else np.asarray(episodes, np.int64)
        if chosen.size and (chosen.min() < 0 or chosen.max() >= self.num_episodes):
            raise ValueError(f"episode indices must lie in [0, {self.num_episodes}), got {chosen.min()}..{chosen.max()}")
        if window is None:
            self.index = np.concatenate([np.arange(starts[e], self.episode_ends[e]) for e in chosen]) if chosen.size else np.zeros(0, np.int64)
        else:
            # A window starting at row s needs rows s..s+T of the same episode (its last row is a final frame).
            self.index = np.concatenate([np.arange(starts[e], self.episode_ends[e] - window, stride) for e in chosen] or [np.zeros(0, np.int64)])
        self._file: h5py.File | None = None
        self._pid: int | None = None

    @property
    def num_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return tuple(json.loads(self.attrs["attribute_names"]))

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(json.loads(self.attrs["class_names"]))

    @property
    def class_attributes(self) -> dict[str, tuple[str, ...]]:
        """The attributes each class has, for scenes whose classes differ (``{}``: every class has them all)."""
        return {c: tuple(names) for c, names in json.loads(self.attrs.get("class_attributes", "{}")).items()}

    @property
    def env_id(self) -> str:
        return str(self.attrs["env_id"])

    @property
    def env_options(self) -> dict[str, Any]:
        return json.loads(self.attrs["env_options"])

    def __len__(self) -> int:
        return len(self.index)

    def _h5(self) -> h5py.File:
        # Opened lazily per process: an h5py handle must not cross a DataLoader worker fork.
        if self._file is None or self._pid != os.getpid():
            self._file, self._pid = open_checked(self.path), os.getpid()
        return self._file

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        row = int(self.index[i])
        f = self._h5()
        item = {}
        for key in self.keys:
            is_step = key in STEP_KEYS
            if self.window is None and is_step:
                continue
            rows = slice(row, row + 1 if self.window is None else row + self.window + (not is_step))
            try:
                value = f[key][rows]
            except OSError as err:
                raise DatasetError(f"{self.path}: cannot read {key!r} rows {rows.start}..{rows.stop} (truncated or corrupt?): {err}") from None
            if self.window is None:
                value = value[0]
            item[_ITEM_NAMES.get(key, key)] = _to_tensor(key, value)
        return item

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_file": None, "_pid": None}


def holdout_episodes(num_episodes: int, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Split episode indices into (train, validation): the last ``val_fraction`` of the episodes validate.

    A positive fraction holds out at least one episode; at least one episode must remain for training.
    """
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must lie in [0, 1), got {val_fraction}")
    n_val = max(1, round(num_episodes * val_fraction)) if val_fraction > 0 else 0
    if n_val >= num_episodes:
        raise ValueError(f"{num_episodes} episode(s) are too few to hold out {n_val} for validation")
    episodes = np.arange(num_episodes)
    return episodes[: num_episodes - n_val], episodes[num_episodes - n_val :]


def _to_tensor(key: str, value: np.ndarray) -> torch.Tensor:
    if key in RGB_KEYS:
        # (..., H, W, 3) uint8 -> (..., 3, H, W) float32 in [0, 1]
        return torch.from_numpy(np.ascontiguousarray(np.moveaxis(value, -1, -3))).float().div_(255)
    if value.dtype == np.uint8 or value.dtype.kind == "i":
        return torch.from_numpy(value.astype(np.int64))
    return torch.from_numpy(value)
