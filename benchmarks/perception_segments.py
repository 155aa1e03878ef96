"""Where FG-ARI is lost: objects that share a slot, objects split over slots, object pixels in the background slot.

    daft-bench perception segments --config perception/configs/slot_attention_stacking_cpu.yaml \\
        --ckpt RUN/last.ckpt [RUN2/last.ckpt ...] [--test] [--train-batches 16]

On the held-out frames of the config (``--test`` adds its test split, ``--train-batches`` training frames), per
checkpoint:

- FG-ARI as ``val/fg_ari`` computes it, and its mean over the frames with n visible objects;
- FG-ARI on object interiors only (pixels whose four neighbours belong to the same object). At 32x32 a stacking
  block is about 4 pixels across, so most of its pixels are edge pixels; this says how much is lost at edges;
- over visible objects: merged (the object's majority slot is also another object's majority slot), split (a
  second slot holds at least a quarter of it), and the share of object pixels that fall in the background slot
  (the slot holding most background pixels of the frame).
"""

from __future__ import annotations

import argparse

import torch
from torch import Tensor
from torch.nn import functional as F

from benchmarks.perception_classes import frame_splits
from perception.checkpoint import load_model
from perception.metrics import fg_ari, overlap_counts

SPLIT = 0.25  # an object is split when a second slot holds at least this share of its pixels


def interior(true_ids: Tensor) -> Tensor:
    """(B, H, W) bool: object pixels whose four neighbours are the same object (the frame's border counts as other)."""
    h, w = true_ids.shape[-2:]
    padded = F.pad(true_ids, (1, 1, 1, 1), value=-1)  # (B, H + 2, W + 2)
    same = [padded[:, 1 + dy:1 + dy + h, 1 + dx:1 + dx + w] == true_ids for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1))]
    return (true_ids > 0) & torch.stack(same).all(0)


def segment_errors(pred_ids: Tensor, true_ids: Tensor, num_slots: int, num_objects: int) -> dict[str, Tensor]:
    """Per frame: FG-ARI (B,), interior FG-ARI (B,), visible objects (B,), and merged, split, object and
    background-slot pixel counts (B,) for the sums over frames."""
    overlap = overlap_counts(pred_ids, true_ids, num_slots, num_objects)  # (B, K, O) pixels
    size = overlap.sum(1)  # (B, O)
    seen = size > 0  # (B, O)
    owner = overlap.argmax(1)  # (B, O) majority slot of each object
    shares_owner = (owner[:, :, None] == owner[:, None, :]) & seen[:, None, :]  # (B, O, O), the diagonal included
    second = (overlap / size[:, None].clamp(min=1)).topk(2, dim=1).values[:, 1]  # (B, O) second-largest slot share
    # the background as the only "object": its pixels in every slot
    background = overlap_counts(pred_ids, (true_ids == 0).long(), num_slots, 1)[..., 0].argmax(1)  # (B,) slot index
    in_background = overlap.gather(1, background[:, None, None].expand(-1, 1, num_objects))[:, 0]  # (B, O)
    return {
        "fg_ari": fg_ari(true_ids, pred_ids, num_slots),
        "interior_fg_ari": fg_ari(torch.where(interior(true_ids), true_ids, 0), pred_ids, num_slots),
        "visible": seen.sum(1),
        "merged": ((shares_owner.sum(2) > 1) & seen).sum(1),
        "split": ((second >= SPLIT) & seen).sum(1),
        "object_pixels": size.sum(1),
        "background_pixels": (in_background * seen).sum(1),
    }


@torch.no_grad()
def score(model, batches) -> dict[str, Tensor]:
    parts = []
    for batch in batches:
        out = model(batch["image"])
        parts.append(segment_errors(out.pred_ids, batch["masks"], out.slots.shape[-2], batch["classes"].shape[-1]))
    return {key: torch.cat([p[key] for p in parts]) for key in parts[0]}


def summarise(path: str, split: str, r: dict[str, Tensor]) -> dict:
    """One results row: means over frames, shares over visible objects."""
    objects = r["visible"].sum().clamp(min=1)
    by_count = {f"fg_ari_{n}_objects": float(r["fg_ari"][r["visible"] == n].mean())
                for n in r["visible"].unique().tolist() if n > 0}
    return {"checkpoint": path, "split": split, "frames": len(r["fg_ari"]), "fg_ari": float(r["fg_ari"].nanmean()),
            "interior_fg_ari": float(r["interior_fg_ari"].nanmean()), "merged": float(r["merged"].sum() / objects),
            "split_objects": float(r["split"].sum() / objects),
            "background_share": float(r["background_pixels"].sum() / r["object_pixels"].sum().clamp(min=1)),
            **by_count}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="the training config (its data section gives the frames)")
    parser.add_argument("--ckpt", nargs="+", required=True)
    parser.add_argument("--test", action="store_true", help="score data.test_path too")
    parser.add_argument("--train-batches", type=int, default=0,
                        help="shuffled training batches to score too (0: none), against held-out frames: does it overfit?")


def run(args: argparse.Namespace) -> list[dict]:
    splits = frame_splits(args.config, args.test, args.train_batches)
    rows = []
    for path in args.ckpt:
        model = load_model(path)
        for split, batches in splits.items():
            rows.append(summarise(path, split, score(model, batches())))
            print(f"{path} {split}: FG-ARI {rows[-1]['fg_ari']:.3f}", flush=True)
    return rows
