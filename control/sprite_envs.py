"""Batched sprite environments behind one torch protocol: a vector of real scenes, and imagination in a world model.

``reset() -> SetObservation`` and ``step(actions (N,) int64) -> Transition``, auto-resetting every scene that
ends, as Gymnasium's vector environments do; PPO (``control.ppo``) sees no difference between the two.
Observations are the scene's ground-truth attributes (``data.envs.sprites.ATTRIBUTE_NAMES``) of up to ``K``
objects, the agent in slot 0, padded; the policy reads positions, velocities, colours and shapes, never the
masses and frictions.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

import data  # noqa: F401  registers daft/Sprites-v0
from control.sprite_tasks import SpriteTask
from data.envs.sprites import ACTION_NAMES, ATTRIBUTE_NAMES, SpritesEnv
from data.envs.sprites_physics import SHAPE_NAMES
from data.envs.sprites_render import COLOUR_NAMES

COLOUR = ATTRIBUTE_NAMES.index("colour")
NUM_ACTIONS = len(ACTION_NAMES)
SYMBOLIC_IMAGE = 16  # pixels: the smallest frame the scene draws sprites in; symbolic mode never looks at it


@dataclass(frozen=True)
class SetObservation:
    """A batch of scenes as sets of objects."""

    objects: Tensor  # (N, K, A) attributes in ATTRIBUTE_NAMES order, zero where not valid
    classes: Tensor  # (N, K) int64 shape index, -1 where not valid
    valid: Tensor  # (N, K) bool; slot 0 is the agent
    theta: Tensor | None = None  # (N, K, D) each object's latent parameters, for a policy that reads them

    def take(self, index: Tensor) -> SetObservation:
        """The scenes at ``index`` (an index or bool mask over N)."""
        theta = None if self.theta is None else self.theta[index]
        return SetObservation(self.objects[index], self.classes[index], self.valid[index], theta)

    def features(self) -> Tensor:
        """(N, K, F) policy input: x, y, vx, vy, the offset to the agent, colour and shape one-hots."""
        dynamic = self.objects[..., :4]
        offset = self.objects[..., :2] - self.objects[:, :1, :2]
        colour = torch.nn.functional.one_hot(self.objects[..., COLOUR].long().clamp(0, len(COLOUR_NAMES) - 1),
                                             len(COLOUR_NAMES))
        shape = torch.nn.functional.one_hot(self.classes.clamp_min(0), len(SHAPE_NAMES))
        out = torch.cat([dynamic, offset, colour.float(), shape.float()], -1)
        return out * self.valid[..., None]


FEATURES = 6 + len(COLOUR_NAMES) + len(SHAPE_NAMES)


@dataclass(frozen=True)
class Transition:
    observation: SetObservation  # after the step; for an ended scene, the first of its next episode
    reward: Tensor  # (N,)
    done: Tensor  # (N,) bool: the episode ended (success, failure or the step limit)
    success: Tensor  # (N,) bool


class BatchEnv(Protocol):
    num_envs: int

    def reset(self) -> SetObservation: ...

    def step(self, actions: Tensor) -> Transition: ...


class RealScenes(ABC):
    """What the vectors of real scenes share: ``envs`` stepped in turn, episode ``i`` of a scene reset with a seed
    drawn from ``seed`` (so a run replays), ``steps`` and ``episodes`` counted, and the optional ``adapter(env,
    seed) -> (theta (m, D), transitions taken)`` run before each episode with the scene and its reset seed, to find
    the latent parameters the policy reads (step 4); its transitions count in ``steps``. Subclasses say what of a
    scene's observation and ``info`` makes an observation row (``_row``)."""

    def __init__(self, envs: list, seed: int, adapter=None) -> None:
        self.envs, self.num_envs = envs, len(envs)
        self.max_objects = max(env.max_objects for env in envs)
        self._seeds = np.random.default_rng(seed)
        self.steps = self.episodes = 0
        self._rows: list = [None] * self.num_envs
        self.adapter, self._theta = adapter, [None] * self.num_envs

    @staticmethod
    @abstractmethod
    def _row(obs, info: dict) -> tuple:
        """The observation row of one scene from its observation and ``info``."""

    def _reset_one(self, i: int) -> None:
        seed = int(self._seeds.integers(2**31))
        if self.adapter is not None:
            self._theta[i], probe_steps = self.adapter(self.envs[i], seed)
            self.steps += probe_steps
        obs, info = self.envs[i].reset(seed=seed)
        self._rows[i] = self._row(obs, info)

    def theta(self) -> Tensor | None:
        """(N, K, D) the adapter's theta of every scene's episode, padded; None without an adapter."""
        if self.adapter is None:
            return None
        theta = torch.zeros(self.num_envs, self.max_objects, self._theta[0].shape[-1])
        for i, t in enumerate(self._theta):
            theta[i, : len(t)] = t
        return theta


