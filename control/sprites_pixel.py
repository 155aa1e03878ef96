"""Sprite scenes seen through a perception checkpoint: the policy's objects read from slots, not from the simulator.

A ``daft-perception fit`` checkpoint (Slot Attention or AIR) decomposes each frame on its own. A slot holds an
object where the classifier gives it a class, and that class is the object's shape. The rest is read from the
coloured pixels the slot owns (where its mask is the largest; the black background and the grey goal region are
split among slots, so they are left out): the position is their centroid, the scale their bounding side, the colour
the palette colour nearest in hue to their mean. The agent is the slot most like a red circle (the scene never
draws another one; its slot is kept whatever the classifier says), put first as the policy expects. Velocities are
the change in position since the scene's previous frame, the slots of the two frames paired by the Hungarian
algorithm on position (a sprite moves at most 0.05 arena units a step, and sprites stand at least a scale apart).

Nothing here is fitted to the simulator's state; ``score_readout`` measures the read-out against a trajectory
file's ground truth.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import h5py
import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from control.pixel import load_perception, slot_valid
from control.sprite_envs import RealSprites, SetObservation
from data.envs.sprites import ATTRIBUTE_NAMES
from data.envs.sprites_physics import SHAPE_NAMES
from data.envs.sprites_render import COLOUR_NAMES, PALETTE_RGB
from perception.datamodule import resize_frames
from perception.encode import episode_frames
from perception.metrics import match_slots
from perception.object_centric import ObjectCentricModule

SATURATION = 0.2  # max - min channel: every palette colour is above it, black and grey are below
RED, CIRCLE = COLOUR_NAMES.index("red"), SHAPE_NAMES.index("circle")
_PALETTE = F.normalize(torch.tensor([PALETTE_RGB[c] for c in COLOUR_NAMES], dtype=torch.float32), dim=-1)  # (C, 3)
_X, _Y, _VX, _VY, _SCALE, _COLOUR = (ATTRIBUTE_NAMES.index(n) for n in ("x", "y", "vx", "vy", "scale", "colour"))


@dataclass(frozen=True)
class SlotObjects:
    """What each slot of a batch of frames shows."""

    xy: Tensor  # (N, K, 2) arena units, y up
    scale: Tensor  # (N, K) arena units
    colour: Tensor  # (N, K) int64 index into COLOUR_NAMES
    shape: Tensor  # (N, K) int64 index into SHAPE_NAMES
    valid: Tensor  # (N, K) bool: the classifier gives the slot a class and the slot owns pixels
    agent: Tensor  # (N,) int64 the slot most like the agent
    ids: Tensor  # (N, h, w) int64 the slot owning each pixel


def read_slots(model: ObjectCentricModule, frames: Tensor) -> SlotObjects:
    """Decompose frames (N, 3, h, w) at the model's size, each on its own, and read their slots."""
    with torch.no_grad():
        out = model(frames)
    if out.class_logits.shape[-1] != len(SHAPE_NAMES) + 1:
        raise ValueError(f"the perception model tells {out.class_logits.shape[-1] - 1} classes apart, the sprite "
                         f"scene's shapes are {len(SHAPE_NAMES)}: is it a sprite checkpoint?")
    n, k = out.slots.shape[:2]
    h, w = frames.shape[-2:]
    # the background (black, and the grey goal region) is split among slots: only coloured pixels count
    foreground = (frames.amax(1) - frames.amin(1)) > SATURATION  # (N, h, w)
    owned = rearrange(F.one_hot(out.pred_ids, k).float() * foreground[..., None], "n h w k -> n k (h w)")
    count = owned.sum(-1)  # (N, K)
    rows, cols = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                                indexing="ij")
    coords = torch.stack([(cols.flatten() + 0.5) / w, 1 - (rows.flatten() + 0.5) / h], -1)  # (h*w, 2)
    xy = owned @ coords / count.clamp_min(1)[..., None]
    inside = owned > 0
    extent = torch.where(inside[..., None], coords, -torch.inf).amax(-2) + torch.where(
        inside[..., None], -coords, -torch.inf).amax(-2)  # (N, K, 2): max - min per axis
    scale = (extent.amax(-1) + 1 / w).clamp_min(0)
    mean_rgb = owned @ rearrange(frames, "n c h w -> n (h w) c") / count.clamp_min(1)[..., None]  # (N, K, 3)
    colour = (F.normalize(mean_rgb, dim=-1) @ _PALETTE.T).argmax(-1)
    valid = torch.from_numpy(slot_valid(out.class_logits)) & (count > 0)
    # The red slot with the most pixels, a circle counting three times another shape. Not the classifier's "empty",
    # which took the agent's slot in nine of ten frames where it was missed; the pixel count passes over the few
    # pixels of the agent that another slot takes. Tracking the agent from the frame before (within 1.5 agent
    # steps) found it in 0.94 / 0.92 of the test / train file's frames, against 0.93 / 0.97 frame by frame.
    circle = torch.softmax(out.class_logits[..., :-1], -1)[..., CIRCLE]  # among the shapes
    agent = (count * (colour == RED) * (0.5 + circle) + 1e-3 * circle).argmax(-1)
    return SlotObjects(xy, scale, colour, out.class_logits[..., :-1].argmax(-1), valid, agent, out.pred_ids)


