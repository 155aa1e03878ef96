"""Windows of trajectory files for world-model training, in symbolic mode or on per-object features.

Symbolic mode reads the ground-truth ``objects`` columns (a chosen subset of ``attribute_names``); feature mode
reads a per-object feature dataset of the same file (``features_key``, shape (N, K, F)) and splits each feature
vector into ``F / attribute_dim`` attributes; on a ``daft-perception encode`` file (pixel mode) the objects are
the slots, and presence, classes and ground truth follow them (``slot_space``). The window index comes from
``data.TrajectoryDataset``; the few small arrays a symbolic model needs are then held in memory, so batches
cost no file reads.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from data.datasets import TrajectoryDataset, holdout_episodes, open_checked, read_attrs
from data.datasets.features import SLOT_KEYS, SLOTS, feature_layout
from data.datasets.schema import CONTACTS_KEY, OBJECT_KEYS, TRANSITION_KEYS
from data.errors import UserError
from worldmodel.graphs import DAFTGraphs
from worldmodel.spec import DataSpec

MIN_STD = 1e-2  # below this (attribute units) an attribute is treated as constant: centred, not scaled (a block's height with one block: 1e-3)


@dataclass
class TrajectoryBatch:
    """A batch of windows of ``T`` steps over ``K`` object slots, in data units."""

    objects: torch.Tensor  # (B, T + 1, K, n * d) float32
    valid: torch.Tensor  # (B, T + 1, K) bool
    classes: torch.Tensor  # (B, K) int64, -1 padding
    actions: torch.Tensor  # (B, T, *action_shape)
    rewards: torch.Tensor  # (B, T) float32
    action_targets: torch.Tensor  # (B, T) int64, -1 where no object was moved
    contacts: torch.Tensor | None = None  # (B, T, K, K) bool, objects in contact during each step (if read)
    # another episode of the same scene (``theta_context``), padded to the file's longest episode L:
    context_objects: torch.Tensor | None = None  # (B, L + 1, K, n * d) float32
    context_valid: torch.Tensor | None = None  # (B, L + 1, K) bool, False in the padding


@dataclass(frozen=True)
class SceneContext:
    """For each training window, the other episodes of its scene that it may draw as context
    (``SymbolicTrajectoryData(theta_context=True)``), as row ranges of the in-memory arrays."""

    starts: torch.Tensor  # (E,) int64 first row of each episode
    lengths: torch.Tensor  # (E,) int64 frames of each episode
    partners: torch.Tensor  # (E, P) int64 [episode, choice] the other episodes of its scene, -1 padding
    counts: torch.Tensor  # (E,) int64 partners of each episode (0 outside the split)
    episode: torch.Tensor  # (S,) int64 episode of each window
    frames: int  # frames of the file's longest episode, L + 1: every context is padded to it

    @classmethod
    def build(cls, arrays: dict[str, torch.Tensor], episode_ends: np.ndarray, episodes: np.ndarray,
              starts: np.ndarray, per_scene: int, path: str) -> SceneContext:
        """Scenes are consecutive groups of ``per_scene`` episodes; only ``episodes`` (the split) are partners."""
        bounds = np.concatenate([[0], episode_ends])
        E, chosen = len(episode_ends), set(episodes.tolist())
        window_episode = np.searchsorted(episode_ends, starts, side="right")
        partners = torch.full((E, per_scene - 1), -1, dtype=torch.long)
        counts = torch.zeros(E, dtype=torch.long)
        for e in np.unique(window_episode):
            first = e - e % per_scene
            others = [o for o in range(first, min(E, first + per_scene)) if o != e and o in chosen]
            if not others:
                raise UserError(f"{path}: episode {e} has no other episode of its scene in the split (theta_context); "
                                "hold out whole scenes (a val_path, or a val_fraction that leaves whole scenes)")
            if any(not torch.equal(arrays["valid"][bounds[o]], arrays["valid"][bounds[e]])
                   or not torch.equal(arrays["classes"][bounds[o]], arrays["classes"][bounds[e]]) for o in others):
                raise UserError(f"{path}: episodes {e} and {others} of one scene hold different objects (theta_context)")
            partners[e, : len(others)], counts[e] = torch.tensor(others), len(others)
        lengths = np.diff(bounds)
        return cls(torch.as_tensor(bounds[:-1]), torch.as_tensor(lengths), partners, counts,
                   torch.as_tensor(window_episode), int(lengths.max()))

    def draw(self, arrays: dict[str, torch.Tensor], window: int) -> dict[str, torch.Tensor]:
        """``context_objects`` (L + 1, K, F) and ``context_valid`` (L + 1, K) of a random other episode of the scene of
        training window ``window``, padded to the file's longest episode (``L + 1`` frames)."""
        e = int(self.episode[window])
        other = int(self.partners[e, torch.randint(int(self.counts[e]), ())])
        a, n = int(self.starts[other]), int(self.lengths[other])
        out = {}
        for key in ("objects", "valid"):
            value = arrays[key][a : a + n]
            out[f"context_{key}"] = torch.cat([value, value.new_zeros(self.frames - n, *value.shape[1:])])
        return out


