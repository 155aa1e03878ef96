"""Rerun views particular to AIR: each present object's window as a box and its glimpse and reconstruction.

Entities under a frame's prefix: ``boxes`` (Boxes2D in image pixels, one per present object, class id = slot),
``slot_<k>/glimpse`` (the image read through object k's window) and ``slot_<k>/glimpse_recon`` (the same
window of the model's reconstruction).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import torch
from torch import Tensor

from perception.air.transform import extract, window_boxes
from perception.outputs import ObjectsOutput
from perception.rerun_views import to_hwc


def present_slots(out: ObjectsOutput) -> list[int]:
    """Object slots (the background excluded) that hold a present object in an unbatched output."""
    return [k for k in range(out.slots.shape[0] - 1) if bool(out.masks[k].sum() > 0) and bool(out.slots[k].abs().sum() > 0)]


def log_air_views(rec: rr.RecordingStream, prefix: str, image: Tensor, out: ObjectsOutput, glimpse_size: int) -> None:
    """Log boxes and glimpses of one frame: ``image`` (C, H, W) and its unbatched AIR output."""
    size = tuple(image.shape[-2:])
    slots = present_slots(out)
    z_where = out.slots[:, :3]  # (K, 3): scale, x, y
    boxes = window_boxes(z_where[slots], size).cpu().numpy() if slots else np.zeros((0, 4), np.float32)
    rec.log(f"{prefix}/boxes", rr.Boxes2D(mins=boxes[:, :2], sizes=boxes[:, 2:], class_ids=np.asarray(slots, np.uint16)))
    if not slots:
        return
    pairs = torch.stack([image.to(out.recon), out.recon])[:, None].expand(-1, len(slots), -1, -1, -1)  # (2, M, C, H, W)
    glimpses = extract(pairs, z_where[slots][None].expand(2, -1, -1), glimpse_size)  # (2, M, C, g, g)
    for i, k in enumerate(slots):
        rec.log(f"{prefix}/slot_{k}/glimpse", rr.Image(to_hwc(glimpses[0, i])))
        rec.log(f"{prefix}/slot_{k}/glimpse_recon", rr.Image(to_hwc(glimpses[1, i])))
