"""Object-discovery metrics as pure functions returning one value per sample.

* :func:`fg_ari` — foreground adjusted Rand index (DeepMind's recipe: argmax of the predicted masks, ground-truth
  background excluded, float64, vectorised over the batch).
* :func:`match_slots` — Hungarian matching of slots to ground-truth instance masks on mask IoU.
* :func:`tracking_consistency` — how often a ground-truth object keeps its slot from one frame to the next.
* :func:`object_accuracy` — accuracy of predicted slot classes on the ground-truth objects they were matched to.

The functions know nothing about the model that made the masks, so any object-centric model can be scored.
"""

from __future__ import annotations

import numpy as np
import torch
from einops import rearrange
from scipy.optimize import linear_sum_assignment
from torch import Tensor
from torch.nn import functional as F


def fg_ari(true_ids: Tensor, pred_ids: Tensor, num_pred: int | None = None) -> Tensor:
    """Foreground adjusted Rand index of each sample.

    Args:
        true_ids: (B, ...) int ground-truth instance ids, 0 = background (ignored), ``k + 1`` = object ``k``.
        pred_ids: (B, ...) int predicted group of every pixel (e.g. the argmax over slots of the decoder masks).
        num_pred: number of predicted groups; inferred from ``pred_ids`` when omitted.

    Returns:
        (B,) float64. A sample whose foreground and prediction are both a single group, or whose points are all
        their own groups, scores 1 (the convention of scikit-learn's ``adjusted_rand_score``).
    """
    if true_ids.shape != pred_ids.shape:
        raise ValueError(f"true_ids {tuple(true_ids.shape)} and pred_ids {tuple(pred_ids.shape)} must have one shape")
    if true_ids.dtype.is_floating_point or pred_ids.dtype.is_floating_point:
        raise ValueError("fg_ari takes integer id maps; take the argmax of soft masks first")
    true_ids = rearrange(true_ids.long(), "b ... -> b (...)")  # (B, N)
    pred_ids = rearrange(pred_ids.long(), "b ... -> b (...)")  # (B, N)
    if true_ids.numel() and min(int(true_ids.min()), int(pred_ids.min())) < 0:
        raise ValueError("fg_ari ids must be non-negative")
    num_true = int(true_ids.max()) + 1 if true_ids.numel() else 1
    num_pred = num_pred if num_pred is not None else (int(pred_ids.max()) + 1 if pred_ids.numel() else 1)
    true_onehot = F.one_hot(true_ids, max(num_true, 2))[..., 1:].double()  # (B, N, G_true), background dropped
    pred_onehot = F.one_hot(pred_ids, num_pred).double()  # (B, N, G_pred)
    pred_onehot = pred_onehot * true_onehot.sum(-1, keepdim=True)  # background pixels leave the prediction too
    n_ij = torch.einsum("bng,bnh->bgh", true_onehot, pred_onehot)  # (B, G_true, G_pred) contingency table
    a_i = n_ij.sum(2)  # (B, G_true)
    b_j = n_ij.sum(1)  # (B, G_pred)
    n = a_i.sum(1)  # (B,)
    # pair counts as n(n - 1); the factor 1/2 of C(n, 2) cancels in the ratio
    index = (n_ij * (n_ij - 1)).sum((1, 2))
    sum_a = (a_i * (a_i - 1)).sum(1)
    sum_b = (b_j * (b_j - 1)).sum(1)
    expected = sum_a * sum_b / (n * (n - 1)).clamp(min=1)
    max_index = (sum_a + sum_b) / 2
    denominator = max_index - expected
    ari = (index - expected) / torch.where(denominator == 0, torch.ones_like(denominator), denominator)
    return torch.where(denominator == 0, torch.ones_like(ari), ari)


def overlap_counts(pred_ids: Tensor, true_ids: Tensor, num_slots: int, num_objects: int) -> Tensor:
    """Pixels of every ground-truth object in every predicted slot segment.

    Args:
        pred_ids: (B, H, W) int slot index of each pixel.
        true_ids: (B, H, W) int, 0 background, ``k + 1`` object ``k``.

    Returns:
        (B, num_slots, num_objects) float32.
    """
    pred = rearrange(F.one_hot(pred_ids.long(), num_slots), "b h w k -> b k (h w)").float()  # (B, K, N)
    true = rearrange(F.one_hot(true_ids.long(), num_objects + 1)[..., 1:], "b h w o -> b o (h w)").float()  # (B, O, N)
    return torch.einsum("bkn,bon->bko", pred, true)


