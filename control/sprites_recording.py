"""Rerun recording of sprite policy episodes (``daft-control sprites eval --rerun PATH``), on a ``step`` timeline.

Per episode: the scene's frame with its object masks; the arena (y up) with every object where the policy saw it,
in its colour and labelled with its shape, the agent and the task's target boxed; the action taken; the reward,
and the outcome at the end.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from control.set_policy import SetActorCritic
from control.sprite_envs import COLOUR, pad_scenes
from control.sprites import ThetaProbe
from data.datasets.rerun_view import SEGMENTATION_PALETTE
from data.envs.sprites import ACTION_NAMES
from data.envs.sprites_physics import SHAPE_NAMES
from data.envs.sprites_render import COLOUR_NAMES, PALETTE_RGB
from data.output import close_stream, file_stream

RECORDED_IMAGE = 64  # pixels: the recorded frames, whatever the policy sees


def record_episodes(path: str | os.PathLike, policy: SetActorCritic, task: str, split: str, episodes: int, seed: int,
                    adapter: ThetaProbe | None = None, greedy: bool = False, **options) -> list[bool]:
    """Play ``episodes`` real episodes into ``path``; returns their successes."""
    bases = [f"{task}/{split}/episode{i}" for i in range(episodes)]
    rec = file_stream("daft-rl-sprites", path, default_blueprint=_blueprint(bases))
    env = gym.make("daft/Sprites-v0", task=task, split=split, image_size=RECORDED_IMAGE, **options).unwrapped
    seeds = np.random.default_rng(seed)
    outcomes = []
    try:
        for base in bases:
            episode_seed = int(seeds.integers(2**31))
            theta = None if adapter is None else adapter(env, episode_seed)[0][None]
            frame, info = env.reset(seed=episode_seed)
            rec.log(f"{base}/frame", rr.AnnotationContext([(0, "background", (0, 0, 0, 0))] + [
                (k + 1, f"object {k}", tuple(int(c) for c in SEGMENTATION_PALETTE[k % len(SEGMENTATION_PALETTE)]))
                for k in range(len(info["objects"]))]), static=True)
            step, done, success = 0, False, False
            while not done:
                rec.set_time("step", sequence=step)
                _log_scene(rec, base, frame, info)
                obs = pad_scenes([(info["objects"], info["classes"])], len(info["objects"]))
                action = int(policy.choose(obs.features(), obs.valid, theta, greedy)[0])
                rec.log(f"{base}/policy/action", rr.TextLog(ACTION_NAMES[action]))
                frame, reward, terminated, truncated, info = env.step(action)
                step, done, success = step + 1, terminated or truncated, info["is_success"]
                rec.set_time("step", sequence=step)
                rec.log(f"{base}/reward", rr.Scalars(float(reward)))
            _log_scene(rec, base, frame, info)
            rec.log(f"{base}/policy/action", rr.TextLog("success" if success else "failure or step limit"))
            outcomes.append(bool(success))
    finally:
        close_stream(rec)
    return outcomes


def _log_scene(rec: rr.RecordingStream, base: str, frame: np.ndarray, info: dict) -> None:
    rec.log(f"{base}/frame/image", rr.Image(frame))
    rec.log(f"{base}/frame/masks", rr.SegmentationImage(info["masks"], opacity=0.35, draw_order=1.0))
    xy = info["objects"][:, :2] * np.array([1.0, -1.0])  # the 2D view's y axis points down
    colours = [PALETTE_RGB[COLOUR_NAMES[int(c)]] for c in info["objects"][:, COLOUR]]
    rec.log(f"{base}/arena/objects", rr.Points2D(xy, radii=0.05, colors=colours, labels=[
        f"{k} {SHAPE_NAMES[c]}" for k, c in enumerate(info["classes"])]))
    ringed = [0] + ([info["target"]] if info["target"] >= 0 else [])
    rec.log(f"{base}/arena/agent_and_target", rr.Boxes2D(centers=xy[ringed], sizes=np.full((len(ringed), 2), 0.17),
                                                          radii=rr.Radius.ui_points(2.0),
                                                          colors=[(60, 60, 60), (255, 215, 0)][: len(ringed)],
                                                          labels=["agent", "target"][: len(ringed)]))


def _blueprint(bases: list[str]) -> rrb.Blueprint:
    tabs = []
    for base in bases:
        arena = rrb.Spatial2DView(origin=f"{base}/arena", name="arena: objects, agent, target",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[0.0, 1.0], y_range=[-1.0, 0.0]))
        side = rrb.Vertical(rrb.TextLogView(origin=f"{base}/policy", name="actions"),
                            rrb.TimeSeriesView(origin=f"{base}/reward", name="reward"))
        tabs.append(rrb.Horizontal(rrb.Spatial2DView(origin=f"{base}/frame", name="frame + masks"), arena, side,
                                   name=base))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)
