"""The factored DAFT world model: class-template-masked dynamics and reward, with optional action binding.

All tensors here are standardised (see ``DataSpec``); ``DAFTWorldModel`` converts from and to data units.
Every object is processed in parallel, and every attribute of every object by its own predictor group, so
the cost is one batched pass per time step whatever the number of objects.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from einops import rearrange, repeat
from torch import nn

from worldmodel.graphs import DAFTGraphs
from worldmodel.nn.action_binding import ActionBinding
from worldmodel.nn.class_graphs import ClassTemplateMasks, TemplateSample
from worldmodel.nn.layers import FactoredPredictor
from worldmodel.spec import DataSpec


def object_transitions(valid: torch.Tensor) -> torch.Tensor:
    """``valid`` (B, T + 1, K) -> (B, T, K) bool: the objects that exist at ``t`` and ``t + 1``, the steps a loss
    or an encoder counts."""
    return valid[:, 1:] & valid[:, :-1]


@dataclass(frozen=True)
class Hidden:
    """Recurrent state of the per-attribute dynamics and the per-object reward predictors."""

    dynamics: torch.Tensor  # (B, K, n, H)
    reward: torch.Tensor  # (B, K, 1, H)


@dataclass(frozen=True)
class Memory:
    """What one ``transition`` hands the next in closed-loop imagination: the recurrent state of the
    predictors (recurrent models) and of the interaction-edge prior (step-2.2 models); None where there is none."""

    hidden: Hidden | None = None
    prior: torch.Tensor | None = None  # (B, K, K, G) the edge prior's GRU state


@dataclass(frozen=True)
class Unroll:
    """Predictions over ``T`` steps."""

    states: torch.Tensor  # (B, T, K, n, d) predicted next states
    rewards: torch.Tensor  # (B, T) predicted rewards
    alpha: torch.Tensor  # (B, T, K) action binding

    def check_shapes(self, batch: int, steps: int, objects: int) -> None:
        """Raise AssertionError if the leading dimensions are not ``(batch, steps, objects)``."""
        assert self.states.shape[:3] == (batch, steps, objects), self.states.shape
        assert self.rewards.shape == (batch, steps), self.rewards.shape
        assert self.alpha.shape == (batch, steps, objects), self.alpha.shape


class WorldModelCore(nn.Module):
    """What every world model here shares: the data spec, its standardisation and the Gaussian likelihood's
    log-variances. Subclasses implement ``unroll`` (returning an ``Unroll``) and ``graphs``."""

    def __init__(self, spec: dict) -> None:
        super().__init__()
        self.spec = DataSpec.from_dict(spec)
        n, d, k = self.spec.num_attributes, self.spec.attribute_dim, self.spec.num_classes
        # log-variances of the Gaussian likelihood, per class and attribute number (standardised units)
        self.state_log_var = nn.Parameter(torch.zeros(k, n, d))
        self.reward_log_var = nn.Parameter(torch.zeros(()))
        self.register_buffer("state_mean", torch.tensor(self.spec.state_mean).view(n, d))
        self.register_buffer("state_std", torch.tensor(self.spec.state_std).view(n, d))
        self.register_buffer("reward_mean", torch.tensor(self.spec.reward_mean))
        self.register_buffer("reward_std", torch.tensor(self.spec.reward_std))
        self.register_buffer("present", self.spec.presence(), persistent=False)  # (k, n) from the spec

    def keep_absent(self, next_states: torch.Tensor, states: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
        """Predicted ``next_states`` (B, K, n, d) with the attributes an object's class lacks copied from ``states``:
        padding stays padding."""
        return torch.where(self.present[classes.clamp_min(0)][..., None], next_states, states)

    def onehot(self, classes: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """Class one-hots (..., K, k) of ``classes`` (..., K); padding ids (-1) read as class 0 (mask them)."""
        return nn.functional.one_hot(classes.clamp_min(0), self.spec.num_classes).to(dtype)

    def standardize(self, states: torch.Tensor) -> torch.Tensor:
        """``(..., n * d)`` in data units -> ``(..., n, d)`` standardised."""
        states = rearrange(states, "... (n d) -> ... n d", d=self.spec.attribute_dim)
        return (states - self.state_mean) / self.state_std

    def destandardize(self, states: torch.Tensor) -> torch.Tensor:
        """Inverse of ``standardize``."""
        return rearrange(states * self.state_std + self.state_mean, "... n d -> ... (n d)")

    @staticmethod
    def check_unroll(
        states: torch.Tensor, valid: torch.Tensor, actions: torch.Tensor, teacher_forcing: bool
    ) -> tuple[int, int, int, torch.Tensor]:
        """``(B, T, K, valid (B, T + 1, K))`` of an unroll's inputs; a constant ``valid`` (B, K) is repeated."""
        B, T = actions.shape[:2]
        if valid.dim() == 2:
            valid = repeat(valid, "b k -> b t k", t=T + 1)
        if teacher_forcing and states.shape[1] < T + 1:
            raise ValueError(f"teacher forcing needs {T + 1} states, got {states.shape[1]}")
        return B, T, states.shape[2], valid