def mask_iou(pred_ids: Tensor, true_ids: Tensor, num_slots: int, num_objects: int) -> Tensor:
    """IoU (B, num_slots, num_objects) float32 between every predicted slot segment and every ground-truth object
    segment; arguments as :func:`overlap_counts`."""
    intersection = overlap_counts(pred_ids, true_ids, num_slots, num_objects)
    slot_size = F.one_hot(pred_ids.long(), num_slots).flatten(1, 2).sum(1).float()  # (B, K)
    union = slot_size[:, :, None] + intersection.sum(1, keepdim=True) - intersection  # object size: its pixels in any slot
    return intersection / union.clamp(min=1)


def match_slots(pred_ids: Tensor, true_ids: Tensor, num_slots: int, num_objects: int) -> Tensor:
    """Hungarian matching of slots to ground-truth objects, maximising the total mask IoU.

    Args:
        pred_ids: (B, H, W) int slot index of each pixel (argmax of the decoder masks).
        true_ids: (B, H, W) int, 0 background, ``k + 1`` object ``k``.
        num_slots: K, the number of slots.
        num_objects: O, the dataset's maximum number of objects.

    Returns:
        (B, K) int64 index of the object matched to each slot, -1 where the slot matched nothing (no overlap).
    """
    if pred_ids.shape != true_ids.shape or pred_ids.dim() != 3:
        raise ValueError(f"pred_ids {tuple(pred_ids.shape)} and true_ids {tuple(true_ids.shape)} must both be (B, H, W)")
    if int(true_ids.max()) > num_objects:
        raise ValueError(f"true_ids holds object id {int(true_ids.max()) - 1}, but num_objects is {num_objects}")
    iou = mask_iou(pred_ids, true_ids, num_slots, num_objects).cpu().numpy()  # (B, K, O)
    matches = np.full((iou.shape[0], num_slots), -1, dtype=np.int64)
    for b, cost in enumerate(iou):
        slots, objects = linear_sum_assignment(cost, maximize=True)
        keep = cost[slots, objects] > 0
        matches[b, slots[keep]] = objects[keep]
    return torch.from_numpy(matches).to(pred_ids.device)


def tracking_consistency(matches: Tensor, num_objects: int) -> Tensor:
    """Fraction of (object, consecutive frame pair) events in which the object keeps the same slot.

    Args:
        matches: (B, T, K) int64 object matched to each slot per frame (from :func:`match_slots`), -1 none.
        num_objects: O, the dataset's maximum number of objects.

    Returns:
        (B,) float64; NaN for a sequence where no object is matched in two consecutive frames.
    """
    if matches.dim() != 3:
        raise ValueError(f"matches must be (B, T, K), got {tuple(matches.shape)}")
    slot_ids = torch.arange(matches.shape[-1], device=matches.device)
    # (B, T, K, O): slot k holds object o at frame t
    holds = F.one_hot(matches.clamp(min=0), num_objects).bool() & (matches >= 0)[..., None]
    slot_of = torch.where(holds.any(2), (holds.long() * slot_ids[:, None]).sum(2), -1)  # (B, T, O)
    both = (slot_of[:, 1:] >= 0) & (slot_of[:, :-1] >= 0)  # (B, T - 1, O)
    same = both & (slot_of[:, 1:] == slot_of[:, :-1])
    total = both.sum((1, 2)).double()
    return torch.where(total > 0, same.sum((1, 2)).double() / total.clamp(min=1), torch.full_like(total, float("nan")))


def slot_labels(matches: Tensor, classes: Tensor, empty_class: int) -> Tensor:
    """Class label of each slot: the class of its matched object, or ``empty_class`` where it matched nothing.

    Args:
        matches: (..., K) int64 from :func:`match_slots`.
        classes: (..., O) int64 ground-truth classes (-1 padding).

    Returns:
        (..., K) int64.
    """
    gathered = torch.gather(classes, -1, matches.clamp(min=0))
    return torch.where((matches >= 0) & (gathered >= 0), gathered, torch.full_like(gathered, empty_class))


def object_accuracy(pred_classes: Tensor, matches: Tensor, classes: Tensor) -> Tensor:
    """Per-sample accuracy of the predicted class on slots matched to a ground-truth object.

    Args:
        pred_classes: (B, K) int64 predicted class of each slot.
        matches: (B, K) int64 from :func:`match_slots`.
        classes: (B, O) int64 ground-truth classes.

    Returns:
        (B,) float64; NaN where no slot is matched.
    """
    matched = matches >= 0
    correct = matched & (pred_classes == torch.gather(classes, -1, matches.clamp(min=0)))
    total = matched.sum(-1).double()
    return torch.where(total > 0, correct.sum(-1).double() / total.clamp(min=1), torch.full_like(total, float("nan")))