class RealSprites(RealScenes):
    """``num_envs`` ``daft/Sprites-v0`` scenes of ``task`` and ``split`` (``options`` pass on: masses, frictions,
    ...), behind PPO's protocol (``RealScenes`` says how they are seeded, counted and adapted)."""

    def __init__(self, task: str, split: str, num_envs: int, seed: int, adapter=None, **options) -> None:
        options = {"image_size": SYMBOLIC_IMAGE, **options}
        super().__init__([gym.make("daft/Sprites-v0", task=task, split=split, **options).unwrapped
                          for _ in range(num_envs)], seed, adapter)

    @staticmethod
    def _row(obs, info: dict) -> tuple:
        return info["objects"], info["classes"]

    def reset(self) -> SetObservation:
        for i in range(self.num_envs):
            self._reset_one(i)
        return self._observation()

    def step(self, actions: Tensor) -> Transition:
        rewards, done, success = np.zeros(self.num_envs, np.float32), np.zeros(self.num_envs, bool), np.zeros(self.num_envs, bool)
        for i, action in enumerate(actions.tolist()):
            obs, reward, terminated, truncated, info = self.envs[i].step(int(action))
            rewards[i], done[i], success[i] = reward, terminated or truncated, info["is_success"]
            self._rows[i] = self._row(obs, info)
            if done[i]:
                self.episodes += 1
                self._reset_one(i)
        self.steps += self.num_envs
        return Transition(self._observation(), torch.from_numpy(rewards), torch.from_numpy(done), torch.from_numpy(success))

    def _observation(self) -> SetObservation:
        obs = pad_scenes(self._rows, self.max_objects)
        return SetObservation(obs.objects, obs.classes, obs.valid, self.theta())


def pad_scenes(rows: list[tuple[np.ndarray, np.ndarray]], max_objects: int) -> SetObservation:
    """Scenes' ``(objects (m, A), classes (m,))`` -> one padded batch of ``max_objects`` slots."""
    n = len(rows)
    objects = np.zeros((n, max_objects, len(ATTRIBUTE_NAMES)), np.float32)
    classes = np.full((n, max_objects), -1, np.int64)
    for i, (obj, cls) in enumerate(rows):
        objects[i, : len(obj)], classes[i, : len(cls)] = obj, cls
    classes_t = torch.from_numpy(classes)
    return SetObservation(torch.from_numpy(objects), classes_t, classes_t >= 0)


