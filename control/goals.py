"""The stacking goal and the planner's cost, defined once.

Positions are in the scene's table frame: x, y in table units, z in block widths (``data.envs.stacking``).

Cost of a predicted final state: the mean distance of the blocks from their goal positions in block widths (the
scene's reward, negated), minus ``SUCCESS_BONUS`` when every block is within the success tolerance, so that a
predicted success always beats a near miss. Only the objects marked ``valid`` count: in pixel mode, the slots
matched to a goal block.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from data.envs.stacking_goals import BW

SUCCESS_BONUS = 1.0  # block widths
SUCCESS_TOLERANCE = 0.5  # block widths, the scene's default
_SCALE = (1 / BW, 1 / BW, 1.0)  # table frame -> block widths


def goal_distances(positions: Tensor, goal: Tensor) -> Tensor:
    """Distance (..., K) in block widths of each object (positions (..., K, 3)) from its goal (K, 3)."""
    scale = positions.new_tensor(_SCALE)
    return torch.linalg.vector_norm((positions - goal.to(positions)) * scale, dim=-1)


def goal_cost(positions: Tensor, goal: Tensor, valid: Tensor, tolerance: float = SUCCESS_TOLERANCE) -> Tensor:
    """Planner cost (...,) of final positions (..., K, 3) for a goal (K, 3) over the ``valid`` (K,) objects."""
    distances = goal_distances(positions, goal)  # (..., K)
    valid = valid.to(distances.device)
    mean = (distances * valid).sum(-1) / valid.sum().clamp_min(1)
    success = ((distances <= tolerance) | ~valid).all(-1)
    return mean - SUCCESS_BONUS * success.to(mean.dtype)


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
