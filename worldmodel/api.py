"""``DAFTWorldModel``: a trained world model for planning and imagination, in data units."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from einops import rearrange

from worldmodel.checkpoint import CheckpointError, load_core
from worldmodel.graphs import DAFTGraphs
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.model import Hidden, Memory, WorldModelCore
from worldmodel.spec import DataSpec


@dataclass(frozen=True)
class SceneInference:
    """What ``DAFTWorldModel.infer`` finds in a few trajectories of one scene."""

    theta: torch.Tensor  # (K, D) latent parameters of each object slot, pooled over the trajectories
    edges: torch.Tensor  # (N, T, K, K) bool [trajectory, step, sender, receiver] posterior interaction edges
    edge_probs: torch.Tensor  # (N, T, K, K) posterior probability of each edge


@dataclass(frozen=True)
class Imagination:
    """Closed-loop imagination in progress (``DAFTWorldModel.begin`` and ``step``), in standardised units."""

    states: torch.Tensor  # (B, K, n, d) the current predicted states
    classes: torch.Tensor  # (B, K)
    valid: torch.Tensor  # (B, K) bool
    theta: torch.Tensor | None  # (B, K, D), None for the prior mean
    memory: Memory  # what the next step carries over: recurrent and edge-prior states

    def restart(self, rows: torch.Tensor, fresh: Imagination) -> Imagination:
        """These scenes with the ``rows`` (B,) bool replaced by those of ``fresh`` (same B and K), whose memory is
        empty: ended episodes restart while the others go on."""
        def pick(new: torch.Tensor | None, old: torch.Tensor | None) -> torch.Tensor | None:
            if old is None:
                return new
            new = torch.zeros_like(old) if new is None else new
            return torch.where(rows.view(-1, *[1] * (old.dim() - 1)), new, old)

        hidden = self.memory.hidden
        if hidden is not None:
            hidden = Hidden(pick(None, hidden.dynamics), pick(None, hidden.reward))
        memory = Memory(hidden, pick(None, self.memory.prior))
        return Imagination(pick(fresh.states, self.states), pick(fresh.classes, self.classes),
                           pick(fresh.valid, self.valid), pick(fresh.theta, self.theta), memory)


class DAFTWorldModel:
    """A trained DAFT world model (any training step), evaluated without gradients; the baselines of
    ``worldmodel.nn.baselines`` load too, for rollouts (they have no graphs).

    A step-2.2 model also infers latent parameters and interaction graphs (``infer``) and predicts the
    interactions from its prior during ``rollout``.

    States are ``(K, S)`` per scene with ``S = len(spec.attribute_names) * spec.attribute_dim`` numbers per
    object, in the units of the dataset and in the order of ``spec.attribute_names``; classes are ``(K,)``
    indices into ``spec.class_names`` with -1 for empty slots.
    """

    def __init__(self, core: WorldModelCore) -> None:
        self.core = core.eval()

    @classmethod
    def load(cls, ckpt: str | Path, map_location: str | torch.device = "cpu") -> DAFTWorldModel:
        """Load a checkpoint of ``daft-worldmodel fit`` (read with ``weights_only=True``)."""
        try:
            return cls(load_core(ckpt, map_location))
        except CheckpointError as error:
            raise CheckpointError(f"{error}; train one with `daft-worldmodel fit`") from None

    @property
    def spec(self) -> DataSpec:
        return self.core.spec

    @property
    def device(self) -> torch.device:
        return self.core.state_mean.device

    def to(self, device: str | torch.device) -> DAFTWorldModel:
        """Move the model to ``device``; returns self."""
        self.core.to(device)
        return self

    @property
    def has_interactions(self) -> bool:
        """Whether the model has the step-2.2 parts: interaction graphs and latent parameters."""
        return isinstance(self.core, InteractionWorldModel)

    def graphs(self) -> DAFTGraphs:
        """The learned graphs (hard), with attribute and class names: class templates, and the interaction
        patterns of a step-2.2 model."""
        return self.core.graphs()

    def _scenes(
        self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor | None, batch: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        states, classes = torch.as_tensor(states, device=self.device), torch.as_tensor(classes, device=self.device)
        if states.dim() == 2:
            states = states.expand(batch, *states.shape)
        if classes.dim() == 1:
            classes = classes.expand(batch, *classes.shape)
        if states.shape[0] != batch or states.shape[-1] != self.spec.state_size or classes.shape != states.shape[:2]:
            raise ValueError(
                f"states must be ({batch}, K, {self.spec.state_size}) or (K, {self.spec.state_size}) and classes "
                f"(B, K) or (K,); got {tuple(states.shape)} and {tuple(classes.shape)}"
            )
        self.spec.check_classes(classes)
        valid = classes >= 0 if valid is None else torch.as_tensor(valid, device=self.device).expand(classes.shape)
        return self.core.standardize(states.float()), classes.long(), valid.bool()

    @torch.no_grad()
    def rollout(
        self,
        states: torch.Tensor,
        classes: torch.Tensor,
        actions: torch.Tensor,
        valid: torch.Tensor | None = None,
        theta: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Imagine ``B`` action sequences of horizon ``H`` from one start (or ``B`` starts), open loop, in one call.

        Args:
            states: (B, K, S) or (K, S) start states (shared by all candidates when unbatched).
            classes: (B, K) or (K,) int64 class indices, -1 for empty slots.
            actions: (B, H, *action_shape): int64 indices for a discrete action space, floats for a continuous one.
            valid: (B, K) or (K,) bool, which slots hold an object (default: ``classes >= 0``).
            theta: (B, K, D) or (K, D) latent parameters (step-2.2 models; from ``infer``), default the prior
                mean 0. The interaction edges of each step are the model's prior, on its own predictions,
                thresholded.

        Returns:
            ``(states (B, H, K, S), rewards (B, H))``: the predicted states after each action and the rewards.
        """
        actions = torch.as_tensor(actions, device=self.device)
        if actions.dim() < 2:
            raise ValueError(f"actions must be (B, H, *action_shape), got {tuple(actions.shape)}")
        batch = actions.shape[0]
        start, classes, valid = self._scenes(states, classes, valid, batch)
        given = {}  # the factored core's unroll takes no theta
        if theta is not None:
            if not (self.has_interactions and self.core.latent_parameters):
                raise ValueError("theta: this model has no latent parameters (not a step-2.2 model, or their ablation)")
            theta = torch.as_tensor(theta, device=self.device).float()
            given["theta"] = theta.expand(batch, *theta.shape) if theta.dim() == 2 else theta
        out = self.core.unroll(start[:, None], classes, valid, self.spec.action_features(actions), False, **given)
        predicted = self.core.destandardize(out.states) * valid[:, None, :, None]
        return predicted, out.rewards * self.core.reward_std + self.core.reward_mean

    def begin(
        self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor | None = None,
        theta: torch.Tensor | None = None,
    ) -> Imagination:
        """Start closed-loop imagination from ``B`` scenes: states (B, K, S) in data units, classes (B, K), valid
        (B, K) (default ``classes >= 0``), theta (B, K, D) (step-2.2 models, default the prior mean). Advance it
        with ``step``: each action may depend on the previous prediction, which ``rollout`` cannot do."""
        states = torch.as_tensor(states, device=self.device)
        if states.dim() != 3:
            raise ValueError(f"states must be (B, K, {self.spec.state_size}), got {tuple(states.shape)}")
        start, classes, valid = self._scenes(states, classes, valid, states.shape[0])
        if theta is not None:
            if not (self.has_interactions and self.core.latent_parameters):
                raise ValueError("theta: this model has no latent parameters (not a step-2.2 model, or their ablation)")
            theta = torch.as_tensor(theta, device=self.device).float()
            if theta.shape != (*classes.shape, self.core.theta_dim):
                raise ValueError(f"theta must be {(*classes.shape, self.core.theta_dim)}, got {tuple(theta.shape)}")
        return Imagination(start, classes, valid, theta, Memory())

    @torch.no_grad()
    def step(self, imagination: Imagination, actions: torch.Tensor) -> tuple[Imagination, torch.Tensor, torch.Tensor]:
        """One imagined step of every scene: actions (B, *action_shape) -> ``(imagination, states (B, K, S) in data
        units, rewards (B,))``. A sequence of steps predicts what ``rollout`` does for the same actions."""
        features = self.spec.action_features(torch.as_tensor(actions, device=self.device))
        if features.shape[0] != imagination.states.shape[0]:
            raise ValueError(f"actions must be ({imagination.states.shape[0]}, ...), got {tuple(features.shape)}")
        states, rewards, memory = self.core.transition(
            imagination.states, imagination.classes, imagination.valid, features, imagination.memory, imagination.theta)
        advanced = Imagination(states, imagination.classes, imagination.valid, imagination.theta, memory)
        in_data_units = self.core.destandardize(states) * imagination.valid[..., None]
        return advanced, in_data_units, rewards * self.core.reward_std + self.core.reward_mean

    @torch.no_grad()
    def infer(
        self, objects: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor | None = None,
        actions: torch.Tensor | None = None,
    ) -> SceneInference:
        """Step 4, adaptation: latent parameters and interaction graphs of a new scene from a few observed
        trajectories of it, with no optimisation (the encoders are amortised).

        Args:
            objects: (N, T + 1, K, S) trajectories of one scene, in data units; slot k holds the same object in
                every trajectory (its theta is pooled over all of them).
            classes: (K,) int64 class indices, -1 for empty slots.
            valid: (N, T + 1, K) bool (default: ``classes >= 0`` everywhere).
            actions: (N, T, ...) the actions of the trajectories, needed by a model whose encoders read them
                (``action_encoders``), else ignored.
        """
        if not self.has_interactions:
            raise ValueError("infer needs a step-2.2 model (interactions and latent parameters)")
        objects = torch.as_tensor(objects, device=self.device).float()
        if objects.dim() != 4 or objects.shape[1] < 2 or objects.shape[-1] != self.spec.state_size:
            raise ValueError(f"objects must be (N, T + 1 >= 2, K, {self.spec.state_size}), got {tuple(objects.shape)}")
        N, T1, K = objects.shape[:3]
        classes = torch.as_tensor(classes, device=self.device).long()
        if classes.shape != (K,):
            raise ValueError(f"classes must be ({K},), got {tuple(classes.shape)}")
        self.spec.check_classes(classes)
        valid = (classes >= 0).expand(N, T1, K) if valid is None else torch.as_tensor(valid, device=self.device).bool()
        if valid.shape != (N, T1, K):
            raise ValueError(f"valid must be {(N, T1, K)}, got {tuple(valid.shape)}")
        states = self.core.standardize(objects)  # (N, T + 1, K, n, d)
        # one long sequence for the theta encoder, with an empty frame between trajectories so that no
        # transition spans two of them
        gap_states = torch.cat([states, states.new_zeros(N, 1, *states.shape[2:])], 1)
        gap_valid = torch.cat([valid, valid.new_zeros(N, 1, K)], 1)
        features = None
        if self.core.action_encoders:
            if actions is None:
                raise ValueError("this model's encoders read the actions (action_encoders): pass the trajectories' actions")
            features = self.spec.action_features(torch.as_tensor(actions, device=self.device))  # (N, T, A)
            if features.shape[:2] != (N, T1 - 1):
                raise ValueError(f"actions must be ({N}, {T1 - 1}, ...), got {tuple(features.shape)}")
        if self.core.latent_parameters:
            gap_actions = None if features is None else rearrange(  # a zero action into each gap frame
                torch.cat([features, features.new_zeros(N, 1, features.shape[-1])], 1), "n t a -> 1 (n t) a")
            theta, _ = self.core.infer_theta(
                rearrange(gap_states, "n t k a d -> 1 (n t) k a d"), classes[None], rearrange(gap_valid, "n t k -> 1 (n t) k"),
                actions=gap_actions)
        else:  # the ablation without latent parameters: the prior mean
            theta = states.new_zeros(1, K, self.core.theta_dim)
        batch_classes = classes.expand(N, K)
        encoding = self.core.encode_edges(states, batch_classes, valid, features)
        probs = torch.sigmoid(encoding.posterior_logits) * encoding.mask
        return SceneInference(theta[0], (encoding.posterior_logits > 0) & encoding.mask, probs)

    @torch.no_grad()
    def action_binding(
        self, objects: torch.Tensor, classes: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """``alpha^t`` along an observed trajectory: objects (T + 1, K, S), classes (K,), actions (T, ...),
        valid (T + 1, K) -> (T, K). Without a learned binding every valid object gets weight 1."""
        states = self.core.standardize(torch.as_tensor(objects, device=self.device).float())[None]
        classes = torch.as_tensor(classes, device=self.device)[None].long()
        self.spec.check_classes(classes)
        features = self.spec.action_features(torch.as_tensor(actions, device=self.device))[None]
        valid = torch.as_tensor(valid, device=self.device)[None].bool()
        return self.core.unroll(states, classes, valid, features, teacher_forcing=True).alpha[0]