class WindowDataset(Dataset):
    """Windows ``[s, s + T]`` of in-memory per-row arrays, ``s`` from a ``TrajectoryDataset`` index."""

    def __init__(self, arrays: dict[str, torch.Tensor], starts: np.ndarray, window: int, context: SceneContext | None = None) -> None:
        self.arrays, self.starts, self.window = arrays, torch.as_tensor(starts, dtype=torch.long), window
        self.context = context

    def __len__(self) -> int:
        return len(self.starts)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        s, T = int(self.starts[i]), self.window
        item = {key: self.arrays[key][s : s + T + 1] for key in ("objects", "valid")}
        item["classes"] = self.arrays["classes"][s]
        item.update({key: self.arrays[key][s : s + T] for key in (*TRANSITION_KEYS, CONTACTS_KEY) if key in self.arrays})
        if self.context is not None:
            item.update(self.context.draw(self.arrays, i))
        return item


def collate(items: list[dict[str, torch.Tensor]]) -> TrajectoryBatch:
    """Stack window dicts into a ``TrajectoryBatch``."""
    return TrajectoryBatch(**{key: torch.stack([item[key] for item in items]) for key in items[0]})


def feature_names(count: int) -> tuple[str, ...]:
    """The attribute names of ``count`` per-object feature attributes (feature and pixel mode): f0, f1, ..."""
    return tuple(f"f{i}" for i in range(count))