class FactoredWorldModel(WorldModelCore):
    """Dynamics and reward of every object, factored by its class template graph.

    Attribute ``l`` of an object of class ``c`` is predicted from ``G_c[s -> s_l] * o^t``,
    ``G_c[a -> s_l] * a_i^t`` and the class one-hot, where ``a_i^t`` is the action itself (step 1, one object)
    or ``alpha_i^t f_v(a^t)`` once the action binding is enabled (step 2.1).

    Args:
        spec: ``DataSpec.to_dict()`` of the training data.
        mlp_hidden, gru_hidden: predictor widths (paper: 64 and 128).
        binding_hidden, key_dim: action binding widths.
        init_logit, tau, straight_through: mask options (``BernoulliMask``).
        context_dim: size of extra per-(object, attribute) inputs, e.g. gated latent parameters and interaction
            messages; 0 when unused.
        recurrent: carry the GRU state from step to step. Off by default: the DAFT-MDP transition is Markov in
            the parents, and a memory would let an attribute recover a pruned parent from its own history, so
            the sparsity penalty would remove true edges.
        template_factorisation: learn the class template masks; ``False`` is the ablation that fixes them all
            on (every attribute predicted from all attributes, the action and the reward from everything).
        residual: predict the change of each attribute, added to its current value through the attribute's
            self edge (so a pruned self edge still removes the attribute's own value). With the next value as the
            output, a constant has to be rebuilt through the MLP at every step and the errors add up in open loop.
            ``ClassLearning`` turns it on; off here so that checkpoints written without the entry load as trained.
        self_edges: keep every attribute's own value among its parents, for good (``BernoulliMask.keep_on``;
            outside the sparsity penalty). Single-object data cannot show the self edge of an attribute that is
            constant in it (a lone stacking block's height), and without that edge no later step can hold the
            attribute's value. ``ClassLearning`` turns it on; off here as for ``residual``.
    """

    def __init__(
        self,
        spec: dict,
        mlp_hidden: int = 64,
        gru_hidden: int = 128,
        binding_hidden: int = 128,
        key_dim: int = 32,
        init_logit: float = 2.0,
        tau: float = 1.0,
        straight_through: bool = False,
        context_dim: int = 0,
        recurrent: bool = False,
        template_factorisation: bool = True,
        residual: bool = False,
        self_edges: bool = False,
    ) -> None:
        super().__init__(spec)
        n, d, k, a = self.spec.num_attributes, self.spec.attribute_dim, self.spec.num_classes, self.spec.action_size
        self.context_dim, self.recurrent, self.residual = context_dim, recurrent, residual
        self.masks = ClassTemplateMasks(k, n, init_logit, tau, straight_through)
        self.masks.restrict(self.spec.presence())
        if not template_factorisation:  # ablation: every attribute sees every attribute, action and its class
            for mask in self.masks.learned():
                mask.fix(True)
        if self_edges:
            self.masks.state.keep_on(torch.eye(n, dtype=torch.bool).expand(k, n, n))
        self.dynamics = FactoredPredictor(n, n * d + a + k + context_dim, d, mlp_hidden, gru_hidden)
        self.reward = FactoredPredictor(1, n * d + a + k, 1, mlp_hidden, gru_hidden)
        self.binding = ActionBinding(n * d + k, a, binding_hidden, key_dim)
        self.register_buffer("binding_enabled", torch.tensor(False))

    def graphs(self) -> DAFTGraphs:
        """The hard class template graphs, with attribute and class names."""
        return self.masks.graphs(self.spec.attribute_names, self.spec.class_names)

    # -- one step ----------------------------------------------------------------------------------------
    def initial_hidden(self, batch: int, objects: int) -> Hidden:
        """Zero recurrent state for ``batch`` scenes of ``objects`` slots."""
        h = self.dynamics.gru_hidden
        zeros = self.state_mean.new_zeros
        return Hidden(zeros(batch, objects, self.spec.num_attributes, h), zeros(batch, objects, 1, h))

    def bind(
        self, states: torch.Tensor, onehot: torch.Tensor, valid: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(alpha (B, K), per-object action input (B, K, A))``; without binding every valid object gets the action."""
        if bool(self.binding_enabled):
            keys = torch.cat([rearrange(states, "b k n d -> b k (n d)"), onehot], dim=-1)
            return self.binding(keys, valid, action)
        alpha = valid.to(action.dtype)
        return alpha, alpha[..., None] * action[:, None, :]

    def step(
        self,
        states: torch.Tensor,  # (B, K, n, d)
        classes: torch.Tensor,  # (B, K) int64, -1 padding
        valid: torch.Tensor,  # (B, K) bool
        action: torch.Tensor,  # (B, A) features
        hidden: Hidden | None,
        masks: TemplateSample,  # each object's class template masks, fields (B, K, ...) (``per_object``)
        context: torch.Tensor | None = None,  # (B, K, n, context_dim)
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Hidden | None]:
        """One transition: ``(next states (B, K, n, d), reward (B,), alpha (B, K), hidden)``.

        ``hidden=None`` is a zero recurrent state (and None is returned unless the model is recurrent).
        """
        n = self.spec.num_attributes
        onehot = self.onehot(classes, states.dtype) * valid[..., None]
        alpha, bound = self.bind(states, onehot, valid, action)  # (B, K), (B, K, A)
        parents = torch.einsum("bkls,bksd->bklsd", masks.state, states)  # (B, K, n, n, d)
        inputs = [
            rearrange(parents, "b k l s d -> b k l (s d)"),
            masks.action[..., None] * bound[:, :, None, :],  # (B, K, n, A)
            repeat(onehot, "b k c -> b k n c", n=n),
        ]
        if self.context_dim:
            if context is None or context.shape[-1] != self.context_dim:
                raise ValueError(f"this model needs a context of size {self.context_dim} per attribute")
            inputs.append(context)
        next_states, h_dyn = self.dynamics(torch.cat(inputs, dim=-1), None if hidden is None else hidden.dynamics)
        if self.residual:
            next_states = next_states + torch.diagonal(masks.state, dim1=-2, dim2=-1)[..., None] * states
        reward_inputs = torch.cat(
            [
                rearrange(masks.reward_state[..., None] * states, "b k n d -> b k (n d)"),
                masks.reward_action[..., None] * bound,
                onehot,
            ],
            dim=-1,
        )
        object_rewards, h_rew = self.reward(rearrange(reward_inputs, "b k f -> b k 1 f"), None if hidden is None else hidden.reward)
        reward = (rearrange(object_rewards, "b k 1 1 -> b k") * valid).sum(-1)
        next_states = self.keep_absent(next_states, states, classes) * valid[..., None, None]
        return next_states, reward, alpha, Hidden(h_dyn, h_rew) if self.recurrent else None

    def transition(
        self,
        states: torch.Tensor,  # (B, K, n, d)
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, K)
        action: torch.Tensor,  # (B, A) features
        memory: Memory,
        theta: torch.Tensor | None = None,  # unused: the factored model has no latent parameters
    ) -> tuple[torch.Tensor, torch.Tensor, Memory]:
        """One closed-loop step, as a step of ``unroll`` without teacher forcing: ``(next states, reward (B,),
        memory)``. The masks are drawn per call, so outside evaluation mode a sequence of calls is not one unroll."""
        masks = self.masks(states.shape[0]).per_object(classes.clamp_min(0))
        next_states, reward, _, hidden = self.step(states, classes, valid, action, memory.hidden, masks)
        return next_states, reward, Memory(hidden)

    # -- sequences ---------------------------------------------------------------------------------------
    def unroll(
        self,
        states: torch.Tensor,  # (B, T + 1, K, n, d) with teacher forcing, else (B, 1, K, n, d) or more
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, T + 1, K) or (B, K) (constant)
        actions: torch.Tensor,  # (B, T, A) features
        teacher_forcing: bool = True,
    ) -> Unroll:
        """Predict ``T`` steps, feeding the true states (teacher forcing) or the model's own predictions.

        The masks are sampled once per sequence (independently for each of the ``B`` sequences).
        """
        B, T, K, valid = self.check_unroll(states, valid, actions, teacher_forcing)
        masks = self.masks(B).per_object(classes.clamp_min(0))
        out = Unroll(*self.roll(states, classes, valid, actions, teacher_forcing, masks))
        out.check_shapes(B, T, K)
        return out

    def roll(
        self,
        states: torch.Tensor,  # (B, S, K, n, d), S = T + 1 with teacher forcing
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, T + 1, K)
        actions: torch.Tensor,  # (B, T, A)
        teacher_forcing: bool,
        masks: TemplateSample,  # per object
        context_at: Callable[[int, torch.Tensor], torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The step loop of every unroll: ``(states (B, T, K, n, d), rewards (B, T), alpha (B, T, K))``.
        ``context_at(t, current states)`` gives step ``t``'s context input, for models that have one."""
        hidden = self.initial_hidden(valid.shape[0], valid.shape[2]) if self.recurrent else None
        current, predicted, rewards, alphas = states[:, 0], [], [], []
        for t in range(actions.shape[1]):
            context = None if context_at is None else context_at(t, current)
            current, reward, alpha, hidden = self.step(current, classes, valid[:, t], actions[:, t], hidden, masks, context)
            predicted.append(current)
            rewards.append(reward)
            alphas.append(alpha)
            if teacher_forcing:
                current = states[:, t + 1]
        return torch.stack(predicted, 1), torch.stack(rewards, 1), torch.stack(alphas, 1)