def score_readout(model: ObjectCentricModule, path: str | os.PathLike, resize: str,
                  episodes: int = 60) -> dict[str, float]:
    """The read-out against a sprite trajectory file's ground truth (its first ``episodes``, or all it has), over
    the slots matched to an object (as the classifier's targets are): mean position error (arena units), colour
    and shape accuracy, and the share of frames whose agent slot is the agent's."""
    with h5py.File(path, "r") as f:
        if json.loads(f.attrs.get("attribute_names", "[]")) != list(ATTRIBUTE_NAMES) or "masks" not in f:
            raise ValueError(f"{path}: not a sprite trajectory file with ground-truth masks")
        episodes = min(episodes, len(f["episode_ends"]))
        truths = torch.from_numpy(f["objects"][: int(f["episode_ends"][episodes - 1])])  # (rows, O, A)
    errors, colours, shapes, agents = [], [], [], []
    for _, start, end, batch in episode_frames(path, model, resize, range(episodes)):
        objects = truths[start:end]
        read = read_slots(model, batch["image"])
        matches = match_slots(read.ids, batch["masks"], read.xy.shape[1], batch["classes"].shape[-1])
        t, k = torch.nonzero(matches >= 0, as_tuple=True)
        truth = objects[t, matches[t, k]]
        errors.append(torch.linalg.vector_norm(read.xy[t, k] - truth[:, [_X, _Y]], dim=-1))
        colours.append(read.colour[t, k] == truth[:, _COLOUR].long())
        shapes.append(read.shape[t, k] == batch["classes"][t, matches[t, k]])
        seen = (matches == 0).any(-1)
        agents.append((matches[torch.arange(len(matches)), read.agent] == 0)[seen])
    if not errors or not sum(len(e) for e in errors):
        raise ValueError(f"{path}: no slot was matched to an object")
    return {"position_error": float(torch.cat(errors).mean()), "colour_accuracy": float(torch.cat(colours).float().mean()),
            "class_accuracy": float(torch.cat(shapes).float().mean()),
            "agent_accuracy": float(torch.cat(agents).float().mean()), "episodes": episodes}


class PixelSprites(RealSprites):
    """``RealSprites`` whose observations are read from each frame's slots (``read_slots``): the agent's slot first,
    then the other slots that hold an object. The policy never sees the simulator's state."""

    def __init__(self, task: str, split: str, num_envs: int, seed: int, model: ObjectCentricModule, resize: str,
                 image_size: int, **options) -> None:
        super().__init__(task, split, num_envs, seed, image_size=image_size, **options)
        self.model, self.resize = model, resize
        self._previous: list[Tensor | None] = [None] * num_envs  # each scene's last positions (m, 2)

    @staticmethod
    def _row(obs, info: dict):
        return obs

    def _reset_one(self, i: int) -> None:
        super()._reset_one(i)
        self._previous[i] = None  # a new episode: no velocity yet

    def _observation(self) -> SetObservation:
        frames = rearrange(torch.from_numpy(np.stack(self._rows)), "n h w c -> n c h w").float() / 255.0
        read = read_slots(self.model, resize_frames({"image": frames}, self.model.image_shape[1:], self.resize)["image"])
        n, k = read.valid.shape
        objects = torch.zeros(n, k, len(ATTRIBUTE_NAMES))
        classes = torch.full((n, k), -1, dtype=torch.long)
        for i in range(n):
            agent = int(read.agent[i])
            order = torch.tensor([agent, *(j for j in torch.nonzero(read.valid[i]).flatten().tolist() if j != agent)])
            rows = objects[i, :len(order)]
            rows[:, [_X, _Y]], rows[:, _SCALE], rows[:, _COLOUR] = read.xy[i, order], read.scale[i, order], \
                read.colour[i, order].float()
            rows[:, [_VX, _VY]] = self._velocities(i, rows[:, [_X, _Y]])
            classes[i, :len(order)] = read.shape[i, order]
            classes[i, 0] = CIRCLE  # the agent is a circle by construction, whatever the classifier says
        return SetObservation(objects, classes, classes >= 0, self.theta())

    def _velocities(self, i: int, positions: Tensor) -> Tensor:
        """(m, 2) each object's displacement since the scene's last frame, 0 for one with no partner there."""
        previous, self._previous[i] = self._previous[i], positions.clone()
        velocity = torch.zeros_like(positions)
        if previous is None:
            return velocity
        rows, cols = linear_sum_assignment(torch.cdist(positions, previous).numpy())
        velocity[rows] = positions[rows] - previous[cols]
        return velocity


def pixel_scenes(perception: str | os.PathLike, image_size: int):
    """``(scenes, model, resize)``: a factory of ``PixelSprites`` with ``RealSprites``' arguments, through the
    perception checkpoint ``perception``, the scenes rendered at ``image_size`` (that of its training frames)."""
    model, resize = load_perception(perception)

    def scenes(task: str, split: str, num_envs: int, seed: int, adapter=None, **options) -> PixelSprites:
        if adapter is not None:
            raise ValueError("adaptation infers theta from the simulator's states; pixel mode does not give them")
        return PixelSprites(task, split, num_envs, seed, model, resize, image_size, **options)

    return scenes, model, resize


def perceived_pool(scenes, task: str, split: str, count: int, seed: int, batch: int = 64) -> SetObservation:
    """``count`` resets of the task's scene as ``scenes`` see them (no step taken: they cost no real transitions),
    the start states of imagination in pixel mode."""
    env = scenes(task, split, batch, seed)
    parts = [env.reset() for _ in range(-(-count // batch))]
    return SetObservation(*(torch.cat([getattr(p, name) for p in parts])[:count] for name in ("objects", "classes",
                                                                                              "valid")))