def class_attributes_of(path: str | Path, names: tuple[str, ...], class_names: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
    """The chosen attributes ``names`` each class of a file has, in ``class_names`` order; () when the file's
    classes share every attribute (or the names are features, not the file's columns)."""
    declared = TrajectoryDataset(path, window=None, keys=OBJECT_KEYS).class_attributes
    if not declared:
        return ()
    per_class = tuple(tuple(a for a in names if a in declared.get(c, names)) for c in class_names)
    if not all(per_class):
        raise UserError(f"{path}: with attributes {list(names)} the classes "
                        f"{[c for c, a in zip(class_names, per_class) if not a]} have none of theirs; add some of "
                        f"{ {c: list(a) for c, a in declared.items()} }")
    return () if all(len(a) == len(names) for a in per_class) else per_class


def read_arrays(
    path: str | Path, attributes: list[str] | None, features_key: str | None, attribute_dim: int | None, contacts: bool = False
) -> tuple[dict[str, torch.Tensor], tuple[str, ...], tuple[str, ...]]:
    """The per-row arrays of a file: ``(arrays, attribute names, class names)``; a UserError names a problem.

    ``attribute_dim`` None: the one a ``daft-perception encode`` file records for its slots, else 1. With
    ``contacts`` the ground-truth ``contacts`` (N, K, K) are read too."""
    with open_checked(path) as f:
        meta = TrajectoryDataset(path, window=None, keys=OBJECT_KEYS)
        names, class_names = meta.attribute_names, meta.class_names
        if features_key is None:
            if attribute_dim not in (None, 1):
                raise UserError(f"symbolic attributes have one number each; attribute_dim must be 1, got {attribute_dim}")
            chosen = list(names) if attributes is None else list(attributes)
            unknown = [a for a in chosen if a not in names]
            if unknown or not chosen:
                raise UserError(f"{path}: unknown attributes {unknown or chosen}; valid choices: {list(names)}")
            objects = f["objects"][()][..., [names.index(a) for a in chosen]]
            names = tuple(chosen)
        else:
            if features_key not in f:
                raise UserError(f"{path}: no feature dataset {features_key!r}; it has {sorted(f)}")
            if attributes is not None:
                raise UserError("attributes selects symbolic columns; it cannot be combined with features_key")
            layout = feature_layout(f) if features_key == SLOTS else None
            attribute_dim = attribute_dim or (layout.attribute_dim if layout else 1)
            objects = f[features_key][()]
            if objects.ndim != 3 or objects.shape[-1] % attribute_dim:
                raise UserError(
                    f"{path}: feature size {objects.shape[-1:]} is not divisible into attributes of {attribute_dim} numbers"
                )
            names = feature_names(objects.shape[-1] // attribute_dim)
        arrays = {"objects": torch.from_numpy(np.asarray(objects, np.float32))}
        for key in ("valid", "classes", *TRANSITION_KEYS, *([CONTACTS_KEY] if contacts else [])):
            arrays[key] = torch.from_numpy(f[key][()])
        if features_key is not None and set(SLOT_KEYS) <= set(f):
            slot_classes, matched = (torch.from_numpy(f[key][()]) for key in SLOT_KEYS)
            if matched.numel() and int(matched.max()) >= arrays["valid"].shape[-1]:
                raise UserError(f"{path}: matched_objects names object {int(matched.max())}, but the file has "
                                f"{arrays['valid'].shape[-1]} object columns")
            arrays = slot_space(arrays, slot_classes, matched)
    bad = arrays["classes"][arrays["valid"]]
    if bad.numel() and (bad.min() < 0 or bad.max() >= len(class_names)):
        raise UserError(
            f"{path}: class id out of range ({int(bad.min())}..{int(bad.max())}) for class_names {list(class_names)}"
        )
    return arrays, names, class_names


def slot_space(arrays: dict[str, torch.Tensor], slot_classes: torch.Tensor, matched: torch.Tensor) -> dict[str, torch.Tensor]:
    """The arrays of a ``daft-perception encode`` file with everything indexed by slot instead of object.

    A slot is present where the classifier gave it a class (``slot_classes`` (N, K), -1 empty) and has that
    class. The ground truth, kept for the metrics only, follows ``matched`` (N, K), the object each slot was
    matched to (-1 none): ``action_targets`` (N,) becomes the slot matched to the moved object (-1 if no present
    slot was: the binding only attends to present slots), and ``contacts`` (N, O, O) the contacts of the slots'
    objects (N, K, K).
    """
    valid = slot_classes >= 0
    out = dict(arrays, valid=valid, classes=slot_classes.clamp_min(0))
    targets = arrays["action_targets"]  # (N,)
    hit = (matched == targets[:, None]) & (targets[:, None] >= 0) & valid  # (N, K)
    out["action_targets"] = torch.where(hit.any(1), hit.to(torch.int64).argmax(1), -1)
    if CONTACTS_KEY in arrays:
        n, k = matched.shape
        rows = torch.arange(n)[:, None, None]
        index = matched.clamp_min(0)
        touching = arrays[CONTACTS_KEY][rows, index[:, :, None], index[:, None, :]]  # (N, K, K)
        both = (matched >= 0)[:, :, None] & (matched >= 0)[:, None, :]
        out[CONTACTS_KEY] = touching & both & ~torch.eye(k, dtype=torch.bool)
    return out


class SymbolicTrajectoryData(L.LightningDataModule):
    """Train/validation/test windows of trajectory files for the world-model training steps.

    Args:
        train_path: training file; the last ``val_fraction`` of its episodes validate unless ``val_path`` is given.
        val_path: validation file (optional).
        test_path: held-out file for ``test`` (optional).
        window: steps per window ``T``.
        stride: steps between the starts of training windows (``window`` sees every transition once per epoch);
            validation and test windows start at every step.
        eval_window: steps per validation and test window (default ``window``); the open-loop error is measured
            at its last step. A Markov model trains fastest on ``window=1`` and is still scored over many steps.
        batch_size: windows per batch.
        attributes: symbolic columns to model (default: all ``attribute_names``).
        features_key: per-object feature dataset to model instead of the symbolic attributes.
        attribute_dim: numbers per attribute (features mode), e.g. 4 to read a 64-d slot as 16 attributes
            (default: the one a ``daft-perception encode`` file records, else 1).
        num_actions: size of a discrete action space (default: the largest action in the file + 1).
        standardize: scale every attribute and the reward to zero mean and unit variance (training statistics).
        val_fraction: share of training episodes held out for validation when no ``val_path`` is given.
        num_workers: DataLoader workers.
        contacts: also read the ground-truth ``contacts`` into ``TrajectoryBatch.contacts`` (interaction metrics).
        theta_context: give every training window another episode of its scene (``TrajectoryBatch.context_*``),
            from which step 2.2 infers the latent parameters in training. Needs a file of scenes of several
            episodes (``daft-worldmodel synthetic --episodes-per-scene``, recorded in its ``generator`` attribute).
    """

    def __init__(
        self,
        train_path: str,
        val_path: str | None = None,
        test_path: str | None = None,
        window: int = 10,
        stride: int = 1,
        eval_window: int | None = None,
        batch_size: int = 64,
        attributes: list[str] | None = None,
        features_key: str | None = None,
        attribute_dim: int | None = None,
        num_actions: int | None = None,
        standardize: bool = True,
        val_fraction: float = 0.1,
        num_workers: int = 0,
        contacts: bool = False,
        theta_context: bool = False,
    ) -> None:
        super().__init__()
        if window < 1 or stride < 1 or batch_size < 1 or not 0 <= val_fraction < 1 or num_workers < 0:
            raise UserError(
                f"need window >= 1, stride >= 1, batch_size >= 1, 0 <= val_fraction < 1, num_workers >= 0; "
                f"got {window}, {stride}, {batch_size}, {val_fraction}, {num_workers}"
            )
        self.window, self.batch_size, self.num_workers = window, batch_size, num_workers
        self.eval_window = eval_window or window
        self.options = {
            "attributes": attributes, "features_key": features_key, "attribute_dim": attribute_dim, "contacts": contacts,
        }
        self.arrays, names, class_names = read_arrays(train_path, **self.options)
        index = TrajectoryDataset(train_path, window=window, keys=OBJECT_KEYS)
        train_episodes, val_episodes = holdout_episodes(index.num_episodes, 0.0 if val_path else val_fraction)
        self.train_starts = self._starts(train_path, train_episodes, window, stride)
        attrs = read_attrs(train_path)
        self.context = None
        if theta_context:
            per_scene = int(json.loads(attrs.get("generator", "{}")).get("episodes_per_scene", 1))
            if per_scene < 2:
                raise UserError(f"{train_path}: theta_context needs scenes of at least 2 episodes, the file has {per_scene} "
                                "(write one with daft-worldmodel synthetic --episodes-per-scene 2)")
            self.context = SceneContext.build(self.arrays, index.episode_ends, train_episodes, self.train_starts,
                                              per_scene, train_path)
        self.splits: dict[str, tuple[dict[str, torch.Tensor], np.ndarray]] = {}
        if len(val_episodes):
            self.splits["val"] = (self.arrays, self._starts(train_path, val_episodes, self.eval_window))
        for stage, path in (("val", val_path), ("test", test_path)):
            if path:
                arrays, other_names, other_classes = read_arrays(path, **self.options)
                if (other_names, other_classes) != (names, class_names):
                    raise UserError(f"{path} has other attributes or classes than {train_path}")
                self.splits[stage] = (arrays, self._starts(path, None, self.eval_window))
        per_class = class_attributes_of(train_path, names, class_names) if features_key is None else ()
        self.spec = self._make_spec(names, class_names, num_actions, standardize, per_class)
        symbolic_all = features_key is None and attributes is None
        #: Known graphs of a synthetic file (``worldmodel.synthetic``), else None.
        self.true_graphs = DAFTGraphs.from_dict(json.loads(attrs["true_graphs"])) if symbolic_all and "true_graphs" in attrs else None

    def _starts(self, path: str, episodes: np.ndarray | None, window: int, stride: int = 1) -> np.ndarray:
        starts = TrajectoryDataset(path, window=window, keys=OBJECT_KEYS, episodes=episodes, stride=stride).index
        if len(starts) == 0:
            raise UserError(f"{path}: no window of {window} steps in the chosen episodes")
        return starts

    def _make_spec(
        self, names: tuple[str, ...], class_names: tuple[str, ...], num_actions: int | None, standardize: bool,
        class_attributes: tuple[tuple[str, ...], ...] = (),
    ) -> DataSpec:
        frames = np.unique((self.train_starts[:, None] + np.arange(self.window + 1)).ravel())
        steps = np.unique((self.train_starts[:, None] + np.arange(self.window)).ravel())
        objects, valid = self.arrays["objects"][frames], self.arrays["valid"][frames]
        actions, rewards = self.arrays["actions"], self.arrays["rewards"][steps]
        if actions.is_floating_point():
            kind, size = "continuous", int(np.prod(actions.shape[1:]))
        else:
            kind, size = "discrete", num_actions or int(actions.max()) + 1
        present = objects[valid]  # (M, n * d)
        if class_attributes:  # each attribute's statistics over the objects whose class has it
            has = torch.tensor([[a in c for a in names] for c in class_attributes], dtype=present.dtype)
            weight = has[self.arrays["classes"][frames][valid]]  # (M, n), attribute_dim is 1 in symbolic mode
            count = weight.sum(0).clamp_min(1)
            mean = (present * weight).sum(0) / count
            std = ((present - mean) ** 2 * weight).sum(0).div(count).sqrt()
        else:
            mean, std = present.mean(0), present.std(0)
        std = torch.where(std < MIN_STD, torch.ones_like(std), std)
        reward_mean, reward_std = float(rewards.mean()), float(rewards.std())
        if not standardize:
            mean, std, reward_mean, reward_std = torch.zeros_like(mean), torch.ones_like(std), 0.0, 1.0
        return DataSpec(
            names, class_names, objects.shape[-1] // len(names), kind, size, mean.tolist(), std.tolist(),
            reward_mean, reward_std if reward_std > MIN_STD else 1.0, class_attributes,
        )

    @property
    def data_spec(self) -> dict:
        """``DataSpec.to_dict()``, linked into the model by the CLI."""
        return self.spec.to_dict()

    def _loader(
        self, arrays: dict[str, torch.Tensor], starts: np.ndarray, window: int, shuffle: bool, context: SceneContext | None = None
    ) -> DataLoader:
        return DataLoader(
            WindowDataset(arrays, starts, window, context), batch_size=self.batch_size, shuffle=shuffle,
            collate_fn=collate, num_workers=self.num_workers,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.arrays, self.train_starts, self.window, shuffle=True, context=self.context)

    def val_dataloader(self) -> DataLoader:
        if "val" not in self.splits:
            raise UserError("no validation data: give val_path or a val_fraction > 0")
        return self._loader(*self.splits["val"], self.eval_window, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        if "test" not in self.splits:
            raise UserError("no test data: give test_path")
        return self._loader(*self.splits["test"], self.eval_window, shuffle=False)
