"""Slot tracking of ``encode_sequence`` against its settings, ``sequence_iters`` and ``sequence_reorder``.

    daft-bench perception tracking --config perception/configs/slot_attention_sprites_cpu.yaml \\
        --ckpt RUN0/best.ckpt RUN1/best.ckpt --iters 3 2 1 [--reorder off on] [--breakdown]

For each checkpoint and each setting, on the config's held-out windows (``data.sequence_length`` + 1
frames): tracking consistency (as ``val/tracking``) and the FG-ARI of every frame after the first, the frames
whose slots start from the previous frame's. Prints a table and the mean over checkpoints.

``--breakdown`` also says where the breaks come from. It follows each object's majority slot (the slot holding
most of its pixels) from one frame to the next and splits these events into merged ones (that slot also holds
another object's majority in either frame) and clean ones, the latter into still objects (centre moved at most
0.5 px) and moving ones; it prints the share of merged events and the tracking of each group. It also scores
tracking on still windows, each window's first frame repeated: a slot that leaves its object there was moved by
the Slot Attention iterations alone.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from einops import rearrange
from torch import Tensor
from torch.nn import functional as F

from perception.checkpoint import load_model
from perception.cli import cli_main
from perception.metrics import fg_ari, overlap_counts

STILL_PX = 0.5  # an object whose centre moved at most this far between two frames counts as still


def majority_slots(pred_ids: Tensor, true_ids: Tensor, num_slots: int, num_objects: int) -> tuple[Tensor, Tensor, Tensor]:
    """Per frame and object (N, O): its majority slot (-1 where absent), whether another object's majority is the
    same slot, and its centre (N, O, 2) in pixels."""
    counts = rearrange(overlap_counts(pred_ids, true_ids, num_slots, num_objects), "n k o -> n o k")
    present = counts.sum(-1) > 0
    main = torch.where(present, counts.argmax(-1), -1)  # (N, O)
    same = (main[:, :, None] == main[:, None, :]) & present[:, :, None] & present[:, None, :]  # (N, O, O)
    true = rearrange(F.one_hot(true_ids.long(), num_objects + 1)[..., 1:], "n h w o -> n (h w) o").float()
    rows, cols = torch.meshgrid(torch.arange(true_ids.shape[-2]), torch.arange(true_ids.shape[-1]), indexing="ij")
    grid = rearrange(torch.stack([rows, cols], -1), "h w c -> (h w) c").float()  # (HW, 2)
    centre = torch.einsum("npo,pc->noc", true, grid) / counts.sum(-1, keepdim=True).clamp(min=1)
    return main, same.sum(-1) > 1, centre


def breakdown(out, batch: dict[str, Tensor]) -> np.ndarray:
    """(3, 2) counts of [events, kept] for merged, clean still and clean moving objects over a window batch."""
    b, t = batch["masks"].shape[:2]
    flat = (rearrange(x, "b t h w -> (b t) h w") for x in (out.pred_ids, batch["masks"]))
    main, shared, centre = (rearrange(x, "(b t) o ... -> b t o ...", b=b, t=t)
                            for x in majority_slots(*flat, out.slots.shape[-2], batch["classes"].shape[-1]))
    event = (main[:, 1:] >= 0) & (main[:, :-1] >= 0)  # (B, T - 1, O)
    kept = main[:, 1:] == main[:, :-1]
    merged = shared[:, 1:] | shared[:, :-1]
    still = (centre[:, 1:] - centre[:, :-1]).norm(dim=-1) <= STILL_PX
    groups = (event & merged, event & ~merged & still, event & ~merged & ~still)
    return np.array([[int(g.sum()), int((g & kept).sum())] for g in groups])


def still_window(batch: dict[str, Tensor]) -> dict[str, Tensor]:
    """The window batch (every key is per frame, (B, T + 1, ...)) with every frame replaced by its first."""
    return {key: value[:, :1].expand_as(value) for key, value in batch.items()}


@torch.no_grad()
def score(model, windows, detail: bool = False) -> dict[str, float | np.ndarray]:
    """Tracking and FG-ARI of the carried-over frames of ``model.encode_sequence``, averaged over window batches;
    with ``detail`` also the summed breakdown counts and the tracking of still windows."""
    tracking, ari, still, counts = [], [], [], np.zeros((3, 2), dtype=np.int64)
    for batch in windows:
        out = model.encode_sequence(batch["image"])
        tracking.append(model.sequence_metrics(out, batch)["tracking"].item())
        later = (rearrange(x[:, 1:], "b t h w -> (b t) h w") for x in (batch["masks"], out.pred_ids))
        ari.append(fg_ari(*later, out.slots.shape[-2]).mean().item())
        if detail:
            counts += breakdown(out, batch)
            still.append(model.evaluate_sequences(still_window(batch), "val")["tracking"].item())
    result = {"tracking": float(np.mean(tracking)), "fg_ari": float(np.mean(ari))}
    return {**result, "counts": counts, "still_tracking": float(np.mean(still))} if detail else result


def describe(result: dict) -> str:
    """Still-window tracking, the merged share, and the tracking of merged, clean still and clean moving objects."""
    counts = result["counts"]
    rate = [f"{kept / max(n, 1):.3f} ({n})" for n, kept in counts]
    return (f"still windows {result['still_tracking']:.3f}; majority slot: merged {counts[0, 0] / max(counts[:, 0].sum(), 1):.2f}"
            f" of events, kept {rate[0]}; clean still {rate[1]}; clean moving {rate[2]}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="the training config (its data section gives the windows)")
    parser.add_argument("--ckpt", nargs="+", required=True)
    parser.add_argument("--iters", type=int, nargs="+", default=[3, 2, 1])
    parser.add_argument("--reorder", nargs="+", choices=["off", "on"], default=["off"],
                        help="sequence_reorder settings to score (each with every --iters)")
    parser.add_argument("--breakdown", action="store_true", help="also print where the tracking breaks come from")


def run(args: argparse.Namespace) -> list[dict]:
    datamodule = cli_main(["--config", args.config, "--trainer.logger", "false"], run=False).datamodule
    datamodule.setup("validate")
    windows = datamodule.val_dataloader()[1]
    rows = []
    for path in args.ckpt:
        model = load_model(path)
        for iters in args.iters:
            for reorder in args.reorder:
                model.hparams.sequence_iters, model.hparams.sequence_reorder = iters, reorder == "on"
                result = score(model, windows, args.breakdown)
                rows.append({"checkpoint": path, "iters": iters, "reorder": reorder,
                             "tracking": result["tracking"], "fg_ari": result["fg_ari"]})
                print(f"{path} {iters} iters, reorder {reorder}: tracking {result['tracking']:.3f}, "
                      f"FG-ARI {result['fg_ari']:.3f}", flush=True)
                if args.breakdown:
                    print(f"  {describe(result)}", flush=True)
    return rows
