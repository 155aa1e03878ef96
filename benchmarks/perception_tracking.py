"""Slot tracking against the Slot Attention iterations spent on each carried-over frame (``sequence_iters``).

    python benchmarks/perception_tracking.py --config perception/configs/slot_attention_sprites_cpu.yaml \\
        --ckpt RUN0/best.ckpt RUN1/best.ckpt --iters 3 2 1

For each checkpoint and each iteration count, on the config's held-out windows (``data.sequence_length`` + 1
frames): tracking consistency (as ``val/tracking``) and the FG-ARI of every frame after the first, the frames
whose slots start from the previous frame's. Prints a table and the mean over checkpoints.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from einops import rearrange

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout's packages, from any directory
from perception.checkpoint import load_model  # noqa: E402
from perception.cli import cli_main  # noqa: E402
from perception.metrics import fg_ari  # noqa: E402


@torch.no_grad()
def score(model, windows) -> tuple[float, float]:
    """(tracking, FG-ARI of the carried-over frames) of ``model.encode_sequence``, averaged over window batches."""
    tracking, ari = [], []
    for batch in windows:
        out = model.encode_sequence(batch["image"])
        tracking.append(model.sequence_metrics(out, batch)["tracking"].item())
        later = (rearrange(x[:, 1:], "b t h w -> (b t) h w") for x in (batch["masks"], out.pred_ids))
        ari.append(fg_ari(*later, out.slots.shape[-2]).mean().item())
    return float(np.mean(tracking)), float(np.mean(ari))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="the training config (its data section gives the windows)")
    parser.add_argument("--ckpt", nargs="+", required=True)
    parser.add_argument("--iters", type=int, nargs="+", default=[3, 2, 1])
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    datamodule = cli_main(["--config", args.config, "--trainer.logger", "false"], run=False).datamodule
    datamodule.setup("validate")
    windows = datamodule.val_dataloader()[1]
    results = np.zeros((len(args.ckpt), len(args.iters), 2))
    print("checkpoint | " + " | ".join(f"{n} iters: tracking, FG-ARI" for n in args.iters))
    for i, path in enumerate(args.ckpt):
        model = load_model(path)
        for j, iters in enumerate(args.iters):
            model.hparams.sequence_iters = iters
            results[i, j] = score(model, windows)
        print(f"{path} | " + " | ".join(f"{t:.3f}, {a:.3f}" for t, a in results[i]), flush=True)
    mean = results.mean(axis=0)
    print(f"mean of {len(args.ckpt)} | " + " | ".join(f"{t:.3f}, {a:.3f}" for t, a in mean))


if __name__ == "__main__":
    main()
