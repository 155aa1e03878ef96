"""Batched Push & Switch environments behind PPO's protocol (``control.ppo``): real scenes and imagination.

Observations are sets of objects, the end effector in slot 0: the scene's ground-truth attributes
(``data.envs.push_switch.ATTRIBUTE_NAMES``, symbolic mode), each object's goal, and optionally theta. The policy
reads poses, velocities, switch angles, looks and the goals, never the masses and frictions. Success is the
scene's, and the training reward (``Shaping``) follows its dense reward, both computed from attributes by
``goal_errors`` so that imagination scores a predicted state exactly as the scene scores a real one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

import data  # noqa: F401  registers daft/PushSwitch-v0
from control.sprite_envs import RealScenes, SetObservation, Transition
from data.envs.push_switch import ATTRIBUTE_NAMES, CLASS_NAMES, STEPS_PER_OBJECT, PushSwitchEnv
from data.envs.push_switch_scene import BOX_SIZE, COLOUR_NAMES, SHAPE_NAMES, TABLE_HALF
from data.envs.push_switch_tasks import ANGLE_TOLERANCE, BOX_TOLERANCE, LEVER_Z, PUSH_Z

COL = {name: i for i, name in enumerate(ATTRIBUTE_NAMES)}
BOX, SWITCH = CLASS_NAMES.index("box"), CLASS_NAMES.index("switch")
KINEMATICS = [COL[a] for a in ("x", "y", "z", "vx", "vy", "vz", "angle", "vangle", "gap")]
Z_TO_TABLE = BOX_SIZE / TABLE_HALF  # box widths -> table units
Z_SCALE = torch.tensor([1.0, 1.0, Z_TO_TABLE])
REACH = 1.0  # weight of the reach term in the training reward (``score``)
APPROACH = 0.25  # table units from a box's or a switch's centre to where a push of it starts
SUCCESS_BONUS = 1.0
FEATURES = len(CLASS_NAMES) + len(KINEMATICS) + 3 + 3 + len(COLOUR_NAMES) + len(SHAPE_NAMES)


@dataclass(frozen=True)
class PushSwitchObservation(SetObservation):
    """A batch of Push & Switch scenes; ``goals`` (N, K, 3) are each object's (goal x, goal y, goal angle)."""

    goals: Tensor | None = None

    def take(self, index: Tensor) -> PushSwitchObservation:
        theta = None if self.theta is None else self.theta[index]
        return PushSwitchObservation(self.objects[index], self.classes[index], self.valid[index], theta,
                                     self.goals[index])

    def features(self) -> Tensor:
        """(N, K, F) policy input: class one-hot, kinematics, the offset to the effector, the offset to the goal
        (boxes: position, switches: angle), colour and shape one-hots."""
        objects, classes = self.objects, self.classes.clamp_min(0)
        is_box, is_switch = (self.classes == BOX)[..., None], (self.classes == SWITCH)[..., None]
        to_effector = objects[..., :3] - objects[:, :1, :3]
        to_goal = torch.cat([(self.goals[..., :2] - objects[..., :2]) * is_box,
                             (self.goals[..., 2:] - objects[..., COL["angle"]:COL["angle"] + 1]) * is_switch], -1)
        looks = [torch.nn.functional.one_hot(objects[..., COL[a]].long().clamp(0, n - 1), n) * (is_box | is_switch)
                 for a, n in (("colour", len(COLOUR_NAMES)), ("shape", len(SHAPE_NAMES)))]
        out = torch.cat([torch.nn.functional.one_hot(classes, len(CLASS_NAMES)), objects[..., KINEMATICS],
                         to_effector, to_goal, *looks], -1)
        return out.float() * self.valid[..., None]


def goal_errors(obs: PushSwitchObservation) -> Tensor:
    """(N, K) each box's and switch's distance from its goal in tolerances (0 for the effector and padding), as
    ``data.envs.push_switch_tasks.goal_errors`` computes it."""
    box = torch.linalg.vector_norm(obs.objects[..., :2] - obs.goals[..., :2], dim=-1) / BOX_TOLERANCE
    switch = (obs.objects[..., COL["angle"]] - obs.goals[..., 2]).abs() / ANGLE_TOLERANCE
    return torch.where(obs.classes == BOX, box, 0.0) + torch.where(obs.classes == SWITCH, switch, 0.0)


def score(obs: PushSwitchObservation, reach: float = REACH) -> tuple[Tensor, Tensor]:
    """``(potential (N,), success (N,) bool)``: the mean error of the boxes and switches (minus the scene's
    reward) plus ``reach`` times the effector's distance (table units) from where a push of the nearest box or switch
    not yet at its goal starts (``approach_points``), at the height it is pushed at; and whether every one is within
    its tolerance."""
    errors, counted = goal_errors(obs), (obs.classes == BOX) | (obs.classes == SWITCH)
    potential = (errors * counted).sum(-1) / counted.sum(-1).clamp_min(1)
    success = ((errors <= 1.0) | ~counted).all(-1)
    if reach > 0:
        height = torch.where(obs.classes == BOX, PUSH_Z, LEVER_Z) * Z_TO_TABLE  # (N, K) table units
        offset = torch.cat([approach_points(obs), height[..., None]], -1) - obs.objects[:, :1, :3] * Z_SCALE
        distance = torch.linalg.vector_norm(offset, dim=-1).masked_fill(~counted | (errors <= 1.0), torch.inf)
        nearest = distance.min(-1).values
        potential = potential + reach * torch.where(torch.isfinite(nearest), nearest, 0.0)
    return potential, success


