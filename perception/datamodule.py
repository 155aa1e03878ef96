"""LightningDataModule over the frames (and short windows, for tracking) of daft-rl trajectory files."""

from __future__ import annotations

import os
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from torch.nn import functional as F
from torch.utils.data import DataLoader, Dataset, Subset

from data.datasets import DatasetError, TrajectoryDataset, holdout_episodes, open_checked
from data.errors import UserError

#: File datasets perception reads; ground truth is optional for scoring.
IMAGE_KEYS = ("images",)
TRUTH_KEYS = ("masks", "valid", "classes")
IMAGE_INTERPOLATIONS = ("area", "nearest-exact")  # the F.interpolate modes frames may be resized with
#: What a model trained on a file's frames depends on, beyond their size: the scene and its objects' names.
KIND_KEYS = ("env_id", "class_names", "attribute_names")


def require_file(name: str, path: str | os.PathLike) -> None:
    """Raise UserError, naming the command that makes one, unless ``path`` (given as ``name``) is a file."""
    if not Path(path).is_file():
        raise UserError(f"{name}: no such trajectory file {path}; make it with `daft-data generate` "
                        f"(perception/README.md gives the command for each config)")


def read_frames(name: str, path: str | os.PathLike) -> TrajectoryDataset:
    """The frames of the trajectory file ``path``; a missing or bad file is a one-line error naming ``name``, the
    option that gave it."""
    require_file(name, path)
    try:
        return TrajectoryDataset(path, keys=IMAGE_KEYS)
    except DatasetError as err:
        raise DatasetError(f"{name} {err}") from None


def data_kind(dataset: TrajectoryDataset) -> dict[str, str | list[str]]:
    """The kind of a trajectory file's frames (``KIND_KEYS``), as a checkpoint records it."""
    return {"env_id": dataset.env_id, "class_names": list(dataset.class_names),
            "attribute_names": list(dataset.attribute_names)}


def check_kind(name: str, dataset: TrajectoryDataset, expected: dict | None, reference: str) -> None:
    """Raise UserError when ``dataset`` (given as ``name``) is of another kind than ``expected``, the kind of
    ``reference`` (None: nothing to compare with, as for a checkpoint that does not record it)."""
    if expected is None:
        return
    found = data_kind(dataset)
    labels = {"env_id": "scene", "class_names": "classes", "attribute_names": "attributes"}
    differences = [f"{labels[key]} {_shown(found[key])}, not {_shown(expected[key])}" for key in KIND_KEYS
                   if key in expected and found[key] != expected[key]]
    if differences:
        raise UserError(f"{name} {dataset.path} does not hold the data of {reference} ({'; '.join(differences)}); "
                        f"pass a file of that scene")


def _shown(value: str | list[str]) -> str:
    return value if isinstance(value, str) else f"({', '.join(value)})"


def check_interpolation(interpolation: str) -> None:
    """Raise ValueError, naming the choices, for an image interpolation ``resize_frames`` does not offer."""
    if interpolation not in IMAGE_INTERPOLATIONS:
        raise ValueError(f"unknown image interpolation {interpolation!r}; expected one of {IMAGE_INTERPOLATIONS}")


def resize_frames(item: dict[str, torch.Tensor], resolution: tuple[int, int], interpolation: str = "area") -> dict[str, torch.Tensor]:
    """``item`` with its ``image`` (..., 3, H, W) resized by ``interpolation`` and its ``masks`` (..., H, W), if
    any, by nearest neighbour; unchanged when the image already has that size."""
    check_interpolation(interpolation)
    image = item["image"]
    if tuple(image.shape[-2:]) == tuple(resolution):
        return item
    item = dict(item)
    flat = image.reshape(-1, *image.shape[-3:])
    item["image"] = F.interpolate(flat, resolution, mode=interpolation).reshape(*image.shape[:-2], *resolution)
    if "masks" in item:
        masks = item["masks"]
        flat = masks.reshape(-1, 1, *masks.shape[-2:]).float()
        item["masks"] = F.interpolate(flat, resolution, mode="nearest-exact").long().reshape(*masks.shape[:-2], *resolution)
    return item


class Resized(Dataset):
    """Another dataset's items through ``resize_frames``."""

    def __init__(self, dataset: Dataset, resolution: tuple[int, int], interpolation: str = "area") -> None:
        self.dataset, self.resolution, self.interpolation = dataset, tuple(resolution), interpolation

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return resize_frames(self.dataset[i], self.resolution, self.interpolation)


