"""Imagined against real transitions per second, as PPO collects them for the sprite tasks.

    daft-bench control imagination --model WM.ckpt [--envs 256 1024] [--steps 64]

The real rate is ``RealSprites`` (the scenes stepped in turn, ground truth read from ``info``); the imagined one
is ``ImaginedSprites`` on the checkpoint (``DAFTWorldModel.step`` plus the task rule), both with uniformly random
actions and without the policy, at each batch size. The ratio is per transition, measured in one run.
"""

from __future__ import annotations

import argparse
import time

import torch

from control.sprite_envs import NUM_ACTIONS, ImaginedSprites, RealSprites, reset_pool
from control.sprite_tasks import GOAL_TASKS, SpriteTask
from control.sprites import load_world_model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True, help="a sprite world-model checkpoint")
    parser.add_argument("--task", choices=GOAL_TASKS, default="object_goal")
    parser.add_argument("--envs", type=int, nargs="+", default=[256, 1024], help="batch sizes")
    parser.add_argument("--steps", type=int, default=64, help="steps per measurement")


def _rate(env, steps: int) -> float:
    env.reset()
    actions = torch.randint(NUM_ACTIONS, (steps, env.num_envs), generator=torch.Generator().manual_seed(0))
    env.step(actions[0])  # warm-up
    start = time.perf_counter()
    for t in range(1, steps):
        env.step(actions[t])
    return (steps - 1) * env.num_envs / (time.perf_counter() - start)


def run(args: argparse.Namespace) -> list[dict]:
    model = load_world_model(args.model)
    pool = reset_pool(args.task, "train", 1024, seed=0)
    rows = []
    for n in args.envs:
        real = _rate(RealSprites(args.task, "train", n, seed=0), max(4, args.steps // 4))
        imagined = _rate(ImaginedSprites(model, pool, SpriteTask(args.task), n, seed=0), args.steps)
        rows.append({"task": args.task, "envs": n, "model": type(model.core).__name__,
                     "real_steps_per_s": round(real), "imagined_steps_per_s": round(imagined),
                     "ratio": round(imagined / real, 2)})
    return rows