def approach_points(obs: PushSwitchObservation) -> Tensor:
    """(N, K, 2) where a push starts, table units: behind a box as seen from its goal, beside a switch's lever on
    the side its head starts at (the scripted controller's approach, ``push_switch_tasks.scripted_action``)."""
    xy, goal = obs.objects[..., :2], obs.goals[..., :2]
    heading = (goal - xy) / torch.linalg.vector_norm(goal - xy, dim=-1, keepdim=True).clamp_min(1e-6)
    side = torch.where(obs.goals[..., 2] < 0, 1.0, -1.0)  # the head starts opposite its goal angle
    lever = torch.stack([side * APPROACH, torch.zeros_like(side)], -1)
    return xy + torch.where((obs.classes == BOX)[..., None], -APPROACH * heading, lever)


class Shaping:
    """The training reward of both environments: the decrease of ``score``'s potential during the step (the
    scene's reward and the reach term as potential-based shaping, so the best policy is unchanged) plus
    ``SUCCESS_BONUS`` on success. Without the reach term PPO meets the goal term only once it touches an object
    by chance; as differences the rewards stay near 0 whatever the distances, which keeps the critic's targets
    small."""

    def __init__(self, reach: float = REACH) -> None:
        self.reach = reach
        self.potential: Tensor | None = None

    def start(self, obs: PushSwitchObservation, where: Tensor | None = None) -> None:
        """Take the potential of freshly started scenes (``where`` (N,) bool; all when None)."""
        fresh = score(obs, self.reach)[0]
        self.potential = fresh if where is None or self.potential is None else torch.where(where, fresh, self.potential)

    def reward(self, obs: PushSwitchObservation) -> tuple[Tensor, Tensor]:
        """``(reward (N,), success (N,))`` of the states after a step (before any restart)."""
        potential, success = score(obs, self.reach)
        reward = self.potential - potential + SUCCESS_BONUS * success.float()
        self.potential = potential
        return reward, success


def pad_scenes(rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]], max_objects: int) -> PushSwitchObservation:
    """Scenes' ``(objects (m, A), classes (m,), goals (m, 3))`` -> one padded batch of ``max_objects`` slots."""
    n = len(rows)
    objects = np.zeros((n, max_objects, len(ATTRIBUTE_NAMES)), np.float32)
    goals = np.zeros((n, max_objects, 3), np.float32)
    classes = np.full((n, max_objects), -1, np.int64)
    for i, (obj, cls, goal) in enumerate(rows):
        objects[i, : len(obj)], classes[i, : len(cls)], goals[i, : len(goal)] = obj, cls, goal
    classes_t = torch.from_numpy(classes)
    return PushSwitchObservation(torch.from_numpy(objects), classes_t, classes_t >= 0, None, torch.from_numpy(goals))


def make_scenes(mix: Sequence[tuple[int, int]], count: int, split: str, **options) -> list[PushSwitchEnv]:
    """``count`` symbolic scenes, the (boxes, switches) of ``mix`` in turn."""
    return [gym.make("daft/PushSwitch-v0", num_push=mix[i % len(mix)][0], num_switch=mix[i % len(mix)][1],
                     split=split, images=False, **options).unwrapped for i in range(count)]


class RealPushSwitch(RealScenes):
    """``num_envs`` real scenes of the (boxes, switches) ``mix`` in turn, behind PPO's protocol (``RealScenes`` says
    how they are seeded, counted and adapted), rewarded by ``Shaping``."""

    def __init__(self, mix: Sequence[tuple[int, int]], split: str, num_envs: int, seed: int, adapter=None,
                 **options) -> None:
        super().__init__(make_scenes(mix, num_envs, split, **options), seed, adapter)
        self.shaping = Shaping()

    @staticmethod
    def _row(obs, info: dict) -> tuple:
        return info["objects"], info["classes"], info["goals"]

    def reset(self) -> PushSwitchObservation:
        for i in range(self.num_envs):
            self._reset_one(i)
        obs = self._observation()
        self.shaping.start(obs)
        return obs

    def step(self, actions: Tensor) -> Transition:
        done = np.zeros(self.num_envs, bool)
        for i, action in enumerate(actions.clamp(-1.0, 1.0).numpy()):
            obs, _, terminated, truncated, info = self.envs[i].step(action)
            done[i] = terminated or truncated
            self._rows[i] = self._row(obs, info)
        reward, success = self.shaping.reward(pad_scenes(self._rows, self.max_objects))
        for i in np.flatnonzero(done):
            self.episodes += 1
            self._reset_one(i)
        self.steps += self.num_envs
        obs, ended = self._observation(), torch.from_numpy(done)
        self.shaping.start(obs, ended)
        return Transition(obs, reward, ended, success)

    def _observation(self) -> PushSwitchObservation:
        obs = pad_scenes(self._rows, self.max_objects)
        return PushSwitchObservation(obs.objects, obs.classes, obs.valid, self.theta(), obs.goals)