class ImaginedSprites:
    """Sprite scenes imagined by a world model, closed loop: each step feeds the policy's action to
    ``DAFTWorldModel.step`` and scores the predicted state with the task's rule (``SpriteTask``).

    Episodes start from ``starts``, real scenes (resets of the task's scene); the attributes the model does not
    predict (colour, scale, the hidden mass and friction) keep their start values. A scene that ends restarts
    from another start. ``steps`` counts imagined transitions.

    Args:
        model: a ``daft-worldmodel`` checkpoint on the scene's attributes (it must predict x and y).
        starts: the pool of start scenes.
        max_steps: the real scene's step limit, so an imagined episode is cut where a real one would be.
        outcome: ``outcome(observation, target) -> (success, failure)`` judging each predicted state; default the
            task's rule (``SpriteTask.outcome``), else e.g. a learned ``control.sprite_rewards.OutcomeHead``.
        dense: add the scene's dense reward (``reward="dense"``): the decrease of ``SpriteTask.progress`` in
            the step, on the predicted positions.
        sample_theta: give every object of every start latent parameters drawn from the model's prior N(0, I),
            also in the observation: a policy that reads theta then meets the dynamics theta stands for, and can
            act on the theta that ``DAFTWorldModel.infer`` finds in a new scene (step 4). Default: the prior mean.
    """

    def __init__(self, model, starts: SetObservation, rule: SpriteTask, num_envs: int, seed: int,
                 max_steps: int = 100, sample_theta: bool = False, outcome=None, dense: bool = False) -> None:
        names = model.spec.attribute_names
        missing = [a for a in ("x", "y") if a not in names]
        if missing or model.spec.attribute_dim != 1 or model.spec.action_kind != "discrete" \
                or model.spec.action_size != NUM_ACTIONS:
            raise ValueError(f"imagination needs a world model of the sprite scene's attributes (with x and y) and its "
                             f"{NUM_ACTIONS} discrete actions; this one has attributes {list(names)}, "
                             f"{model.spec.action_kind} actions of size {model.spec.action_size}")
        unknown = [a for a in names if a not in ATTRIBUTE_NAMES]
        if unknown or set(model.spec.class_names) != set(SHAPE_NAMES):
            raise ValueError(f"not a sprite world model: attributes {list(names)}, classes "
                             f"{list(model.spec.class_names)} (sprites: {list(ATTRIBUTE_NAMES)}, {list(SHAPE_NAMES)})")
        slots = getattr(model.core, "max_objects", None)  # the MLP baseline's fixed object slots
        if slots is not None and slots < starts.valid.shape[1]:
            raise ValueError(f"this world model takes at most {slots} objects (an MLP baseline's fixed slots); the "
                             f"task's scenes have up to {starts.valid.shape[1]}")
        if sample_theta and not (model.has_interactions and model.core.latent_parameters):
            raise ValueError("a policy on theta needs a step-2.2 world model with latent parameters")
        self.model, self.starts, self.rule, self.sample_theta = model, starts, rule, sample_theta
        self.dense = dense
        self.outcome = outcome or (lambda obs, target: rule.outcome(obs.objects[..., :4], obs.classes, obs.valid, target))
        self.num_envs, self.max_steps = num_envs, max_steps
        self.columns = torch.tensor([ATTRIBUTE_NAMES.index(a) for a in names])
        self.velocities = all(a in names for a in ("vx", "vy"))
        self._rng = torch.Generator().manual_seed(seed)
        self.steps = 0

    def _draw(self) -> tuple[SetObservation, Tensor, object]:
        index = torch.randint(len(self.starts.valid), (self.num_envs,), generator=self._rng)
        theta = None
        if self.sample_theta:
            shape = (self.num_envs, self.starts.valid.shape[1], self.model.core.theta_dim)
            theta = torch.randn(shape, generator=self._rng) * self.starts.valid[index, :, None]
        obs = SetObservation(self.starts.objects[index], self.starts.classes[index], self.starts.valid[index], theta)
        target = self.rule.target(obs.objects[..., COLOUR].long(), obs.classes, obs.valid)
        return obs, target, self.model.begin(obs.objects[..., self.columns], obs.classes, obs.valid, theta)

    def reset(self) -> SetObservation:
        self._obs, self._target, self._imagination = self._draw()
        self._distance = self.rule.progress(self._obs.objects[..., :2], self._target)
        self._age = torch.zeros(self.num_envs, dtype=torch.long)
        return self._obs

    def step(self, actions: Tensor) -> Transition:
        self._imagination, predicted, _ = self.model.step(self._imagination, actions)
        objects = self._obs.objects.clone()
        objects[..., self.columns] = predicted
        if not self.velocities:  # the rule reads the velocity: the step's displacement, as the scene's is
            objects[..., 2:4] = objects[..., :2] - self._obs.objects[..., :2]
        objects = objects * self._obs.valid[..., None]
        self._age += 1
        obs = SetObservation(objects, self._obs.classes, self._obs.valid, self._obs.theta)
        success, failure = self.outcome(obs, self._target)
        done = success | failure | (self._age >= self.max_steps)
        self.steps += self.num_envs
        reward = success.float()
        if self.dense:
            distance = self.rule.progress(objects[..., :2], self._target)
            reward = reward + self._distance - distance
            self._distance = distance
        if done.any():
            fresh_obs, fresh_target, fresh = self._draw()
            self._imagination = self._imagination.restart(done, fresh)
            self._target = torch.where(done, fresh_target, self._target)
            fresh_distance = self.rule.progress(fresh_obs.objects[..., :2], fresh_target)
            self._distance = torch.where(done, fresh_distance, self._distance)
            self._age = torch.where(done, 0, self._age)
            keep = done[:, None]
            theta = None if obs.theta is None else torch.where(keep[..., None], fresh_obs.theta, obs.theta)
            obs = SetObservation(torch.where(keep[..., None], fresh_obs.objects, objects),
                                 torch.where(keep, fresh_obs.classes, obs.classes), torch.where(keep, fresh_obs.valid, obs.valid),
                                 theta)
        self._obs = obs
        return Transition(obs, reward, done, success)


def reset_pool(task: str, split: str, count: int, seed: int, **options) -> SetObservation:
    """``count`` resets of the task's scene (no step taken: they cost no real transitions)."""
    env: SpritesEnv = gym.make("daft/Sprites-v0", task=task, split=split, image_size=SYMBOLIC_IMAGE, **options).unwrapped
    rows = []
    for i in range(count):
        _, info = env.reset(seed=seed * 1_000_003 + i)
        rows.append((info["objects"], info["classes"]))
    return pad_scenes(rows, env.max_objects)
