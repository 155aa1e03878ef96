"""A consistent slot order over time for Slot Attention: each frame's slots put in the order of the previous one's.

Carrying slots over (SAVi) keeps slot k on one object only while the iterations do not exchange two slots; in
some trained models they do, even for objects that stand still. Matching each frame's soft masks to the previous
frame's (Hungarian on their overlap) puts such slots back in place.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor


def order_like(previous_masks: Tensor, masks: Tensor) -> Tensor:
    """Slot order (B, K) int64 that makes slot k of ``masks`` overlap slot k of ``previous_masks`` most in total.

    Args:
        previous_masks: (B, K, 1, H, W) soft masks of the previous frame, in the order to keep.
        masks: (B, K, 1, H, W) soft masks of this frame.
    """
    if previous_masks.shape != masks.shape:
        raise ValueError(f"previous_masks {tuple(previous_masks.shape)} and masks {tuple(masks.shape)} must have one shape")
    overlap = torch.einsum("bkchw,bjchw->bkj", previous_masks, masks).detach().cpu().numpy()  # (B, K prev, K now)
    order = np.stack([linear_sum_assignment(cost, maximize=True)[1] for cost in overlap])  # rows come back sorted
    return torch.from_numpy(order).long().to(masks.device)