class TrajectoryFramesDataModule(pl.LightningDataModule):
    """Frames of trajectory files for perception, split into train and validation by episode.

    Validation has two loaders: frames (reconstruction, FG-ARI, classifier accuracy) and, when
    ``sequence_length > 0``, windows of that many steps for slot-tracking consistency.

    Args:
        train_path: HDF5 trajectory file to train on.
        val_path: held-out file; when omitted, the last ``val_fraction`` of ``train_path``'s episodes.
        test_path: file for ``test`` (e.g. the test split: unseen colours, shapes, counts).
        val_fraction: share of episodes held out when ``val_path`` is omitted.
        resolution: resize frames to (H, W); the file's size when omitted.
        image_interpolation: how frames are resized: "area" (averages, so object borders blend with the
            background) or "nearest-exact" (every pixel keeps one object's colour, like the masks).
        batch_size: frames per batch.
        sequence_length: steps per tracking window (0 disables tracking validation).
        sequences_per_episode: tracking windows taken from each held-out episode.
        max_val_frames: cap on held-out frames scored per validation (evenly spaced; None = all).
        num_workers: DataLoader workers.
    """

    channels = 3  # trajectory files hold RGB frames

    def __init__(
        self,
        train_path: str,
        val_path: str | None = None,
        test_path: str | None = None,
        val_fraction: float = 0.1,
        resolution: tuple[int, int] | None = None,
        image_interpolation: str = "area",
        batch_size: int = 32,
        sequence_length: int = 5,
        sequences_per_episode: int = 2,
        max_val_frames: int | None = 512,
        num_workers: int = 0,
    ) -> None:
        super().__init__()
        if not 0 < val_fraction < 1:
            raise ValueError(f"val_fraction must lie in (0, 1), got {val_fraction}")
        if batch_size < 1 or sequence_length < 0 or sequences_per_episode < 1:
            raise ValueError(f"need batch_size >= 1, sequence_length >= 0, sequences_per_episode >= 1; got "
                             f"{batch_size}, {sequence_length}, {sequences_per_episode}")
        files = {"data.train_path": train_path, "data.val_path": val_path, "data.test_path": test_path}
        for name, path in files.items():
            if path is not None:
                require_file(name, path)
        self.save_hyperparameters()
        self.train_path, self.val_path, self.test_path = train_path, val_path, test_path
        self.val_fraction, self.batch_size, self.num_workers = val_fraction, batch_size, num_workers
        self.sequence_length, self.sequences_per_episode = sequence_length, sequences_per_episode
        self.max_val_frames = max_val_frames
        self.info = read_frames("data.train_path", train_path)
        #: the kind of the training file (``data_kind``), which a checkpoint of this data records
        self.kind = data_kind(self.info)
        self.resolution = tuple(resolution) if resolution is not None else tuple(self.info.image_shape)
        check_interpolation(image_interpolation)
        self.image_interpolation = image_interpolation

    @property
    def class_names(self) -> tuple[str, ...]:
        """Object class names of the training file."""
        return self.info.class_names

    def _dataset(self, path: str, episodes=None, window: int | None = None, stride: int = 1) -> Dataset:
        keys = IMAGE_KEYS + (TRUTH_KEYS if has_masks(path) else ())
        return Resized(TrajectoryDataset(path, window=window, keys=keys, episodes=episodes, stride=stride), self.resolution,
                       self.image_interpolation)

    def _split(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.val_path is not None:
            return None, None
        try:
            return holdout_episodes(self.info.num_episodes, self.val_fraction)
        except ValueError as err:
            raise UserError(f"data.train_path {self.train_path}: {err}; generate more episodes or pass data.val_path") from None

    def _eval_sets(self, path: str, episodes) -> list[Dataset]:
        frames = self._dataset(path, episodes)
        if self.max_val_frames is not None and len(frames) > self.max_val_frames:
            keep = np.linspace(0, len(frames) - 1, self.max_val_frames).astype(int).tolist()
            frames = Subset(frames, keep)
        sets = [frames]
        if self.sequence_length > 0:
            ends = TrajectoryDataset(path, keys=IMAGE_KEYS).episode_ends
            longest = int(np.diff(np.concatenate([[0], ends])).max())  # frames
            windows = self._dataset(path, episodes, self.sequence_length, max(1, longest // self.sequences_per_episode))
            if len(windows) > 0:
                sets.append(windows)
        return sets

    def check(self, stage: str) -> None:
        """Raise UserError if the files cannot serve ``stage`` ("fit", "validate", "test"): too few episodes to
        hold some out, no test file, or a held-out or test file of another kind than the training file."""
        if stage in ("fit", "validate"):
            self._split()
            name, path = "data.val_path", self.val_path
        elif stage == "test":
            if self.test_path is None:
                raise UserError("`test` needs data.test_path (e.g. the test split file)")
            name, path = "data.test_path", self.test_path
        else:
            return
        if path is not None:
            check_kind(name, read_frames(name, path), self.kind, f"data.train_path {self.train_path}")

    def setup(self, stage: str) -> None:
        self.check(stage)
        if stage == "test":
            self.test_sets = self._eval_sets(self.test_path, None)
        elif stage in ("fit", "validate"):
            train_episodes, val_episodes = self._split()
            if stage == "fit":
                self.train_set = self._dataset(self.train_path, train_episodes)
            self.val_sets = self._eval_sets(self.val_path or self.train_path, val_episodes)

    def _loader(self, dataset: Dataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            drop_last=shuffle and len(dataset) >= self.batch_size,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> list[DataLoader]:
        return [self._loader(d, shuffle=False) for d in self.val_sets]

    def test_dataloader(self) -> list[DataLoader]:
        return [self._loader(d, shuffle=False) for d in self.test_sets]


def has_masks(path: str | os.PathLike) -> bool:
    """Whether a trajectory file holds ground-truth instance masks."""
    with open_checked(path) as f:
        return "masks" in f
