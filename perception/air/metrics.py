"""AIR's held-out scores: counting accuracy and the position error of z_where against the true object centres.

The true objects of a frame are those visible in its instance mask (at least one pixel at the model's
resolution); their centres are the mask centroids, so the scores need no scene-specific coordinates.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from perception.air.transform import centres_to_pixels, mask_centres


def true_counts(masks: Tensor, num_objects: int) -> Tensor:
    """(B,) int64 number of objects visible in instance masks (B, H, W)."""
    _, visible = mask_centres(masks, num_objects)
    return visible.sum(-1)


def count_accuracy(z_pres: Tensor, masks: Tensor, num_objects: int) -> Tensor:
    """(B,) float 1 where the number of present objects (z_pres (B, N)) equals the visible count, else 0."""
    return (z_pres.sum(-1).round().long() == true_counts(masks, num_objects)).float()


def position_errors(z_where: Tensor, z_pres: Tensor, masks: Tensor, num_objects: int) -> Tensor:
    """(B,) mean distance in pixels between matched predicted and true object centres (NaN: nothing to match).

    Present windows (z_where (B, N, 3), z_pres (B, N)) are matched to visible objects by the Hungarian
    algorithm on centre distance; unmatched objects (a wrong count) do not enter the mean.
    """
    size = tuple(masks.shape[-2:])
    pred = centres_to_pixels(z_where[..., 1:], size).detach().cpu().numpy()  # (B, N, 2)
    true, visible = (x.cpu().numpy() for x in mask_centres(masks, num_objects))  # (B, O, 2), (B, O)
    present = z_pres.detach().cpu().numpy() > 0.5
    errors = np.full(len(pred), np.nan)
    for b in range(len(pred)):
        p, t = pred[b][present[b]], true[b][visible[b]]
        if len(p) and len(t):
            dist = np.linalg.norm(p[:, None] - t[None], axis=-1)
            rows, cols = linear_sum_assignment(dist)
            errors[b] = dist[rows, cols].mean()
    return torch.from_numpy(errors)
