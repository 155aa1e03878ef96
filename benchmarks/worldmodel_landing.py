"""Where a stacking world model puts the block a pick-and-place moves, one step ahead with the true action.

    daft-bench worldmodel landing --data TEST.h5 [TEST_6.h5 ...] --models CKPT [CKPT ...] [--out DIR]

Every transition of the files whose action moved a block (``action_targets``) is predicted from the true state
and action, in one batched call per file and model, exactly as the planner asks (no history). Per model and block
count: the moved block's median error in block widths in x, in y, and in z, the last also over the transitions
where its true height changes by half a block width or more (it lands on a block or comes down from one; most
moves land on the table, and over all of them the median would hide these); and the median distance (block
widths) of the blocks not moved from where they really are. The ``nochange`` row predicts that nothing moves.
"""

from __future__ import annotations

import argparse
import json

import h5py
import numpy as np
import torch

from control.models import POSITION_NAMES, WorldModelPlanner
from data.envs.stacking_goals import BW, goal_errors
from data.errors import UserError

TO_BW = np.array([1 / BW, 1 / BW, 1.0])  # table frame -> block widths (z is already in block widths)
HEIGHT_CHANGE = 0.5  # block widths: the moved block lands on another one or comes down from one


def transitions(path: str) -> dict[str, np.ndarray]:
    """The steps of a stacking file that moved a block: states before and after, actions, the moved slot."""
    with h5py.File(path, "r") as f:
        names = json.loads(f.attrs["attribute_names"])
        ends = f["episode_ends"][()]
        objects, valid, classes = f["objects"][()], f["valid"][()], f["classes"][()]
        actions, targets = f["actions"][()], f["action_targets"][()]
    last = np.zeros(len(objects), bool)
    last[ends - 1] = True  # an episode's last row has no next state
    rows = np.flatnonzero(~last & (targets >= 0))
    if len(rows) == 0:
        raise UserError(f"{path}: no step moved a block; give a stacking trajectory file of `daft-data generate`")
    return {"names": names, "before": objects[rows], "after": objects[rows + 1], "valid": valid[rows],
            "classes": classes[rows], "actions": actions[rows], "targets": targets[rows]}


def predicted_after(planner: WorldModelPlanner | None, steps: dict[str, np.ndarray], batch: int = 2048) -> np.ndarray:
    """(N, K, 3) predicted positions after each step (table frame); the current ones for ``nochange``."""
    names = steps["names"]
    xyz = [names.index(n) for n in POSITION_NAMES]
    if planner is None:
        return steps["before"][..., xyz]
    missing = [n for n in planner.attribute_names if n not in names]
    if missing:
        raise UserError(f"{planner.name} models {missing}, which the data file lacks")
    columns = [names.index(n) for n in planner.attribute_names]
    out_xyz = [planner.attribute_names.index(n) for n in POSITION_NAMES]
    parts = []
    with torch.no_grad():
        for start in range(0, len(steps["before"]), batch):
            rows = slice(start, start + batch)
            states = torch.as_tensor(steps["before"][rows][..., columns], dtype=torch.float32)  # (B, K, S)
            actions = torch.as_tensor(steps["actions"][rows], dtype=torch.float32)[:, None]  # (B, 1, 4)
            classes = torch.as_tensor(steps["classes"][rows], dtype=torch.long)
            valid = torch.as_tensor(steps["valid"][rows])
            predicted = planner.predict(states, torch.where(valid, classes, -1), valid, actions)  # (B, 1, K, S)
            parts.append(predicted[:, 0][..., out_xyz].numpy())
    return np.concatenate(parts)


def median(values: np.ndarray) -> float | None:
    return float(np.median(values)) if len(values) else None


def landing_rows(model: str, predicted: np.ndarray, steps: dict[str, np.ndarray]) -> list[dict]:
    xyz = [steps["names"].index(n) for n in POSITION_NAMES]
    before, after = steps["before"][..., xyz], steps["after"][..., xyz]
    n = np.arange(len(after))
    moved = steps["targets"]
    error = np.abs(predicted[n, moved] - after[n, moved]) * TO_BW  # (N, 3) block widths
    climbs = np.abs(after[n, moved, 2] - before[n, moved, 2]) >= HEIGHT_CHANGE
    others = steps["valid"].copy()
    others[n, moved] = False
    other_error = goal_errors(predicted[others], after[others])  # (M,) block widths
    blocks = steps["valid"].sum(1)
    rows = []
    for count in sorted(set(blocks.tolist())):
        mine = blocks == count
        other_mine = np.repeat(mine, others.sum(1))
        rows.append({"model": model, "blocks": count, "transitions": int(mine.sum()),
                     "moved_x": median(error[mine, 0]), "moved_y": median(error[mine, 1]),
                     "moved_z": median(error[mine, 2]), "height_changes": int((mine & climbs).sum()),
                     "moved_z_height_changes": median(error[mine & climbs, 2]),
                     "others": median(other_error[other_mine])})
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", nargs="+", required=True, help="stacking trajectory files (test split)")
    parser.add_argument("--models", nargs="+", required=True, help="world-model checkpoints")
    parser.add_argument("--no-nochange", dest="nochange", action="store_false", help="leave out the nochange row")


def run(args: argparse.Namespace) -> list[dict]:
    try:
        planners = [WorldModelPlanner.load(path) for path in args.models]
    except ValueError as error:
        raise UserError(str(error)) from None
    rows = []
    for path in args.data:
        steps = transitions(path)
        for planner in ([None] if args.nochange else []) + planners:
            name = "nochange" if planner is None else planner.name
            for row in landing_rows(name, predicted_after(planner, steps), steps):
                rows.append({"data": path, **row})
                print(f"{name[-40:]:40s} {row['blocks']} blocks: moved x {row['moved_x']:.2f} y {row['moved_y']:.2f} "
                      f"z {row['moved_z']:.2f} (height changes {row['moved_z_height_changes'] or float('nan'):.2f}), "
                      f"others {row['others']:.2f} bw", flush=True)
    return rows
