"""Where the slot classifier's errors come from: clean slots against merged or partial ones.

    daft-bench perception classes --config perception/configs/slot_attention_sprites_cpu.yaml \\
        --ckpt RUN/best.ckpt RUN/last.ckpt [--train-batches 32] [--test]

``val/class_acc`` scores the predicted class of every slot matched to a ground-truth object (Hungarian on mask
IoU), so a segmentation error counts against the classifier too. This script splits the matched objects by the
state of their slot:

- clean: the slot holds most of the object's pixels (> 1/2) and little of any other object (>= 9/10 of the
  slot's object pixels are this object's);
- merged: the slot holds most of the object, but more than 1/10 of its object pixels are other objects';
- partial: the slot holds at most half of the object (the object is split, or matched to a background slot).

It prints, per checkpoint and split (held-out episodes of the training file; ``--train-batches`` batches of
training frames; ``--test`` the test split), the accuracy as ``val/class_acc`` computes it (mean over frames),
and the share and accuracy of each group over objects, with how many of the errors are "empty" predictions.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Callable, Sequence

import numpy as np
import torch

from perception.checkpoint import load_model
from perception.cli import cli_main
from perception.metrics import match_slots, object_accuracy, overlap_counts

GROUPS = ("clean", "merged", "partial")
OWN, PURE = 0.5, 0.9  # a clean slot holds more than OWN of its object, and its object pixels are >= PURE this object's


@torch.no_grad()
def score(model, batches) -> dict[str, float]:
    """Frame-mean accuracy, and per group the number of objects, the correct ones and the "empty" predictions."""
    frame_acc, counts = [], np.zeros((len(GROUPS), 3), dtype=np.int64)  # [objects, correct, predicted empty]
    for batch in batches:
        out = model(batch["image"])
        num_slots, num_objects = out.slots.shape[-2], batch["classes"].shape[-1]
        matches = match_slots(out.pred_ids, batch["masks"], num_slots, num_objects)  # (B, K)
        pred = out.class_logits.argmax(-1)  # (B, K)
        frame_acc.append(object_accuracy(pred, matches, batch["classes"]))
        overlap = overlap_counts(out.pred_ids, batch["masks"], num_slots, num_objects)  # (B, K, O) pixels
        matched = matches >= 0
        obj = matches.clamp(min=0)
        held = torch.gather(overlap, 2, obj[..., None])[..., 0]  # (B, K) pixels of the matched object in its slot
        own = held / overlap.sum(1).gather(1, obj).clamp(min=1)  # share of the object in its slot
        pure = held / overlap.sum(2).clamp(min=1)  # share of the slot's object pixels that are this object's
        group = torch.where(own <= OWN, 2, torch.where(pure < PURE, 1, 0))  # (B, K) index into GROUPS
        truth = torch.gather(batch["classes"], 1, obj)
        for g in range(len(GROUPS)):
            sel = matched & (group == g)
            counts[g] += [int(sel.sum()), int((sel & (pred == truth)).sum()),
                          int((sel & (pred == out.class_logits.shape[-1] - 1)).sum())]
    total = counts[:, 0].sum()
    result = {"frame_acc": float(torch.cat(frame_acc).nanmean()), "objects": int(total),
              "object_acc": counts[:, 1].sum() / max(total, 1),
              "empty_share_of_errors": counts[:, 2].sum() / max(total - counts[:, 1].sum(), 1)}
    for g, name in enumerate(GROUPS):
        result[f"{name}_share"] = counts[g, 0] / max(total, 1)
        result[f"{name}_acc"] = counts[g, 1] / max(counts[g, 0], 1)
    return result


def frame_splits(config: str, test: bool, train_batches: int = 0, overrides: Sequence[str] = ()) -> dict[str, Callable]:
    """The frame batches of a training config: its held-out episodes, optionally ``train_batches`` shuffled training
    batches (the same for every call) and the test split; each split a function returning an iterable of batches."""
    datamodule = cli_main(["--config", config, "--trainer.logger", "false", *overrides], run=False).datamodule
    datamodule.setup("fit")
    splits = {"held-out": lambda: datamodule.val_dataloader()[0]}
    if train_batches:
        torch.manual_seed(0)
        train = list(itertools.islice(datamodule.train_dataloader(), train_batches))
        splits["train"] = lambda: train
    if test:
        datamodule.setup("test")
        splits["test"] = lambda: datamodule.test_dataloader()[0]
    return splits


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="the training config (its data section gives the frames)")
    parser.add_argument("--ckpt", nargs="+", required=True)
    parser.add_argument("--train-batches", type=int, default=32, help="training batches to score too (0: none)")
    parser.add_argument("--test", action="store_true", help="score data.test_path too")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides, e.g. --data.max_val_frames=null")


def run(args: argparse.Namespace) -> list[dict]:
    splits = frame_splits(args.config, args.test, args.train_batches, args.overrides)
    rows = []
    for path in args.ckpt:
        model = load_model(path)
        for split, batches in splits.items():
            rows.append({"checkpoint": path, "split": split, **score(model, batches())})
            print(f"{path} {split}: class acc {rows[-1]['frame_acc']:.3f}", flush=True)
    return rows
