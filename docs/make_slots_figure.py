"""Write a picture of a perception checkpoint's slot decomposition of held-out frames.

One row per frame: the input, the reconstruction, the ground-truth masks, the slot (argmax of the slot masks) of
each ground-truth object pixel, then each slot's own reconstruction (its RGB times its mask), captioned with its
predicted class.

By default the frames are three spread over the held-out episodes, the last ``--val-fraction`` of the file's
episodes, which the datamodule validates on when the config names no ``val_path``; that fraction and the frames'
resizing default to the checkpoint's own data settings.

To run: python docs/make_slots_figure.py --ckpt CKPT --data datasets/perception/sprites_train.h5 \\
            --frames 4800 5000 5200 --out docs/slot_attention_sprites_slots.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import torch
from make_scene_figure import mask_colours, panel
from torch.utils.data import default_collate

from data import TrajectoryDataset
from data.datasets import holdout_episodes
from perception.checkpoint import model_from_checkpoint, read_checkpoint, training_interpolation
from perception.datamodule import resize_frames
from perception.rerun_views import to_hwc


def titled(figure: np.ndarray, title: str, height: int = 34) -> np.ndarray:
    """``figure`` (H, W, 3) uint8 under a white band holding ``title``."""
    band = np.full((height, figure.shape[1], 3), 255, np.uint8)
    cv2.putText(band, title, (6, height - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([band, figure], axis=0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--data", required=True, help="trajectory HDF5 file with images and masks")
    parser.add_argument("--frames", type=int, nargs="+",
                        help="frame indices in the file (default: three spread over the held-out episodes)")
    parser.add_argument("--val-fraction", type=float, help="default: the data.val_fraction the checkpoint was trained with")
    parser.add_argument("--interpolation", help="default: the data.image_interpolation the checkpoint was trained with")
    parser.add_argument("--scale", type=int, default=4)
    parser.add_argument("--title", help="the figure's title (default: the model class, data file and checkpoint)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    checkpoint = read_checkpoint(args.ckpt)
    model = model_from_checkpoint(checkpoint, args.ckpt)
    trained = checkpoint.get("datamodule_hyper_parameters", {})
    val_fraction = trained.get("val_fraction", 0.1) if args.val_fraction is None else args.val_fraction
    interpolation = args.interpolation or training_interpolation(checkpoint)
    dataset = TrajectoryDataset(args.data, keys=("images", "masks"))
    class_names = [*dataset.class_names, "empty"]
    if args.frames:
        frames = sorted(set(args.frames))
    else:  # the file rows of the held-out episodes, three spread evenly over them
        rows = TrajectoryDataset(args.data, keys=("images",),
                                 episodes=holdout_episodes(dataset.num_episodes, val_fraction)[1]).index
        frames = rows[np.linspace(0, len(rows) - 1, 3).round().astype(int)].tolist()
    item = resize_frames(default_collate([dataset[i] for i in frames]), model.image_shape[1:], interpolation)
    with torch.no_grad():
        out = model(item["image"])
    num_slots = out.masks.shape[1]
    classes = out.class_logits.argmax(-1)  # (B, K)
    rows = []
    for b in range(len(frames)):
        # FG-ARI scores only the objects' pixels; the background's split between slots is left black
        on_objects = np.where(item["masks"][b].numpy() > 0, out.pred_ids[b].numpy() + 1, 0).astype(np.uint8)
        tiles = [panel(to_hwc(item["image"][b]), f"frame {frames[b]}", args.scale),
                 panel(to_hwc(out.recon[b]), "reconstruction", args.scale),
                 panel(mask_colours(item["masks"][b].numpy().astype(np.uint8)), "true masks", args.scale),
                 panel(mask_colours(on_objects), "slot per object", args.scale)]
        tiles += [panel(to_hwc(out.masks[b, k] * out.slot_rgb[b, k]), f"{k}: {class_names[classes[b, k]]}", args.scale)
                  for k in range(num_slots)]
        rows.append(np.concatenate(tiles, axis=1))
    title = args.title or f"{type(model).__name__} slots on frames of {Path(args.data).name} ({Path(args.ckpt).name})"
    figure = titled(np.concatenate(rows, axis=0), title)
    cv2.imwrite(args.out, cv2.cvtColor(figure, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out} ({figure.shape[1]}x{figure.shape[0]})")


if __name__ == "__main__":
    main()
