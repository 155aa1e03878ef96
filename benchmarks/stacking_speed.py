"""Speed of the stacking scene: transitions and rendered frames per second, and where a step's time goes.

For each block count it runs the exploration policy, timing physics (pick-and-place plus settling) and rendering
(image plus segmentation masks) separately, then renders the same state with the scene's lean renderer and with a
``mujoco.Renderer`` built with MuJoCo's default settings (4x multisampling, shadows, 640x480 buffer) as baseline.

    daft-bench speed stacking [--blocks 2 4 8] [--steps 40] [--frames 200]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

import data  # noqa: F401  (registers the ids)
from data.envs.stacking_scene import build_model

# isort: split
import mujoco  # after the scene module, which sets the headless MUJOCO_GL default

BASELINE_FRAMES = 40  # frames drawn by the default renderer (it is slow)


def _frames_per_second(draw: Callable[[], object], frames: int) -> float:
    draw()  # the first frame pays for context set-up
    start = time.perf_counter()
    for _ in range(frames):
        draw()
    return frames / (time.perf_counter() - start)


def _default_renderer_fps(env, frames: int) -> float:
    """Frames/s of ``mujoco.Renderer`` with default settings on a copy of ``env``'s current scene."""
    model = build_model(env.num_blocks, env.height, env.width, lean=False)
    for field in ("geom_contype", "geom_conaffinity", "geom_group", "geom_rgba"):  # this episode's shapes and colours
        getattr(model, field)[:] = getattr(env.model, field)
    scene_data = mujoco.MjData(model)
    scene_data.qpos[:] = env.data.qpos
    mujoco.mj_forward(model, scene_data)
    with mujoco.Renderer(model, env.height, env.width) as renderer:
        def draw():
            renderer.update_scene(scene_data, camera=env.ids.camera)
            return renderer.render()
        return _frames_per_second(draw, frames)


def _lean_rgb_fps(env, frames: int) -> float:
    renderer = env.renderer  # the lean renderer the scene uses for every step

    def draw():
        renderer.update_scene(env.data, camera=env.ids.camera)
        return renderer.render()
    return _frames_per_second(draw, frames)


def bench_stacking(num_blocks: Sequence[int] = (2, 4, 8), steps: int = 40, frames: int = 200, seed: int = 0) -> list[dict]:
    """Transitions/s, frames/s (lean vs default renderer), the physics/render split and reset time, a row per count."""
    print(f"daft/Stacking-v0 at 64x64, exploration policy, {steps} steps per block count (seed {seed})")
    header = (f"{'blocks':>6} {'trans/s':>8} {'physics ms':>10} {'render ms':>9} {'phys steps':>10} {'settled':>7} "
              f"{'lean fps':>8} {'views/s':>8} {'default fps':>11} {'speed-up':>8} {'reset ms':>8}")
    print(header)
    rows = []
    for n in num_blocks:
        env = gym.make("daft/Stacking-v0", num_blocks=n, max_steps=10 * steps).unwrapped
        rng = np.random.default_rng(seed)
        start = time.perf_counter()
        resets = 10
        for s in range(resets):
            env.reset(seed=seed + s)
        reset_ms = (time.perf_counter() - start) / resets * 1e3

        render_time = 0.0
        render_views = env.render_views

        def timed_views(render_views=render_views):
            nonlocal render_time
            t = time.perf_counter()
            out = render_views()
            render_time += time.perf_counter() - t
            return out
        env.render_views = timed_views  # every step renders exactly once through it
        physics_steps, settled = 0, 0
        start = time.perf_counter()
        for _ in range(steps):
            *_, info = env.step(env.exploration_action(rng))
            physics_steps += info["physics_steps"]
            settled += info["settled"]
        total = time.perf_counter() - start
        env.render_views = render_views

        lean = _lean_rgb_fps(env, frames)
        views = _frames_per_second(env.render_views, frames)
        default = _default_renderer_fps(env, BASELINE_FRAMES)
        print(f"{n:>6} {steps / total:>8.1f} {(total - render_time) / steps * 1e3:>10.2f} "
              f"{render_time / steps * 1e3:>9.2f} {physics_steps / steps:>10.0f} {settled / steps:>7.0%} "
              f"{lean:>8.0f} {views:>8.0f} {default:>11.1f} {lean / default:>7.0f}x {reset_ms:>8.1f}")
        rows.append({"scene": "stacking", "blocks": n, "transitions_per_s": steps / total,
                     "physics_ms": (total - render_time) / steps * 1e3, "render_ms": render_time / steps * 1e3,
                     "lean_fps": lean, "views_per_s": views, "default_fps": default, "speed_up": lean / default,
                     "reset_ms": reset_ms})
        env.close()
    print("trans/s: env.step with the exploration policy; physics/render ms: per step; phys steps: MuJoCo steps per "
          "transition (timestep 4 ms); settled: share of steps at rest before the cap; lean fps: RGB frames of the "
          "scene's renderer; views/s: RGB + segmentation masks; default fps: mujoco.Renderer with default settings.")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--blocks", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> list[dict]:
    return bench_stacking(args.blocks, args.steps, args.frames, args.seed)
