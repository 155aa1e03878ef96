"""Baselines with the DAFT data interface: a fully connected graph network and an MLP over all objects.

Both read the same standardised states, classes and action features as the DAFT model, return the same
``Unroll`` and train with the same losses (``worldmodel.training.modules.BaselineLearning``), so that one table compares them. Neither has
class templates, action binding, interaction graphs or latent parameters: every object receives the action,
and the graph network lets every pair of objects interact at every step. Both predict the change of the state.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from einops import rearrange, repeat
from torch import nn

from worldmodel.graphs import DAFTGraphs
from worldmodel.nn.interactions import pair_mask
from worldmodel.nn.layers import mlp
from worldmodel.nn.model import Memory, Unroll, WorldModelCore

ARCHITECTURES = ("gnn", "mlp")


class BaselineCore(WorldModelCore, ABC):
    """The shared unroll of the baselines; subclasses implement ``step``."""

    @abstractmethod
    def step(
        self, states: torch.Tensor, onehot: torch.Tensor, valid: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """states (B, K, n, d), onehot (B, K, k), valid (B, K), action (B, A) -> (next states, reward (B,))."""

    def unroll(
        self,
        states: torch.Tensor,  # (B, T + 1, K, n, d) with teacher forcing, else (B, S, K, n, d), S >= 1
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, T + 1, K) or (B, K)
        actions: torch.Tensor,  # (B, T, A) features
        teacher_forcing: bool = True,
    ) -> Unroll:
        """Predict ``T`` steps like ``FactoredWorldModel.unroll``; ``alpha`` is 1 on every valid object."""
        B, T, K, valid = self.check_unroll(states, valid, actions, teacher_forcing)
        current, predicted, rewards, memory = states[:, 0], [], [], Memory()
        for t in range(T):
            current, reward, memory = self.transition(current, classes, valid[:, t], actions[:, t], memory)
            predicted.append(current)
            rewards.append(reward)
            if teacher_forcing:
                current = states[:, t + 1]
        out = Unroll(torch.stack(predicted, 1), torch.stack(rewards, 1), valid[:, :T].to(states.dtype))
        out.check_shapes(B, T, K)
        return out

    def transition(
        self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor, action: torch.Tensor,
        memory: Memory, theta: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, Memory]:
        """One closed-loop step (``FactoredWorldModel.transition``); a baseline carries no memory."""
        next_states, reward = self.step(states, self.onehot(classes, states.dtype) * valid[..., None], valid, action)
        return self.keep_absent(next_states, states, classes) * valid[..., None, None], reward, memory

    def graphs(self) -> DAFTGraphs:
        """None: a baseline learns no graphs."""
        return DAFTGraphs(())


class GNNWorldModel(BaselineCore):
    """Fully connected graph network: node encoder, one round of messages between every ordered pair of valid
    objects (summed), node decoder to the state change and the object's share of the reward.

    Args:
        spec: ``DataSpec`` dict.
        hidden: width of the node and edge MLPs (256: about as many weights as the DAFT model with 4 attributes,
            0.6M).
    """

    def __init__(self, spec: dict, hidden: int = 256) -> None:
        super().__init__(spec)
        n, d, k, a = self.spec.num_attributes, self.spec.attribute_dim, self.spec.num_classes, self.spec.action_size
        self.encode = mlp(n * d + k + a, hidden, hidden, hidden)
        self.message = mlp(2 * hidden, hidden, hidden, hidden)
        self.decode = mlp(2 * hidden, hidden, hidden, n * d + 1)

    def step(
        self, states: torch.Tensor, onehot: torch.Tensor, valid: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        K, d = states.shape[1], self.spec.attribute_dim
        flat = rearrange(states, "b k n d -> b k (n d)")
        h = self.encode(torch.cat([flat, onehot, repeat(action, "b a -> b k a", k=K)], -1))  # (B, K, H)
        pairs = torch.cat([repeat(h, "b j h -> b j i h", i=K), repeat(h, "b i h -> b j i h", j=K)], -1)
        weight = pair_mask(valid).to(h.dtype)[..., None]  # (B, K, K, 1) [sender, receiver]
        incoming = (self.message(pairs) * weight).sum(1)  # (B, K, H)
        out = self.decode(torch.cat([h, incoming], -1))  # (B, K, n d + 1)
        delta = rearrange(out[..., :-1], "b k (n d) -> b k n d", d=d)
        return states + delta, (out[..., -1] * valid).sum(-1)


class MLPWorldModel(BaselineCore):
    """One MLP from every object slot (state, class one-hot, validity) and the action to every slot's state
    change and the reward. It has a fixed number of slots, so scenes with more objects are refused.

    Args:
        spec: ``DataSpec`` dict.
        max_objects: number of slots; fewer objects are padded.
        hidden: width of the MLP (700: about 0.5M weights with 4 attributes and 4 slots, as the DAFT model).
    """

    def __init__(self, spec: dict, max_objects: int = 4, hidden: int = 700) -> None:
        super().__init__(spec)
        n, d, k, a = self.spec.num_attributes, self.spec.attribute_dim, self.spec.num_classes, self.spec.action_size
        self.max_objects = max_objects
        self.net = mlp(max_objects * (n * d + k + 1) + a, hidden, hidden, max_objects * n * d + 1)

    def step(
        self, states: torch.Tensor, onehot: torch.Tensor, valid: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        B, K, n, d = states.shape
        if K > self.max_objects:
            raise ValueError(f"this MLP baseline has {self.max_objects} object slots, the scene has {K}")
        present = valid[..., None].to(states.dtype)
        slots = torch.cat([rearrange(states, "b k n d -> b k (n d)") * present, onehot, present], -1)  # empty slots 0
        slots = nn.functional.pad(slots, (0, 0, 0, self.max_objects - K))  # (B, max_objects, F)
        out = self.net(torch.cat([rearrange(slots, "b k f -> b (k f)"), action], -1))
        delta = rearrange(out[:, :-1], "b (k n d) -> b k n d", k=self.max_objects, n=n)[:, :K]
        return states + delta, out[:, -1]
