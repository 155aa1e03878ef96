"""Write docs/{sprites,stacking}_scene.png: a titled figure of a scene's first frame (with its goal image, for
stacking) and its ground-truth masks, in the segmentation colours of ``daft-data show``.

To run: python docs/make_scene_figure.py --scene stacking [--objects 6] [--seed 2] [--scale 4]
        python docs/make_scene_figure.py --scene sprites --objects 5 --seed 1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np

import data  # noqa: F401  (registers the ids)
from data.datasets.rerun_view import SEGMENTATION_PALETTE

SCENES = {"sprites": ("daft/Sprites-v0", "num_objects"), "stacking": ("daft/Stacking-v0", "num_blocks")}
LABEL_HEIGHT = 28  # px, caption strip above each panel
TITLE_HEIGHT = 36  # px, title strip above the figure


def mask_colours(masks: np.ndarray) -> np.ndarray:
    """Masks (H, W) uint8 (``k + 1`` is object k) as an RGB image (H, W, 3): black background, object k in palette colour k."""
    palette = np.concatenate([np.zeros((1, 3), np.uint8), SEGMENTATION_PALETTE[np.arange(255) % len(SEGMENTATION_PALETTE)]])
    return palette[masks]


def strip(text: str, width: int, height: int, size: float) -> np.ndarray:
    """A white strip (height, width, 3) with ``text`` in black, smaller than ``size`` where it would not fit."""
    out = np.full((height, width, 3), 255, np.uint8)
    size = min(size, size * (width - 12) / cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, size, 1)[0][0])
    cv2.putText(out, text, (6, height - 10), cv2.FONT_HERSHEY_SIMPLEX, size, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def panel(image: np.ndarray, caption: str, scale: int) -> np.ndarray:
    """``image`` (H, W, 3) RGB upscaled by ``scale`` (nearest neighbour, pixels stay visible) under a caption."""
    big = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    return np.concatenate([strip(caption, big.shape[1], LABEL_HEIGHT, 0.55), big], axis=0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=sorted(SCENES), default="stacking")
    parser.add_argument("--objects", type=int, default=6, help="blocks, or sprites besides the agent")
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--scale", type=int, default=4)
    args = parser.parse_args(argv)
    env_id, count_option = SCENES[args.scene]
    env = gym.make(env_id, **{count_option: args.objects}).unwrapped
    obs, info = env.reset(seed=args.seed)
    image = obs["image"] if isinstance(obs, dict) else obs
    num_objects = len(info["classes"])
    panels = [panel(image, f"scene ({image.shape[0]}x{image.shape[1]}, {num_objects} objects)", args.scale)]
    if isinstance(obs, dict):
        panels.append(panel(obs["goal_image"], "goal image", args.scale))
    panels.append(panel(mask_colours(info["masks"]), "ground-truth masks", args.scale))
    env.close()
    out = Path(__file__).with_name(f"{args.scene}_scene.png")
    figure = np.concatenate(panels, axis=1)
    title = f"{args.scene.capitalize()}: first frame" + (", goal" if len(panels) == 3 else "") + f" and masks ({env_id}, seed {args.seed})"
    figure = np.concatenate([strip(title, figure.shape[1], TITLE_HEIGHT, 0.7), figure], axis=0)
    cv2.imwrite(str(out), cv2.cvtColor(figure, cv2.COLOR_RGB2BGR))
    print(f"wrote {out} ({figure.shape[1]}x{figure.shape[0]})")


if __name__ == "__main__":
    main()
