"""The stacking goal and the planner's cost, defined once.

Positions are in the scene's table frame: x, y in table units, z in block widths (``data.envs.stacking``).

Cost of a predicted state, in block widths: per block its distance from its goal position (the scene's reward,
negated) plus ``MISPLACED_PENALTY`` while it is outside the success tolerance, averaged with ``support_weights``;
minus ``SUCCESS_BONUS`` when every block is within the tolerance, so that a predicted success always beats a near
miss. Only the objects marked ``valid`` count: in pixel mode, the slots matched to a goal block.

Why not the plain mean distance: under it, a block 0.9 block widths from its goal costs little, the planner leaves
it and builds the tower on top of it, and the tower then cannot be finished without taking it down. The penalty
makes bringing each block inside the tolerance worth a move, and the weights make the bottom of a goal tower worth
as much as the blocks it carries (``docs/experiments/2026-12-24-stacking-planner-oracle.md``).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from data.envs.stacking_goals import BW

SUCCESS_BONUS = 1.0  # block widths
MISPLACED_PENALTY = 1.0  # block widths, per block outside the tolerance
SUCCESS_TOLERANCE = 0.5  # block widths, the scene's default
EARLY_WEIGHT = 0.25  # weight of each state before a plan's last in ``plan_cost``, the last one's being 1
_SCALE = (1 / BW, 1 / BW, 1.0)  # table frame -> block widths


def goal_distances(positions: Tensor, goal: Tensor) -> Tensor:
    """Distance (..., K) in block widths of each object (positions (..., K, 3)) from its goal (K, 3)."""
    scale = positions.new_tensor(_SCALE)
    return torch.linalg.vector_norm((positions - goal.to(positions)) * scale, dim=-1)


def support_weights(goal: Tensor, valid: Tensor) -> Tensor:
    """Weight (K,) of each goal position (K, 3): 1 plus the number of ``valid`` goal blocks stacked above it.

    A goal read from an image puts a tower's blocks only near the same (x, y), so "above" means within half a
    block width in x, y and at least half a block width higher.
    """
    scale = goal.new_tensor(_SCALE[:2])
    apart = torch.cdist(goal[:, :2] * scale, goal[:, :2] * scale)  # (K, K) block widths
    above = (apart < 0.5) & (goal[None, :, 2] > goal[:, None, 2] + 0.5) & valid[None, :]  # [k, j]: j over k
    return (1 + above.sum(-1)).to(goal.dtype) * valid


def goal_cost(positions: Tensor, goal: Tensor, valid: Tensor, tolerance: float = SUCCESS_TOLERANCE) -> Tensor:
    """Planner cost (...,) of positions (..., K, 3) for a goal (K, 3) over the ``valid`` (K,) objects."""
    distances = goal_distances(positions, goal)  # (..., K)
    valid = valid.to(distances.device)
    weights = support_weights(goal.to(distances), valid)  # (K,)
    per_block = distances + MISPLACED_PENALTY * (distances > tolerance).to(distances.dtype)
    mean = (per_block * weights).sum(-1) / weights.sum().clamp_min(1)
    success = ((distances <= tolerance) | ~valid).all(-1)
    return mean - SUCCESS_BONUS * success.to(mean.dtype)


def plan_cost(positions: Tensor, goal: Tensor, valid: Tensor) -> Tensor:
    """Cost (B,) of each plan's predicted positions (B, H, K, 3): ``goal_cost`` of its last state, plus
    ``EARLY_WEIGHT`` times that of each state before it, normalised.

    The last state decides, so a plan may first set a block aside and lose ground for a step; the earlier states
    break the ties among plans that end alike in favour of progress now (on the last state alone, the executed
    first action of such plans could be anything, and the planner moved blocks back and forth).
    """
    horizon = positions.shape[1]
    weights = positions.new_full((horizon,), EARLY_WEIGHT)
    weights[-1] = 1.0
    return (goal_cost(positions, goal, valid) * weights).sum(-1) / weights.sum()


def match_goal(identity: np.ndarray, valid: np.ndarray, goal_identity: np.ndarray,
               goal_valid: np.ndarray) -> np.ndarray:
    """For each current slot, the goal slot showing the same object, or -1 (Hungarian on identity features).

    Args:
        identity: (K, F) identity features of the current slots (e.g. the mean colour of each slot).
        valid: (K,) bool, which current slots hold an object.
        goal_identity: (G, F) the same features of the goal image's slots.
        goal_valid: (G,) bool.

    Returns:
        (K,) int64 goal slot index per current slot; -1 for empty slots and for objects left unmatched (when the
        two images show different numbers of objects).
    """
    rows, cols = np.flatnonzero(valid), np.flatnonzero(goal_valid)
    match = np.full(len(valid), -1, dtype=np.int64)
    if rows.size and cols.size:
        cost = np.linalg.norm(identity[rows, None, :] - goal_identity[None, cols, :], axis=-1)  # (V, G')
        r, c = linear_sum_assignment(cost)
        match[rows[r]] = cols[c]
    return match
