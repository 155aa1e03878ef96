"""A permutation-invariant actor-critic over a set of objects, the agent in slot 0.

Each object is embedded by one MLP; a self-attention layer lets every object see the others (the comparison
tasks ask which sprite differs from the rest); the agent then attends over the objects, and the MLP head the
paper names (256 and 128 units) reads the agent's embedding with what it attended to. Any number of objects
goes in, padded slots are masked out, and reordering the objects changes nothing.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.distributions import Categorical, Normal


def mlp(sizes: list[int], last_gain: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        linear = nn.Linear(a, b)
        last = i == len(sizes) - 2
        # CleanRL's initialisation: orthogonal, a small policy output so the first policy is near uniform
        nn.init.orthogonal_(linear.weight, last_gain if last else 2**0.5)
        nn.init.zeros_(linear.bias)
        layers += [linear] if last else [linear, nn.Tanh()]
    return nn.Sequential(*layers)


POOLINGS = ("attention", "deepsets")


class SetEncoder(nn.Module):
    """``features (N, K, F)``, ``valid (N, K)`` (slot 0 the agent), optional ``theta (N, K, D)`` -> (N, 2E): the
    agent's embedding beside what it attended to. ``theta_dim > 0`` gives each object its latent parameters.
    ``pooling="deepsets"`` is the DeepSets baseline: no self-attention, the mean of the object embeddings."""

    def __init__(self, features: int, theta_dim: int = 0, embed: int = 64, heads: int = 4,
                 pooling: str = "attention") -> None:
        super().__init__()
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
        self.theta_dim, self.size, self.pooling = theta_dim, 2 * embed, pooling
        self.encoder = nn.Sequential(nn.Linear(features + theta_dim, embed), nn.ReLU(), nn.Linear(embed, embed))
        if pooling == "attention":
            self.mixer = nn.TransformerEncoderLayer(embed, heads, dim_feedforward=2 * embed, dropout=0.0,
                                                    batch_first=True)
            self.pool = nn.MultiheadAttention(embed, heads, batch_first=True)

    def forward(self, features: Tensor, valid: Tensor, theta: Tensor | None = None) -> Tensor:
        if (theta is None) != (self.theta_dim == 0):
            raise ValueError(f"this network takes theta of size {self.theta_dim} per object; got "
                             f"{'none' if theta is None else tuple(theta.shape)}")
        if theta is not None:
            features = torch.cat([features, theta * valid[..., None]], -1)
        padding = ~valid
        if self.pooling == "deepsets":
            x = self.encoder(features) * valid[..., None]  # (N, K, E)
            pooled = x.sum(1) / valid.sum(1, keepdim=True).clamp_min(1)
            return torch.cat([x[:, 0], pooled], -1)  # (N, 2E)
        x = self.mixer(self.encoder(features), src_key_padding_mask=padding)  # (N, K, E)
        agent = x[:, :1]  # (N, 1, E)
        pooled, _ = self.pool(agent, x, x, key_padding_mask=padding, need_weights=False)
        return torch.cat([agent, pooled], -1)[:, 0]  # (N, 2E)


class SetActorCritic(SetEncoder):
    """``features (N, K, F)``, ``valid (N, K)`` (slot 0 the agent), optional ``theta (N, K, D)`` -> action logits
    (N, A) and value (N,): a ``SetEncoder`` with an actor and a critic head."""

    def __init__(self, features: int, actions: int, theta_dim: int = 0, embed: int = 64, heads: int = 4,
                 hidden: tuple[int, int] = (256, 128), pooling: str = "attention") -> None:
        super().__init__(features, theta_dim, embed, heads, pooling)
        self.actor = mlp([self.size, *hidden, actions], 0.01)
        self.critic = mlp([self.size, *hidden, 1], 1.0)

    def forward(self, features: Tensor, valid: Tensor, theta: Tensor | None = None) -> tuple[Tensor, Tensor]:
        h = super().forward(features, valid, theta)
        return self.actor(h), self.critic(h)[:, 0]

    def act(self, features: Tensor, valid: Tensor, theta: Tensor | None = None,
            action: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(action, log-probability, entropy, value)``, each (N,); samples the action unless it is given."""
        logits, value = self(features, valid, theta)
        dist = Categorical(logits=logits)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value

    def decide(self, obs, greedy: bool = False) -> Tensor:
        """``choose`` on an environment's observation (``features()``, ``valid``, ``theta``)."""
        return self.choose(obs.features(), obs.valid, obs.theta, greedy)

    def choose(self, features: Tensor, valid: Tensor, theta: Tensor | None = None, greedy: bool = False) -> Tensor:
        """The actions to take (N, ...) without gradients: the likeliest with ``greedy``, else sampled."""
        with torch.no_grad():
            return self(features, valid, theta)[0].argmax(-1) if greedy else self.act(features, valid, theta)[0]


class SetGaussianActorCritic(SetActorCritic):
    """``SetActorCritic`` for continuous actions in [-1, 1]^A: the actor gives the mean of a diagonal Gaussian
    whose log standard deviation is one learned vector (CleanRL's ``ppo_continuous_action``); the environment
    clips the samples to the action box."""

    def __init__(self, features: int, action_dim: int, theta_dim: int = 0, embed: int = 64, heads: int = 4,
                 hidden: tuple[int, int] = (256, 128), pooling: str = "attention") -> None:
        super().__init__(features, action_dim, theta_dim, embed, heads, hidden, pooling)
        self.log_std = nn.Parameter(torch.full((action_dim,), -0.5))

    def act(self, features: Tensor, valid: Tensor, theta: Tensor | None = None,
            action: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(action (N, A), log-probability (N,), entropy (N,), value (N,))``; samples unless ``action`` is given."""
        mean, value = self(features, valid, theta)
        dist = Normal(mean, self.log_std.exp().expand_as(mean))
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), value

    def choose(self, features: Tensor, valid: Tensor, theta: Tensor | None = None, greedy: bool = False) -> Tensor:
        """The actions (N, A) to take, without gradients: the mean with ``greedy``, else sampled."""
        with torch.no_grad():
            return self(features, valid, theta)[0] if greedy else self.act(features, valid, theta)[0]
