"""Environment speed: steps per second with rendering, and dataset-generation throughput.

    daft-bench speed env [--scene {sprites,stacking,push_switch,all}] [--steps 20000]

For the sprite scenes it prints the stepping rate at 64x64 with 4 and 8 sprites besides the agent (through
``gym.make``, wrappers included, and on the unwrapped env), the rate of collecting ground-truth frames into
arrays the way a dataset writer does, the throughput of ``data.datasets.generate_dataset`` when that exists,
and, where a Python with Spriteworld 1.0.2 (plus ``numpy<2`` and ``pillow<10``) is available
(``--spriteworld-python``, ``SPRITEWORLD_PYTHON`` or ``/tmp/sw-venv/bin/python``), Spriteworld's own rate with its
PIL renderer and HSV colour map at the same image size and object count, measured in the same run, with the
ratio. For the stacking scene it runs ``daft-bench speed stacking``'s measurement; for Push & Switch, the stepping
rate with and without rendering.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import data  # noqa: F401  (registers the ids)

IMAGE_SIZE = 64  # pixels
SPRITE_COUNTS = (4, 8)  # sprites besides the agent
SPRITEWORLD_ANTI_ALIASING = 5  # Spriteworld's own embodied example renders at 5x and downsamples (1: aliased)
DEFAULT_SPRITEWORLD_PYTHON = "/tmp/sw-venv/bin/python"

# Spriteworld's embodied setup (agent = last sprite) with 4 sprites plus the agent, timed in its interpreter.
SPRITEWORLD_SCRIPT = """
import json, sys, time
import numpy as np
from spriteworld import action_spaces, environment, renderers, sprite, tasks

steps, num_sprites, size, anti_aliasing = (int(a) for a in sys.argv[1:5])
rng = np.random.default_rng(0)

def init_sprites():
    shapes = ["circle", "square", "triangle"]
    out = [sprite.Sprite(x=rng.uniform(0.1, 0.9), y=rng.uniform(0.1, 0.9), shape=shapes[int(rng.integers(3))],
                         scale=0.15, c0=rng.uniform(), c1=1.0, c2=1.0) for _ in range(num_sprites)]
    return out + [sprite.Sprite(x=0.5, y=0.5, shape="circle", scale=0.15, c0=0.0, c1=1.0, c2=1.0)]

renderer = renderers.PILRenderer(image_size=(size, size), anti_aliasing=anti_aliasing,
                                 color_to_rgb=renderers.color_maps.hsv_to_rgb)
env = environment.Environment(task=tasks.NoReward(), action_space=action_spaces.Embodied(step_size=0.05),
                              renderers={"image": renderer}, init_sprites=init_sprites, max_episode_length=100)
env.reset()
actions = [[0, int(a)] for a in rng.integers(4, size=steps)]
start = time.perf_counter()
for action in actions:
    env.step(action)  # restarts the episode by itself after the step limit