def reset_pool(mix: Sequence[tuple[int, int]], split: str, count: int, seed: int, **options) -> PushSwitchObservation:
    """``count`` resets of the scenes of ``mix`` in turn (no step taken: they cost no real transitions)."""
    scenes = make_scenes(mix, len(mix), split, **options)
    rows = []
    for i in range(count):
        _, info = scenes[i % len(mix)].reset(seed=seed * 1_000_003 + i)
        rows.append((info["objects"], info["classes"], info["goals"]))
    return pad_scenes(rows, max(env.max_objects for env in scenes))


class ImaginedPushSwitch:
    """Push & Switch scenes imagined by a world model, closed loop: each step feeds the policy's action to
    ``DAFTWorldModel.step`` and scores the predicted state as the real scenes are scored (``Shaping``).

    Episodes start from ``starts`` (scene resets); the attributes the model does not predict (looks, the hidden
    mass and friction) keep their start values, and an episode lasts as long as the real one would
    (``STEPS_PER_OBJECT`` per box and switch) unless it succeeds. ``sample_theta`` draws every object's theta from
    the model's prior N(0, I) and shows it to the policy (as in ``control.sprite_envs.ImaginedSprites``).
    """

    def __init__(self, model, starts: PushSwitchObservation, num_envs: int, seed: int,
                 sample_theta: bool = False) -> None:
        names = model.spec.attribute_names
        if model.spec.action_kind != "continuous" or model.spec.action_size != 4 \
                or not {"x", "y", "angle"} <= set(names) or set(model.spec.class_names) != set(CLASS_NAMES):
            raise ValueError(f"imagination needs a Push & Switch world model (classes {list(CLASS_NAMES)}, attributes "
                             f"with x, y and angle, 4 continuous actions); this one has classes "
                             f"{list(model.spec.class_names)}, attributes {list(names)}, {model.spec.action_kind} "
                             f"actions of size {model.spec.action_size}")
        if sample_theta and not (model.has_interactions and model.core.latent_parameters):
            raise ValueError("a policy on theta needs a step-2.2 world model with latent parameters")
        self.model, self.starts, self.sample_theta = model, starts, sample_theta
        self.num_envs, self.shaping = num_envs, Shaping()
        self.columns = torch.tensor([COL[a] for a in names])
        self._rng = torch.Generator().manual_seed(seed)
        self.steps = 0

    def _draw(self) -> tuple[PushSwitchObservation, object]:
        index = torch.randint(len(self.starts.valid), (self.num_envs,), generator=self._rng)
        theta = None
        if self.sample_theta:
            shape = (self.num_envs, self.starts.valid.shape[1], self.model.core.theta_dim)
            theta = torch.randn(shape, generator=self._rng) * self.starts.valid[index, :, None]
        obs = self.starts.take(index)
        obs = PushSwitchObservation(obs.objects, obs.classes, obs.valid, theta, obs.goals)
        return obs, self.model.begin(obs.objects[..., self.columns], obs.classes, obs.valid, theta)

    def reset(self) -> PushSwitchObservation:
        self._obs, self._imagination = self._draw()
        self._age = torch.zeros(self.num_envs, dtype=torch.long)
        self.shaping.start(self._obs)
        return self._obs

    def step(self, actions: Tensor) -> Transition:
        self._imagination, predicted, _ = self.model.step(self._imagination, actions.clamp(-1.0, 1.0))
        objects = self._obs.objects.clone()
        objects[..., self.columns] = predicted
        objects = objects * self._obs.valid[..., None]
        obs = PushSwitchObservation(objects, self._obs.classes, self._obs.valid, self._obs.theta, self._obs.goals)
        reward, success = self.shaping.reward(obs)
        self._age += 1
        limit = STEPS_PER_OBJECT * ((obs.classes == BOX) | (obs.classes == SWITCH)).sum(-1)
        done = success | (self._age >= limit)
        self.steps += self.num_envs
        if done.any():
            fresh_obs, fresh = self._draw()
            self._imagination = self._imagination.restart(done, fresh)
            self._age = torch.where(done, 0, self._age)
            keep = done[:, None]
            theta = None if obs.theta is None else torch.where(keep[..., None], fresh_obs.theta, obs.theta)
            obs = PushSwitchObservation(torch.where(keep[..., None], fresh_obs.objects, objects),
                                        torch.where(keep, fresh_obs.classes, obs.classes),
                                        torch.where(keep, fresh_obs.valid, obs.valid), theta,
                                        torch.where(keep[..., None], fresh_obs.goals, obs.goals))
            self.shaping.start(obs, done)
        self._obs = obs
        return Transition(obs, reward, done, success)
