"""The pixel observer: objects, their attributes and their goals from the camera and goal images alone.

A ``daft-perception fit`` checkpoint (Slot Attention or AIR) decomposes the episode's frames so far as one
sequence (``encode_sequence``: slot k follows one object from frame to frame); a slot holds an object where the
classifier gives it a class. ``SlotReadout`` reads each slot's attributes (the planning model's, and x, y, z for
the cost) from its vector: a ridge regression fitted on encoded frames of a trajectory file against the ground
truth of the object each slot was matched to, as the classifier's targets are. The goal image is decomposed on
its own, and its slots are matched to the current ones by identity (the mean colour under each slot's mask) with
the Hungarian algorithm, once per real step.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
import torch
from einops import rearrange

from control.goals import match_goal
from control.models import POSITION_NAMES
from control.observers import Observation
from data.envs.stacking import ATTRIBUTE_NAMES
from data.envs.stacking_goals import goal_errors
from data.output import writing
from perception.checkpoint import model_from_checkpoint, read_checkpoint, training_interpolation
from perception.datamodule import resize_frames
from perception.encode import encode_episode, episode_frames
from perception.object_centric import ObjectCentricModule

RIDGE = 1e-3  # relative to the mean squared slot feature: keeps the fit well posed when features are collinear
HELD_OUT = 0.2  # share of the read-out file's episodes (the last ones) scored and not fitted


def load_perception(path: str | Path) -> tuple[ObjectCentricModule, str]:
    """A perception checkpoint's model (eval mode) and the interpolation its training frames were resized with."""
    checkpoint = read_checkpoint(path)
    return model_from_checkpoint(checkpoint, path), training_interpolation(checkpoint)


READOUT_EPISODES = 60  # episodes of the read-out file encoded (the first ones): thousands of slots already


@dataclass(frozen=True)
class SlotReadout:
    """Linear map from a slot vector (D,) to attributes ``names`` (A,) in the scene's units."""

    names: tuple[str, ...]
    weights: np.ndarray  # (D + 1, A), the last row is the bias
    position_error: float  # mean x, y, z error on the held-out episodes' matched slots, block widths
    frames: int  # frames fitted
    identity_accuracy: float  # held-out episodes: share of the first frame's objects matched to the last frame's

    def __call__(self, slots: np.ndarray) -> np.ndarray:
        """(..., D) -> (..., A)."""
        return np.concatenate([slots, np.ones((*slots.shape[:-1], 1))], -1) @ self.weights

    @classmethod
    def fit(cls, model: ObjectCentricModule, path: str | os.PathLike, resize: str) -> SlotReadout:
        """Fit on the episodes of a stacking trajectory file (all attributes of the scene), encoded by ``model``.
        ``identity_accuracy`` scores the goal matching on the held-out episodes: each one's last frame, encoded on its
        own as a goal image is, against its first frame."""
        features, targets, episode, matched = [], [], [], []
        with h5py.File(path, "r") as f:
            objects = f["objects"]
            count = min(READOUT_EPISODES, len(f["episode_ends"]))
            held_out = count - max(1, round(HELD_OUT * count))  # the first held-out episode
            for index, start, end, batch in episode_frames(path, model, resize, range(count)):
                out, matches = encode_episode(model, batch)  # (T, K, D), (T, K)
                if index >= held_out:
                    matched.append(_goal_matching(model, batch, out, matches))
                t, k = np.nonzero(matches.numpy() >= 0)
                features.append(out.slots.numpy()[t, k])
                targets.append(objects[start:end][t, matches.numpy()[t, k]])
                episode.append(np.full(len(t), index))
        x, y, episode = np.concatenate(features), np.concatenate(targets), np.concatenate(episode)
        if len(x) == 0:
            raise ValueError(f"{path}: no slot was matched to an object; is it a stacking file with ground truth?")
        train, test = episode < held_out, episode >= held_out
        if not train.any() or not test.any():
            raise ValueError(f"{path}: the read-out needs at least 2 episodes (fit and held out)")
        weights = ridge(x[train], y[train])
        position = [ATTRIBUTE_NAMES.index(n) for n in POSITION_NAMES]
        predicted = np.concatenate([x[test], np.ones((test.sum(), 1))], -1) @ weights
        error = float(goal_errors(predicted[:, position], y[test][:, position]).mean())
        right, objects = np.sum(matched, axis=0)
        return cls(ATTRIBUTE_NAMES, ridge(x, y), error, len(x), float(right / max(objects, 1)))

    def columns(self, names: tuple[str, ...]) -> list[int]:
        return [self.names.index(n) for n in names]

    def save(self, path: Path) -> Path:
        with writing(path, overwrite=True) as tmp:  # a file of the run's own folder
            np.savez(tmp, names=np.array(self.names), weights=self.weights, position_error=self.position_error,
                     frames=self.frames, identity_accuracy=self.identity_accuracy)
        return path

    @classmethod
    def load(cls, path: Path) -> SlotReadout:
        with np.load(path, allow_pickle=False) as f:
            return cls(tuple(str(n) for n in f["names"]), f["weights"], float(f["position_error"]), int(f["frames"]),
                       float(f["identity_accuracy"]) if "identity_accuracy" in f else float("nan"))  # older files


