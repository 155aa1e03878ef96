"""A learned relational success / failure head for imagination, trained on real task episodes.

Where the task rule cannot be applied (pixel mode, where the attributes it reads are not observed), imagination
needs another judge of a predicted state: ``OutcomeHead`` reads the state after a step as a set of objects and
says whether the episode succeeded, failed or goes on. It has the policy's set encoder, so it can compare the
objects (which one is the odd one out) and relate each to the agent. It trains on the transitions of a task
dataset (``daft-data generate sprites --task TASK``, whose rows hold the step's reward and termination), and
reports its event precision and recall on held-out episodes of that file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch
from torch import Tensor, nn

from control.set_policy import SetEncoder, mlp
from control.sprite_envs import FEATURES, SetObservation
from data.envs.sprites import ATTRIBUTE_NAMES
from data.errors import UserError

GOES_ON, SUCCESS, FAILURE = 0, 1, 2
HELD_OUT = 0.2  # the share of the file's episodes kept for the report


class OutcomeHead(nn.Module):
    """SetObservation after a step -> logits (N, 3) over goes on / success / failure."""

    def __init__(self, embed: int = 64) -> None:
        super().__init__()
        self.encoder = SetEncoder(FEATURES, embed=embed)
        self.head = mlp([self.encoder.size, 128, 3], 1.0)

    def forward(self, obs: SetObservation) -> Tensor:
        return self.head(self.encoder(obs.features(), obs.valid))

    @torch.no_grad()
    def outcome(self, obs: SetObservation, target: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """``(success, failure)`` (N,) bool, as ``SpriteTask.outcome`` gives them; the target is not read."""
        label = self(obs).argmax(-1)
        return label == SUCCESS, label == FAILURE


@dataclass(frozen=True)
class OutcomeData:
    after: SetObservation  # the state after each transition
    labels: Tensor  # (M,) GOES_ON, SUCCESS or FAILURE
    held_out: Tensor  # (M,) bool: from the file's last episodes
    transitions: int  # real transitions in the file


def outcome_data(path: str | Path) -> OutcomeData:
    """Every transition of a sprite task dataset with the outcome of its step."""
    try:
        with h5py.File(path, "r") as f:
            names = tuple(str(n) for n in json.loads(f.attrs["attribute_names"]))
            objects, classes, valid = f["objects"][()], f["classes"][()], f["valid"][()]
            rewards, terminated, ends = f["rewards"][()], f["terminated"][()], f["episode_ends"][()]
    except (OSError, KeyError) as error:
        raise UserError(f"--reward-data {path}: not a sprite trajectory file ({error})") from None
    if names != ATTRIBUTE_NAMES:
        raise UserError(f"--reward-data {path}: attributes {list(names)} are not the sprite scene's")
    starts = np.concatenate([[0], ends[:-1]])
    rows = np.concatenate([np.arange(s, e - 1) for s, e in zip(starts, ends)])  # every row that takes a step
    episode = np.searchsorted(ends, rows, side="right")
    labels = np.where(rewards[rows] >= 1.0, SUCCESS, np.where(terminated[rows], FAILURE, GOES_ON))
    after = SetObservation(torch.from_numpy(objects[rows + 1] * valid[rows + 1, :, None]),
                           torch.from_numpy(np.where(valid[rows + 1], classes[rows + 1], -1)),
                           torch.from_numpy(valid[rows + 1]))
    held_out = torch.from_numpy(episode >= int(round(len(ends) * (1 - HELD_OUT))))
    return OutcomeData(after, torch.from_numpy(labels), held_out, len(rows))


def fit_outcome_head(data: OutcomeData, steps: int = 1500, batch: int = 256, seed: int = 0) -> tuple[OutcomeHead, dict]:
    """Train on the file's first episodes (classes weighted against their frequency, as the events are rare);
    returns the head and its report on the held-out episodes."""
    torch.manual_seed(seed)
    head = OutcomeHead()
    train = torch.nonzero(~data.held_out)[:, 0]
    counts = torch.bincount(data.labels[train], minlength=3).float()
    if (counts[1:] == 0).all():
        raise UserError("the reward data hold no success and no failure: generate more episodes of the task")
    weights = (counts.sum() / counts.clamp_min(1) / 3).sqrt()  # full inverse weights flag many false events
    optimizer = torch.optim.Adam(head.parameters(), lr=1e-3)
    loss_fn = nn.CrossEntropyLoss(weight=weights)
    for _ in range(steps):
        pick = train[torch.randint(len(train), (batch,))]
        loss = loss_fn(head(data.after.take(pick)), data.labels[pick])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    head.eval()
    return head, outcome_report(head, data.after.take(data.held_out), data.labels[data.held_out])


def outcome_report(head: OutcomeHead, after: SetObservation, labels: Tensor) -> dict:
    """Step agreement, and precision and recall of each event, on ``labels`` (M,)."""
    with torch.no_grad():
        predicted = head(after).argmax(-1)
    report = {"steps": len(labels), "agreement": float((predicted == labels).float().mean())}
    for name, label in (("success", SUCCESS), ("failure", FAILURE)):
        hit = ((predicted == label) & (labels == label)).sum().item()
        report[name] = {"events": int((labels == label).sum()),
                        "precision": hit / max(1, int((predicted == label).sum())),
                        "recall": hit / max(1, int((labels == label).sum()))}
    return report
