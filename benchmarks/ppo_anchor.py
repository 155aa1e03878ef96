"""Our PPO against stable-baselines3's, on the real sprite scene with ground-truth state and an equal step budget.

    daft-bench control ppo-anchor --task object_goal --steps 200000 --seeds 0

Both run the same PPO settings (``control.ppo.PPOConfig``: 64 scenes x 32 steps per iteration, 4 epochs of 4
minibatches, the same learning rate, its annealing, gamma, lambda, clipping and entropy bonus) and the same network:
stable-baselines3 sees the features (``SetObservation.features``) flattened over the scene's slots with the valid
flags, unflattens them in its features extractor, our ``SetEncoder``, and puts its own 256-128 tanh heads on top
(``--sb3-policy mlp``: its default MLP on the flat vector instead, which has to find the target among the slots).
Each policy is then evaluated on ``--episodes`` real episodes of the train split, actions sampled. Needs the dev
extra (``pip install -e .[dev]``).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from control.ppo import PPOConfig, train_ppo
from control.sprite_envs import FEATURES, NUM_ACTIONS, SYMBOLIC_IMAGE, RealSprites, pad_scenes
from control.sprite_tasks import GOAL_TASKS
from control.sprites import make_policy, real_success
from data.envs.sprites import SpritesEnv


class FlatSprites(gym.Env):
    """One sprite scene whose observation is the policy features of its padded slots, flattened."""

    def __init__(self, task: str, seed: int) -> None:
        self.scene: SpritesEnv = gym.make("daft/Sprites-v0", task=task, image_size=SYMBOLIC_IMAGE).unwrapped
        self.slots = self.scene.max_objects
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.slots * (FEATURES + 1),), np.float32)
        self.action_space = gym.spaces.Discrete(NUM_ACTIONS)
        self._seeds = np.random.default_rng(seed)

    def _flat(self, info: dict) -> np.ndarray:
        obs = pad_scenes([(info["objects"], info["classes"])], self.slots)
        return torch.cat([obs.features()[0], obs.valid[0, :, None].float()], -1).flatten().numpy()

    def reset(self, *, seed=None, options=None):
        _, info = self.scene.reset(seed=int(self._seeds.integers(2**31)))
        return self._flat(info), {}

    def step(self, action):
        _, reward, terminated, truncated, info = self.scene.step(int(action))
        return self._flat(info), reward, terminated, truncated, {"is_success": info["is_success"]}


def _sb3_success(model, task: str, episodes: int, seed: int) -> float:
    env, successes = FlatSprites(task, seed), 0
    for _ in range(episodes):
        obs, _ = env.reset()
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes += info["is_success"]
    return successes / episodes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", choices=GOAL_TASKS, default="object_goal")
    parser.add_argument("--steps", type=int, default=200_000, help="real transitions per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--sb3-policy", choices=("set", "mlp"), default="set")


def _set_extractor(slots: int):
    """Stable-baselines3's features extractor around our ``SetEncoder`` (imported only with the dev extra)."""
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    from control.set_policy import SetEncoder

    class SetFeatures(BaseFeaturesExtractor):
        def __init__(self, observation_space: gym.spaces.Box) -> None:
            encoder = SetEncoder(FEATURES)
            super().__init__(observation_space, encoder.size)
            self.encoder = encoder

        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            rows = observations.view(len(observations), slots, FEATURES + 1)
            return self.encoder(rows[..., :FEATURES], rows[..., FEATURES] > 0.5)

    return SetFeatures


def run(args: argparse.Namespace) -> list[dict]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    config = PPOConfig(total_steps=args.steps, num_envs=64, num_steps=32)
    rows = []
    for seed in args.seeds:
        torch.manual_seed(seed)
        ours = train_ppo(RealSprites(args.task, "train", config.num_envs, seed), make_policy(), config)
        vec = DummyVecEnv([lambda s=seed * 1000 + i: FlatSprites(args.task, s) for i in range(config.num_envs)])
        kwargs = {} if args.sb3_policy == "mlp" else {"policy_kwargs": {
            "features_extractor_class": _set_extractor(vec.envs[0].slots), "activation_fn": torch.nn.Tanh,
            "net_arch": {"pi": [256, 128], "vf": [256, 128]}}}
        sb3 = PPO("MlpPolicy", vec, n_steps=config.num_steps, batch_size=config.batch_size // config.num_minibatches,
                  n_epochs=config.update_epochs, learning_rate=lambda left: config.learning_rate * left,
                  gamma=config.gamma, gae_lambda=config.gae_lambda, clip_range=config.clip_coef,
                  ent_coef=config.ent_coef, vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm, seed=seed,
                  device="cpu", verbose=0, **kwargs)
        sb3.learn(total_timesteps=config.iterations * config.batch_size)
        mine = real_success(ours, args.task, "train", args.episodes, seed=30_000 + seed)["success"]
        theirs = _sb3_success(sb3, args.task, args.episodes, seed=30_000 + seed)
        rows.append({"task": args.task, "seed": seed, "sb3_policy": args.sb3_policy,
                     "real_steps": config.iterations * config.batch_size,
                     "ours": mine, "stable_baselines3": theirs, "difference": round(mine - theirs, 3)})
    return rows