def slot_identity(image: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """The mean colour under each slot's mask: image (3, h, w), masks (K, h, w) -> (K, 3)."""
    weights = rearrange(masks, "k h w -> k (h w)")
    return weights @ rearrange(image, "c h w -> (h w) c") / np.maximum(weights.sum(-1, keepdims=True), 1e-6)


def slot_valid(class_logits: torch.Tensor) -> np.ndarray:
    """(..., K, classes + 1) -> (..., K) bool: the slots the classifier gives a class (the last one is empty)."""
    return (class_logits.argmax(-1) != class_logits.shape[-1] - 1).numpy()


def _goal_matching(model: ObjectCentricModule, batch: dict[str, torch.Tensor], out: Any,
                   matches: torch.Tensor) -> tuple[int, int]:
    """(right, objects): of the first frame's slots that hold an object, how many ``match_goal`` pairs with the slot
    of the same object in the episode's last frame, encoded on its own."""
    goal, goal_matches = encode_episode(model, {key: value[-1:] for key, value in batch.items()})
    identity = slot_identity(batch["image"][0].numpy(), out.masks[0, :, 0].numpy())
    goal_identity = slot_identity(batch["image"][-1].numpy(), goal.masks[0, :, 0].numpy())
    match = match_goal(identity, slot_valid(out.class_logits[0]), goal_identity, slot_valid(goal.class_logits[0]))
    truth, goal_truth = matches[0].numpy(), goal_matches[0].numpy()
    objects = truth >= 0
    right = objects & (match >= 0) & (goal_truth[np.maximum(match, 0)] == truth)
    return int(right.sum()), int(objects.sum())


def ridge(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares with a bias and a small ridge: (N, D), (N, A) -> (D + 1, A)."""
    design = np.concatenate([x, np.ones((len(x), 1))], -1).astype(np.float64)
    gram = design.T @ design
    penalty = RIDGE * np.trace(gram) / len(gram) * np.eye(len(gram))
    penalty[-1, -1] = 0.0  # the bias is not shrunk
    return np.linalg.solve(gram + penalty, design.T @ y.astype(np.float64))


class PixelObserver:
    """Slots of the frames seen so far (``reset`` at each episode), in the planning model's attribute columns."""

    def __init__(self, model: ObjectCentricModule, readout: SlotReadout, resize: str,
                 attribute_names: tuple[str, ...]) -> None:
        unknown = [n for n in attribute_names if n not in readout.names]
        if unknown:
            raise ValueError(f"the model reads attributes {unknown} that the read-out does not give")
        self.model, self.readout, self.resize = model, readout, resize
        self.columns, self.position_columns = readout.columns(attribute_names), readout.columns(POSITION_NAMES)
        self._frames: list[torch.Tensor] = []
        self._goal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


    def _frame(self, image: np.ndarray) -> torch.Tensor:
        """(H, W, 3) uint8 -> (3, h, w) float in [0, 1] at the model's size."""
        frame = torch.from_numpy(image).permute(2, 0, 1).float() / 255.0
        return resize_frames({"image": frame[None]}, self.model.image_shape[1:], self.resize)["image"][0]

    def _slots(self, frames: torch.Tensor) -> tuple[np.ndarray, ...]:
        """The last frame of ``frames`` (T, 3, h, w): slots (K, D), valid (K,), classes (K,), identity (K, 3),
        plus the slot masks (K, h, w)."""
        with torch.no_grad():
            out = self.model.encode_sequence(frames[None])
        slots, masks = out.slots[0, -1].numpy(), out.masks[0, -1, :, 0].numpy()  # (K, D), (K, h, w)
        classes = out.class_logits[0, -1].argmax(-1).numpy()
        valid = slot_valid(out.class_logits[0, -1])
        return slots, valid, np.where(valid, classes, -1), slot_identity(frames[-1].numpy(), masks), masks

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        self._frames = []
        slots, valid, _, identity, _ = self._slots(self._frame(obs["goal_image"])[None])
        self._goal = (self.readout(slots)[:, self.position_columns], valid, identity)

    def observe(self, obs: dict[str, Any], info: dict[str, Any]) -> Observation:
        self._frames.append(self._frame(obs["image"]))
        slots, valid, classes, identity, masks = self._slots(torch.stack(self._frames))
        attributes = self.readout(slots)  # (K, A)
        goal_positions, goal_valid, goal_identity = self._goal
        match = match_goal(identity, valid, goal_identity, goal_valid)
        goal = np.where((match >= 0)[:, None], goal_positions[np.maximum(match, 0)], attributes[:, self.position_columns])
        height, width = obs["image"].shape[:2]
        ids = np.where(valid[masks.argmax(0)], masks.argmax(0) + 1, 0).astype(np.uint8)  # (h, w)
        return Observation(states=attributes[:, self.columns].astype(np.float32),
                           positions=attributes[:, self.position_columns], classes=classes.astype(np.int64),
                           valid=valid, goal=goal, has_goal=match >= 0,
                           masks=cv2.resize(ids, (width, height), interpolation=cv2.INTER_NEAREST),
                           colours=(identity * 255).round().clip(0, 255).astype(np.uint8), slots_are_blocks=False)