print(json.dumps({"steps_per_second": steps / (time.perf_counter() - start)}))
"""


def sprites_step_rate(num_sprites: int, steps: int, unwrapped: bool) -> float:
    """Env steps per second (resets included) at 64x64 with random actions, task ``free`` (100-step episodes)."""
    env = gym.make("daft/Sprites-v0", task="free", num_objects=num_sprites, image_size=IMAGE_SIZE)
    target = env.unwrapped if unwrapped else env
    rng = np.random.default_rng(0)
    actions = rng.integers(4, size=steps)
    target.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = target.step(int(action))
        if terminated or truncated:
            target.reset()
    return steps / (time.perf_counter() - start)


def sprites_collection_rate(num_sprites: int, steps: int) -> float:
    """Frames per second collected with the exploration policy into preallocated ground-truth arrays."""
    env = gym.make("daft/Sprites-v0", task="free", num_objects=num_sprites, image_size=IMAGE_SIZE).unwrapped
    k, a = env.max_objects, len(env.attribute_names)
    images = np.zeros((steps, IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)  # (N, H, W, 3)
    masks = np.zeros((steps, IMAGE_SIZE, IMAGE_SIZE), np.uint8)  # (N, H, W)
    objects = np.zeros((steps, k, a), np.float32)  # (N, K, A)
    contacts = np.zeros((steps, k, k), np.bool_)  # (N, K, K)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    obs, info = env.reset(seed=0)
    for t in range(steps):
        m = len(info["classes"])
        images[t], masks[t], objects[t, :m] = obs, info["masks"], info["objects"]
        obs, _, terminated, truncated, info = env.step(env.exploration_action(rng))
        contacts[t, :m, :m] = info["contacts"]
        if terminated or truncated:
            obs, info = env.reset()
    return steps / (time.perf_counter() - start)


def generate_dataset_rate(steps: int) -> float:
    """Env steps per second of ``data.datasets.generate_dataset`` writing an HDF5 file (one worker)."""
    import data.datasets as datasets

    episode_steps = 100
    episodes = max(1, steps // episode_steps)
    options = {"task": "free", "num_objects": SPRITE_COUNTS[0], "image_size": IMAGE_SIZE}
    settings = datasets.GenerationSettings("daft/Sprites-v0", options, episodes=episodes, steps=episode_steps, seed=0)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        datasets.generate_dataset(settings, Path(folder) / "sprites.h5", progress=False)
        return episodes * episode_steps / (time.perf_counter() - start)


def spriteworld_rate(python: str, steps: int, anti_aliasing: int) -> float | None:
    """Spriteworld's steps per second in its own interpreter, None (with a note) if it cannot run."""
    if not Path(python).exists():
        print(f"  spriteworld: skipped, no interpreter at {python} (install spriteworld, 'numpy<2' and 'pillow<10' there)")
        return None
    args = [str(steps), str(SPRITE_COUNTS[0]), str(IMAGE_SIZE), str(anti_aliasing)]
    run = subprocess.run([python, "-c", SPRITEWORLD_SCRIPT, *args], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        print(f"  spriteworld: failed to run: {run.stderr.strip().splitlines()[-1:]}")
        return None
    return float(json.loads(run.stdout.strip().splitlines()[-1])["steps_per_second"])


def measure_sprites(args: argparse.Namespace) -> list[dict]:
    """Every sprite-scene figure; Spriteworld first so both stepping rates come from this one run."""
    print(f"daft/Sprites-v0 at {IMAGE_SIZE}x{IMAGE_SIZE}, random actions, {args.steps} steps each")
    reference = spriteworld_rate(args.spriteworld_python, args.steps, args.spriteworld_anti_aliasing)
    rows = []
    for n in SPRITE_COUNTS:
        wrapped = sprites_step_rate(n, args.steps, unwrapped=False)
        raw = sprites_step_rate(n, args.steps, unwrapped=True)
        row = {"scene": "sprites", "objects": n + 1, "what": "env steps/s (gym.make)", "rate": wrapped,
               "unwrapped": raw}
        if n == SPRITE_COUNTS[0] and reference is not None:
            row |= {"spriteworld": reference, "ratio": wrapped / reference}
        rows.append(row)
        print(f"  {n} sprites + agent: {wrapped:8.0f} steps/s via gym.make, {raw:8.0f} steps/s unwrapped", flush=True)
    for n in SPRITE_COUNTS:
        rows.append({"scene": "sprites", "objects": n + 1, "what": "frames/s collected into arrays",
                     "rate": sprites_collection_rate(n, args.steps)})
    rows.append({"scene": "sprites", "objects": SPRITE_COUNTS[0] + 1, "what": "env steps/s of generate_dataset (1 worker)",
                 "rate": generate_dataset_rate(args.steps)})
    return rows


def measure_stacking(args: argparse.Namespace) -> list[dict]:
    """The stacking scene's figures, from ``benchmarks.stacking_speed`` (imported here: it loads MuJoCo)."""
    from benchmarks.stacking_speed import bench_stacking

    return bench_stacking()


def push_switch_step_rate(num_push: int, num_switch: int, steps: int, images: bool) -> float:
    """Env steps per second (resets included) of the Push & Switch scene under its exploration policy."""
    env = gym.make("daft/PushSwitch-v0", num_push=num_push, num_switch=num_switch, images=images,
                   image_size=IMAGE_SIZE).unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.exploration_action(rng))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def measure_push_switch(args: argparse.Namespace) -> list[dict]:
    """Push & Switch stepping rates, symbolic (no rendering) and with 64x64 images and masks, 25 physics steps each."""
    steps = max(1, args.steps // 10)  # a MuJoCo step is ~10x a sprite step
    print(f"daft/PushSwitch-v0, exploration policy, {steps} steps each")
    rows = []
    for num_push, num_switch in ((1, 1), (3, 3)):
        symbolic = push_switch_step_rate(num_push, num_switch, steps, images=False)
        rendered = push_switch_step_rate(num_push, num_switch, steps, images=True)
        rows.append({"scene": "push_switch", "objects": 1 + num_push + num_switch, "what": "env steps/s symbolic",
                     "rate": symbolic, "with_images": rendered})
        print(f"  {num_push} boxes + {num_switch} switches: {symbolic:6.0f} steps/s symbolic, {rendered:6.0f} with "
              f"{IMAGE_SIZE}x{IMAGE_SIZE} images and masks", flush=True)
    return rows


#: Scene name -> measurement.
SCENES: dict[str, Callable[[argparse.Namespace], list[dict]]] = {
    "sprites": measure_sprites, "stacking": measure_stacking, "push_switch": measure_push_switch}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", choices=[*SCENES, "all"], default="all")
    parser.add_argument("--steps", type=int, default=20000, help="env steps per measurement")
    parser.add_argument(
        "--spriteworld-python",
        default=os.environ.get("SPRITEWORLD_PYTHON", DEFAULT_SPRITEWORLD_PYTHON),
        help="a Python with spriteworld 1.0.2 and numpy<2 installed",
    )
    parser.add_argument("--spriteworld-anti-aliasing", type=int, default=SPRITEWORLD_ANTI_ALIASING)


def run(args: argparse.Namespace) -> list[dict]:
    return [row for name, measure in SCENES.items() if args.scene in (name, "all") for row in measure(args)]
