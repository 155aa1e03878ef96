"""Held-out quality of trained AIR checkpoints: counting accuracy, position error, reconstruction error, seeds.

    daft-perception fit --config perception/configs/air_sprites_cpu.yaml --seed_everything S ...   # one per seed
    daft-bench perception air --data datasets/air_sprites_test.h5 --ckpt RUN0/last.ckpt RUN1/last.ckpt ...
    daft-bench perception air --data FILE.h5 --ckpt RUN0/last.ckpt --picture boxes.png  # + a picture

Per checkpoint, on every frame of ``--data`` (a file no run trained on), resized to the model's resolution:
``count_acc`` (predicted number of present objects == number of objects visible in the ground-truth mask),
the same split by true count, ``pos_err_px`` (mean distance in pixels at the model's resolution between
present windows' centres and the matched true mask centroids, Hungarian on distance), ``mse`` (pixel
reconstruction error), FG-ARI and ``class_acc`` (the classifier's accuracy on windows matched to an object).
A seed succeeds when its count accuracy reaches ``--success``.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader

from data import TrajectoryDataset
from perception.air import AIR, count_accuracy, position_errors, true_counts
from perception.air.transform import window_boxes
from perception.checkpoint import load_model
from perception.datamodule import IMAGE_KEYS, TRUTH_KEYS, Resized
from perception.metrics import fg_ari, object_accuracy
from perception.rerun_views import to_hwc


@torch.no_grad()
def evaluate(model: AIR, data: str, batch_size: int) -> dict[str, float]:
    """Scores of one model on every frame of ``data``."""
    dataset = Resized(TrajectoryDataset(data, keys=IMAGE_KEYS + TRUTH_KEYS), model.image_shape[1:])
    sums: dict[str, list[float]] = defaultdict(list)
    for batch in DataLoader(dataset, batch_size=batch_size):
        image, masks = batch["image"], batch["masks"]
        num_objects = batch["classes"].shape[-1]
        s = model.infer(image)
        out = model.objects(s)
        correct = count_accuracy(s.z_pres, masks, num_objects)
        sums["count_acc"] += correct.tolist()
        for count, ok in zip(true_counts(masks, num_objects).tolist(), correct.tolist()):
            sums[f"count_acc@{count}"].append(ok)
        sums["pos_err_px"] += [e for e in position_errors(s.z_where, s.z_pres, masks, num_objects).tolist() if e == e]
        sums["mse"] += ((out.recon - image) ** 2).mean((1, 2, 3)).tolist()
        sums["fg_ari"] += fg_ari(masks, out.pred_ids, out.slots.shape[-2]).tolist()
        matches, _ = model.slot_targets(out, batch)
        sums["class_acc"] += [a for a in object_accuracy(out.class_logits.argmax(-1), matches, batch["classes"]).tolist() if a == a]
    return {name: float(np.mean(values)) for name, values in sorted(sums.items())}


def with_labels(picture: np.ndarray, title: str, row_labels: list[str], top: int = 30, left: int = 130) -> np.ndarray:
    """``picture`` (H, W, 3) uint8 with a title band above and one label per row (equal heights) on the left."""
    h, w, _ = picture.shape
    out = np.full((h + top, w + left, 3), 255, np.uint8)
    out[top:, left:] = picture
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(out, title, (8, top - 10), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for r, label in enumerate(row_labels):
        y = top + (2 * r + 1) * h // (2 * len(row_labels))
        cv2.putText(out, label, (8, y), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return out


@torch.no_grad()
def save_boxes_picture(model: AIR, data: str, path: str, frames: int = 6, zoom: int = 6) -> None:
    """A PNG of ``frames`` frames of ``data`` (top) and AIR's reconstructions (bottom), each present object's
    window drawn as a box, coloured by inference step."""
    dataset = Resized(TrajectoryDataset(data, keys=IMAGE_KEYS), model.image_shape[1:])
    picks = np.linspace(0, len(dataset) - 1, frames).astype(int)
    image = torch.stack([dataset[int(i)]["image"] for i in picks])  # (F, C, H, W)
    s = model.infer(image)
    size = tuple(image.shape[-2:])
    boxes = window_boxes(s.z_where, size) * zoom  # (F, N, 4) pixels of the zoomed picture
    colours = [(255, 255, 255), (255, 160, 0), (0, 200, 255), (255, 0, 200), (120, 255, 120), (255, 255, 0)]
    rows = []
    for pictures in (image, s.recon):
        tiles = []
        for f, picture in enumerate(pictures):
            tile = np.ascontiguousarray(cv2.resize(to_hwc(picture), (size[1] * zoom, size[0] * zoom), interpolation=cv2.INTER_NEAREST))
            for k in torch.nonzero(s.z_pres[f]).flatten().tolist():
                x, y, w, h = boxes[f, k].round().int().tolist()
                cv2.rectangle(tile, (x, y), (x + w, y + h), colours[k % len(colours)], 1)
            tiles.append(np.pad(tile, ((2, 2), (2, 2), (0, 0)), constant_values=128))
        rows.append(np.concatenate(tiles, axis=1))
    title = f"AIR on {str(data).rsplit('/', 1)[-1]}: one box per present object, coloured by inference step"
    cv2.imwrite(path, cv2.cvtColor(with_labels(np.concatenate(rows, axis=0), title, ["frame", "reconstruction"]), cv2.COLOR_RGB2BGR))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="held-out trajectory file with masks")
    parser.add_argument("--ckpt", nargs="+", required=True, help="one checkpoint per seed")
    parser.add_argument("--success", type=float, default=0.95, help="count accuracy a seed must reach")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--picture", help="also write a PNG of the first checkpoint's boxes on frames of --data")


def run(args: argparse.Namespace) -> list[dict]:
    rows = []
    for path in args.ckpt:
        model = load_model(path)
        if not isinstance(model, AIR):
            raise SystemExit(f"{path}: not an AIR checkpoint ({type(model).__name__})")
        step = int(torch.load(path, map_location="cpu", weights_only=True)["global_step"])
        scores = evaluate(model, args.data, args.batch_size)
        rows.append({"checkpoint": path, "step": step, **scores, "success": scores["count_acc"] >= args.success})
        print(f"{path} (step {step}): " + "  ".join(f"{k}={v:.3f}" for k, v in scores.items()), flush=True)
        if args.picture and len(rows) == 1:
            save_boxes_picture(model, args.data, args.picture)
            print(f"wrote {args.picture}")
    print(f"success (count_acc >= {args.success}): {sum(r['success'] for r in rows)}/{len(rows)} seeds")
    return rows
