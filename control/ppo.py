"""Proximal policy optimisation over a batched torch environment, after CleanRL's ``ppo.py``.

One loop, top to bottom: collect ``num_steps`` steps of ``num_envs`` scenes, compute advantages by GAE with the
value of the last observation as the bootstrap, then ``update_epochs`` passes of clipped policy and value losses
over shuffled minibatches, with advantage normalisation, an entropy bonus, gradient clipping and a linearly
annealed learning rate. With ``restart=True`` every iteration starts from ``env.reset()``: imagination rolls a
fixed horizon from fresh real starts and bootstraps where it stops, instead of drifting ever further from data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from control.set_policy import SetActorCritic
from control.sprite_envs import BatchEnv


@dataclass(frozen=True)
class PPOConfig:
    """PPO's settings; the paper gives only the entropy coefficient (0.05) and the policy's widths."""

    total_steps: int = 200_000  # environment transitions (imagined or real)
    num_envs: int = 64
    num_steps: int = 32  # per iteration: the imagination horizon
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    gamma: float = 0.97
    gae_lambda: float = 0.95
    num_minibatches: int = 4
    update_epochs: int = 4
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.05
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    restart: bool = False  # reset every iteration (imagination)

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def iterations(self) -> int:
        return max(1, self.total_steps // self.batch_size)


@dataclass(frozen=True)
class IterationStats:
    iteration: int
    steps: int  # environment transitions so far
    episodes: int  # episodes that ended in this iteration
    successes: int  # of those, how many succeeded
    policy_loss: float
    value_loss: float
    entropy: float
    approx_kl: float


def train_ppo(env: BatchEnv, policy: SetActorCritic, config: PPOConfig,
              on_iteration: Callable[[IterationStats], None] | None = None) -> SetActorCritic:
    """Train ``policy`` in ``env`` (``env.num_envs == config.num_envs``) with the global torch seed's draws."""
    if env.num_envs != config.num_envs:
        raise ValueError(f"the environment runs {env.num_envs} scenes, the config {config.num_envs}")
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.learning_rate, eps=1e-5)
    T, N = config.num_steps, config.num_envs
    obs = env.reset()
    done = torch.zeros(N, dtype=torch.bool)
    steps = 0
    for iteration in range(1, config.iterations + 1):
        if config.anneal_lr:
            optimizer.param_groups[0]["lr"] = config.learning_rate * (1.0 - (iteration - 1) / config.iterations)
        if config.restart and iteration > 1:
            obs, done = env.reset(), torch.zeros(N, dtype=torch.bool)

        # -- rollout: T steps of N scenes ---------------------------------------------------------------------
        features, valid, thetas, actions, logprobs, rewards, dones, values = [], [], [], [], [], [], [], []
        episodes = successes = 0
        for _ in range(T):
            x = obs.features()
            with torch.no_grad():
                action, logprob, _, value = policy.act(x, obs.valid, obs.theta)
            features.append(x), valid.append(obs.valid), thetas.append(obs.theta), actions.append(action)
            logprobs.append(logprob), values.append(value), dones.append(done)
            out = env.step(action)
            rewards.append(out.reward)
            obs, done = out.observation, out.done
            episodes += int(out.done.sum())
            successes += int(out.success.sum())
        steps += T * N
        rewards_t, dones_t, values_t = torch.stack(rewards), torch.stack(dones).float(), torch.stack(values)  # (T, N)

        # -- GAE, bootstrapped with the value of the observation after the last step -------------------------------
        with torch.no_grad():
            _, next_value = policy(obs.features(), obs.valid, obs.theta)
        advantages = torch.zeros_like(rewards_t)
        last = torch.zeros(N)
        for t in reversed(range(T)):
            not_done = 1.0 - (done.float() if t == T - 1 else dones_t[t + 1])
            following = next_value if t == T - 1 else values_t[t + 1]
            delta = rewards_t[t] + config.gamma * following * not_done - values_t[t]
            last = delta + config.gamma * config.gae_lambda * not_done * last
            advantages[t] = last
        returns = advantages + values_t

        # -- flatten the batch, padding every step's scenes to the most objects seen ----------------------------
        width = max(f.shape[1] for f in features)
        b_x = torch.cat([nn.functional.pad(f, (0, 0, 0, width - f.shape[1])) for f in features])  # (T N, K, F)
        b_valid = torch.cat([nn.functional.pad(v, (0, width - v.shape[1])) for v in valid])  # (T N, K)
        b_theta = None if thetas[0] is None else torch.cat(  # (T N, K, D)
            [nn.functional.pad(t, (0, 0, 0, width - t.shape[1])) for t in thetas])
        b_actions, b_logprobs = torch.cat(actions), torch.cat(logprobs)
        b_adv, b_returns, b_values = advantages.reshape(-1), returns.reshape(-1), values_t.reshape(-1)

        # -- optimise the surrogate -------------------------------------------------------------------------------
        minibatch = config.batch_size // config.num_minibatches
        for _ in range(config.update_epochs):
            order = torch.randperm(config.batch_size)
            for start in range(0, config.batch_size, minibatch):
                mb = order[start : start + minibatch]
                theta = None if b_theta is None else b_theta[mb]
                _, new_logprob, entropy, new_value = policy.act(b_x[mb], b_valid[mb], theta, b_actions[mb])
                log_ratio = new_logprob - b_logprobs[mb]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - log_ratio).mean()
                adv = b_adv[mb]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef)).mean()
                if config.clip_vloss:
                    clipped = b_values[mb] + (new_value - b_values[mb]).clamp(-config.clip_coef, config.clip_coef)
                    v_loss = 0.5 * torch.max((new_value - b_returns[mb]) ** 2, (clipped - b_returns[mb]) ** 2).mean()
                else:
                    v_loss = 0.5 * ((new_value - b_returns[mb]) ** 2).mean()
                loss = pg_loss - config.ent_coef * entropy.mean() + config.vf_coef * v_loss
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"PPO loss is {loss.item()} at iteration {iteration}: lower --learning-rate")
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
                optimizer.step()
        if on_iteration is not None:
            on_iteration(IterationStats(iteration, steps, episodes, successes, pg_loss.item(), v_loss.item(),
                                        entropy.mean().item(), approx_kl.item()))
    return policy


def evaluate_policy(env: BatchEnv, policy, episodes: int, greedy: bool = False) -> int:
    """Successes in ``episodes`` episodes under ``policy`` (anything with ``decide(observation, greedy)``, ``eval``
    and ``train``, e.g. a ``SetActorCritic``: sampled actions, or the likeliest with ``greedy``).

    Scene ``i`` of the ``N`` runs a fixed share (``episodes // N``, one more for the first ``episodes % N``), and
    only its first episodes count: taking the first episodes to end instead would over-count the short ones, and a
    success often ends an episode early."""
    n = env.num_envs
    quota = torch.full((n,), episodes // n)
    quota[: episodes % n] += 1
    ended = torch.zeros(n, dtype=torch.long)
    obs, successes = env.reset(), 0
    policy.eval()
    while (ended < quota).any():
        out = env.step(policy.decide(obs, greedy))
        obs = out.observation
        counted = out.done & (ended < quota)
        successes += int((out.success & counted).sum())
        ended += out.done.long()
    policy.train()
    return successes
