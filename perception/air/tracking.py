"""A consistent object order over time for AIR, whose step order follows the scene rather than the objects.

Frame by frame, present objects are matched to the previous frame's slots (Hungarian on the distance between
window centres), so slot k keeps following one object; new objects take free slots.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor


def track_order(z_where: Tensor, z_pres: Tensor, miss_cost: float = 1.0) -> Tensor:
    """Per-frame permutations (B, T, N) of the N steps so that slot k follows one object.

    Args:
        z_where: (B, T, N, 3) windows (scale, x, y) per frame and step.
        z_pres: (B, T, N) presence (0/1).
        miss_cost: cost (normalised image units) of ending a track or starting one; a present object farther
            than ``2 * miss_cost`` from every previous object starts a new track.

    Returns:
        (B, T, N) int64: slot k of frame t holds step ``order[b, t, k]``.
    """
    b, t, n = z_pres.shape
    centres = z_where[..., 1:].detach().cpu().numpy()  # (B, T, N, 2)
    present = z_pres.detach().cpu().numpy() > 0.5  # (B, T, N)
    order = np.tile(np.arange(n), (b, t, 1))
    for i in range(b):
        for f in range(1, t):
            prev = order[i, f - 1]
            prev_xy, prev_on = centres[i, f - 1, prev], present[i, f - 1, prev]  # in slot order
            cur_xy, cur_on = centres[i, f], present[i, f]  # in step order
            dist = np.linalg.norm(prev_xy[:, None] - cur_xy[None], axis=-1)  # (slots, steps)
            both = prev_on[:, None] & cur_on[None]
            one = prev_on[:, None] ^ cur_on[None]
            cost = np.where(both, dist, np.where(one, miss_cost, 0.0))
            slots, steps = linear_sum_assignment(cost)
            order[i, f, slots] = steps
    return torch.from_numpy(order).to(z_pres.device)
