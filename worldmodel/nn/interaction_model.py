"""Factored dynamics with object interactions and latent parameters (paper Section 3.2.2, Step 2.2).

Attribute ``l`` of object ``i`` additionally receives, through the ``context`` input of ``FactoredWorldModel``:

- the messages ``sum_{j in class c} e^t_{j->i} G_{C(i),c}[l, :] * o_j^t`` of the objects with an active edge
  into ``i``, one slot per sender class ``c`` (the interaction pattern masks ``G``, one ``n x n`` matrix per
  ordered pair of classes). An edge of the pattern graph of ``c -> C(i)`` is a parent of its own, so a sum over
  the senders of every class would hide which class's pattern and weights a message came through (on the
  seed-0 benchmark world, validation edge F1 stayed near 0.6 for 1500 steps with one slot; with a slot per
  class it reached 0.68 by step 500, and held-out F1 0.77 after 1500), and
- ``C(i).G_{theta -> s_l} * theta_i``, the object's latent parameters behind its class's theta mask.

The edges ``e^t`` come from ``DynamicGraphEncoder`` (posterior with the true future, prior on the fly in open
loop); ``theta_i`` is amortised from the object's own transitions over the window, so a new object needs no
optimisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import nn

from worldmodel.graphs import DAFTGraphs, InteractionPatternGraph
from worldmodel.nn.class_graphs import TemplateSample
from worldmodel.nn.interactions import DynamicGraphEncoder, EdgeEncoding, sample_edges, transition_pairs
from worldmodel.nn.layers import mlp
from worldmodel.nn.masks import FIXED_LOGIT, BernoulliMask
from worldmodel.nn.model import FactoredWorldModel, Memory, Unroll, object_transitions


@dataclass(frozen=True)
class InteractionUnroll(Unroll):
    """``Unroll`` with the interaction edges and latent parameters that produced it."""

    edges: torch.Tensor  # (B, T, K, K) [sample, step, sender, receiver] edges used
    edge_kl: torch.Tensor  # (B, T, K) KL(posterior || prior) into each receiver (zero without a posterior)
    theta: torch.Tensor  # (B, K, D) latent parameters used; (B, T, K, D) per step in training
    theta_kl: torch.Tensor  # (B, K) KL(q(theta_i) || N(0, I)) (zero when theta was given)
    encoding: EdgeEncoding | None  # prior and posterior logits when the window was encoded


def following(x: torch.Tensor) -> torch.Tensor:
    """``x[:, t + 1]`` at every step ``t`` of the time axis 1, zero after the last."""
    return torch.cat([x[:, 1:], torch.zeros_like(x[:, :1])], dim=1)


class ThetaEncoder(nn.Module):
    """Amortised ``q(theta_i | o_i^{0:T})``: an MLP on each transition ``[o^t, o^{t+1} - o^t, class]``, averaged
    over the object's valid transitions, then a Gaussian head.

    With ``held_out`` there is one estimate per transition ``t``, averaged over the other transitions but the
    two that hold ``o^{t+1}`` (``t`` and ``t + 1``), for training: an estimate that saw ``o^{t+1}`` can carry
    the window's interaction kicks, which then need no edges. (Held out for the Markov predictors, the default:
    with ``recurrent`` ones the memory carries earlier steps' theta, which saw ``o^{t+1}``.)"""

    def __init__(self, object_features: int, class_features: int, theta_dim: int, hidden: int = 64,
                 step_features: int = 0) -> None:
        super().__init__()
        self.transition = nn.Sequential(
            nn.Linear(2 * object_features + class_features + step_features, hidden), nn.ELU(),
            nn.Linear(hidden, hidden), nn.ELU()
        )
        self.head = nn.Linear(hidden, 2 * theta_dim)

    def forward(
        self, states: torch.Tensor, onehot: torch.Tensor, valid: torch.Tensor, held_out: bool = False,
        step_inputs: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``states`` (B, T + 1, K, F), ``onehot`` (B, K, k), ``valid`` (B, T + 1, K), ``step_inputs`` (B, T, K, E)
        per transition (the bound action, with ``action_encoders``) -> mean, log-var (B, K, D), or (B, T, K, D)
        with ``held_out``."""
        steps = states.shape[1] - 1
        parts = [states[:, :-1], states[:, 1:] - states[:, :-1], repeat(onehot, "b k c -> b t k c", t=steps)]
        inputs = torch.cat(parts if step_inputs is None else [*parts, step_inputs], dim=-1)
        weight = object_transitions(valid).to(states.dtype)[..., None]  # (B, T, K, 1)
        features = self.transition(inputs) * weight  # (B, T, K, H)
        total, count = features.sum(1, keepdim=True), weight.sum(1, keepdim=True)
        if not held_out:
            mean, log_var = self.head(total[:, 0] / count[:, 0].clamp_min(1)).chunk(2, dim=-1)  # (B, K, D)
            return mean, log_var
        left = count - weight - following(weight)  # (B, T, K, 1) transitions but t and t + 1
        mean, log_var = self.head((total - features - following(features)) / left.clamp_min(1)).chunk(2, dim=-1)
        evidence = (left > 0).to(mean.dtype)  # with nothing left, the prior N(0, I)
        return mean * evidence, log_var * evidence


class PairMessages(nn.Module):
    """dNRI-style messages: for every pair (sender ``j``, receiver ``i``) and target attribute ``l``, an MLP on
    ``G_{C(i),C(j)}[l, :] * o_j``, ``C(i).G_{a -> s_l} * [alpha_i a, alpha_i]``, ``l`` and both classes, of the
    size of the linear message (``n d``), so the rest of the model is the same with either. The MLP adds to the
    linear message and starts at zero: a random message is noise to the receiver, so its edges would switch off
    before the MLP learned anything (on line stacking every edge did), while the linear one starts as in step 2.2
    without pair messages."""

    def __init__(self, num_attributes: int, attribute_dim: int, num_classes: int, bound_size: int, hidden: int) -> None:
        super().__init__()
        n, d, k = num_attributes, attribute_dim, num_classes
        self.net = mlp(n * d + bound_size + n + 2 * k, hidden, hidden, n * d, activation=nn.ELU)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(
        self,
        states: torch.Tensor,  # (B, K, n, d)
        onehot: torch.Tensor,  # (B, K, k) class one-hots
        pattern: torch.Tensor,  # (B, K receiver, K sender, n, n) each pair's pattern mask
        bound: torch.Tensor,  # (B, K, n, A + 1) each receiver's bound action behind its action mask
    ) -> torch.Tensor:
        """(B, K receiver, K sender, n, n d) the message of every pair into every attribute."""
        B, K, n = states.shape[:3]
        sender = rearrange(torch.einsum("bijls,bjsd->bijlsd", pattern, states), "b i j l s d -> b i j l (s d)")
        target = torch.eye(n, dtype=states.dtype, device=states.device).expand(B, K, K, n, n)
        inputs = [sender, repeat(bound, "b i l a -> b i j l a", j=K), target,
                  repeat(onehot, "b j c -> b i j l c", i=K, l=n), repeat(onehot, "b i c -> b i j l c", j=K, l=n)]
        return sender + self.net(torch.cat(inputs, dim=-1))


class InteractionWorldModel(FactoredWorldModel):
    """``FactoredWorldModel`` with dynamic interactions, interaction patterns and latent parameters.

    Args:
        spec and the ``FactoredWorldModel`` options: as there (``context_dim`` is set from the sizes here).
        theta_dim: size of each object's latent parameters.
        encoder_hidden, encoder_gru_hidden: widths of the dNRI encoder.
        theta_hidden: width of the latent parameter encoder.
        dynamic_edges, pattern_factorisation, latent_parameters: ``False`` for the ablations (paper Fig. 3D)
            where every pair of objects always interacts, the interaction patterns are fixed on (each attribute
            sees every attribute of an interacting object), and objects have no latent parameters.
        held_out_theta: in training, theta per step from the window's other transitions (``ThetaEncoder``);
            ``False`` pools the whole window, the state each step predicts included.
        action_encoders: the edge and theta encoders also see each object's bound action (``alpha_i a``, and
            ``alpha_i``). In the paper they see the states alone, which cannot tell a pick-and-place scene's
            interactions: the block a placed block lands on is the one beneath the place point, known from the
            action before the move, and how far short of the place point a block lands (its mass) is known only
            against the action. ``False`` is the paper's version.
        pair_messages: each message is a learned function of the pair, as in dNRI's decoder: an MLP on the
            sender's attributes behind the pattern mask, the receiver's bound action behind its class template's
            action mask, and the classes (``PairMessages``). With ``False`` (the paper's decoder input, the default)
            a message is the sender's masked attributes themselves, summed over the senders of a class, and a
            receiver cannot tell from that sum which sender lies where its action puts it: a placed block lands
            at the height of the blocks under the place point, a comparison of each sender with the action.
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
        recurrent: bool = False,
        template_factorisation: bool = True,
        theta_dim: int = 1,
        encoder_hidden: int = 64,
        encoder_gru_hidden: int = 64,
        theta_hidden: int = 64,
        dynamic_edges: bool = True,
        pattern_factorisation: bool = True,
        latent_parameters: bool = True,
        held_out_theta: bool = True,
        residual: bool = False,
        self_edges: bool = False,
        action_encoders: bool = False,
        pair_messages: bool = False,
        message_hidden: int = 64,
    ) -> None:
        n, d, k = len(spec["attribute_names"]), spec["attribute_dim"], len(spec["class_names"])
        if theta_dim < 1:
            raise ValueError(f"theta_dim must be at least 1, got {theta_dim}")
        super().__init__(
            spec, mlp_hidden, gru_hidden, binding_hidden, key_dim, init_logit, tau, straight_through,
            context_dim=k * n * d + theta_dim, recurrent=recurrent, template_factorisation=template_factorisation,
            residual=residual, self_edges=self_edges,
        )
        k = self.spec.num_classes
        self.theta_dim = theta_dim
        self.dynamic_edges, self.latent_parameters, self.held_out_theta = dynamic_edges, latent_parameters, held_out_theta
        # [receiver class, sender class, target attribute, source attribute]
        self.patterns = BernoulliMask((k, k, n, n), init_logit, tau, straight_through)
        present = self.spec.presence()  # a pattern edge joins a receiver attribute to a sender attribute that exist
        self.patterns.keep_off(~(present[:, None, :, None] & present[None, :, None, :]))
        if not pattern_factorisation:
            self.patterns.fix(True)
        if not latent_parameters:
            self.masks.theta.fix(False)
        self.action_encoders = action_encoders
        bound = self.spec.action_size + 1 if action_encoders else 0  # alpha_i a and alpha_i
        self.edge_encoder = DynamicGraphEncoder(n * d + k + bound, encoder_hidden, encoder_gru_hidden)
        self.theta_encoder = ThetaEncoder(n * d, k, theta_dim, theta_hidden, step_features=bound)
        self.pair_messages = PairMessages(n, d, k, self.spec.action_size + 1, message_hidden) if pair_messages else None

    def bound_actions(self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor,
                      actions: torch.Tensor | None) -> torch.Tensor | None:
        """The encoders' action input (``action_inputs``); None without ``action_encoders``."""
        return self.action_inputs(states, classes, valid, actions) if self.action_encoders else None

    def action_inputs(self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor,
                      actions: torch.Tensor | None) -> torch.Tensor:
        """Each object's bound action in each transition, ``[alpha_i a, alpha_i]`` (B, T, K, A + 1), from states
        (B, >= T, K, n, d), valid (B, >= T, K) and action features (B, T, A). The binding's weights are detached: it
        learns from the predictions alone, as in step 2.1."""
        if actions is None:
            raise ValueError("this model's edge and theta encoders read the actions (action_encoders): pass them")
        B, T = actions.shape[:2]
        onehot = repeat(self.onehot(classes, states.dtype), "b k c -> (b t) k c", t=T)
        alpha, _ = self.bind(rearrange(states[:, :T], "b t k n d -> (b t) k n d"), onehot,
                             rearrange(valid[:, :T], "b t k -> (b t) k"), rearrange(actions, "b t a -> (b t) a"))
        alpha = rearrange(alpha.detach(), "(b t) k -> b t k 1", b=B)
        return torch.cat([alpha * actions[:, :, None, :], alpha], dim=-1)

    def object_inputs(self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Encoder input of every object: states (..., K, n, d), classes (B, K), valid (..., K) -> (..., K, n d + k)."""
        onehot = self.onehot(classes, states.dtype)
        if states.dim() == 5:
            onehot = repeat(onehot, "b k c -> b t k c", t=states.shape[1])
        flat = rearrange(states, "... k n d -> ... k (n d)")
        return torch.cat([flat, onehot], dim=-1) * valid[..., None]

    def encode_edges(self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor,
                     actions: torch.Tensor | None = None) -> EdgeEncoding:
        """Prior and posterior edges of a window: states (B, T + 1, K, n, d), classes (B, K), valid (B, T + 1, K),
        action features (B, T, A) (read with ``action_encoders``). Without dynamic edges (ablation) every pair that
        can interact is on, in both."""
        if self.dynamic_edges:
            inputs = self.object_inputs(states, classes, valid)  # (B, T + 1, K, F)
            bound = self.bound_actions(states, classes, valid, actions)
            if bound is not None:  # the last frame starts no transition: no action
                inputs = torch.cat([inputs, F.pad(bound, (0, 0, 0, 0, 0, 1))], dim=-1)
            return self.edge_encoder(inputs, valid)
        mask = transition_pairs(valid)
        on = torch.where(mask, FIXED_LOGIT, -FIXED_LOGIT).to(states.dtype)
        return EdgeEncoding(on, on, mask, states.new_zeros(mask.shape[:3]))

    def infer_theta(
        self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor, held_out: bool = False,
        actions: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(theta (B, K, D), KL (B, K))`` from a window (action features (B, T, A), read with
        ``action_encoders``): a sample in training, the mean in evaluation. With ``held_out``, theta (B, T, K, D)
        per transition, each from the others (``ThetaEncoder``), and their mean KL."""
        onehot = self.onehot(classes, states.dtype)
        steps = None if actions is None else actions[:, : states.shape[1] - 1]
        bound = self.bound_actions(states, classes, valid, steps)
        mean, log_var = self.theta_encoder(rearrange(states, "b t k n d -> b t k (n d)"), onehot, valid, held_out, bound)
        theta = mean + torch.randn_like(mean) * torch.exp(0.5 * log_var) if self.training else mean
        kl = 0.5 * (mean**2 + log_var.exp() - log_var - 1).sum(-1)  # (B, K) or (B, T, K)
        present = valid.any(1)  # (B, K)
        if held_out:
            weight = object_transitions(valid).to(kl.dtype)
            kl = (kl * weight).sum(1) / weight.sum(1).clamp_min(1)  # zero for absent objects
            return theta * present[:, None, :, None], kl
        return theta * present[..., None], kl * present

    def context(
        self,
        states: torch.Tensor,  # (B, K, n, d)
        classes: torch.Tensor,  # (B, K)
        edges: torch.Tensor,  # (B, K, K) [sender, receiver]
        theta: torch.Tensor,  # (B, K, D)
        patterns: torch.Tensor,  # (B, k, k, n, n) sampled pattern masks
        masks: TemplateSample,  # each object's class template masks (theta; action with pair messages)
        bound: torch.Tensor | None = None,  # (B, K, A + 1) each object's bound action, with pair messages
    ) -> torch.Tensor:
        """The ``context`` input of ``step``: interaction messages per sender class and gated theta, (B, K, n, k n d + D)."""
        c = classes.clamp_min(0)
        rows = torch.arange(c.shape[0], device=c.device)[:, None, None]
        pattern = patterns[rows, c[:, :, None], c[:, None, :]]  # (B, K receiver, K sender, n, n)
        senders = self.onehot(classes, states.dtype)  # (B, K, k)
        if self.pair_messages is None:
            messages = torch.einsum("bji,bijls,bjsd,bjc->bilcsd", edges, pattern, states, senders)  # (B, K, n, k, n, d)
            messages = rearrange(messages, "b i l c s d -> b i l (c s d)")
        else:
            pairs = self.pair_messages(states, senders, pattern, masks.action[..., None] * bound[:, :, None, :])
            messages = rearrange(torch.einsum("bji,bijlm,bjc->bilcm", edges, pairs, senders), "b i l c m -> b i l (c m)")
        gated_theta = masks.theta[..., None] * theta[:, :, None, :]  # (B, K, n, D)
        return torch.cat([messages, gated_theta], dim=-1)

    def unroll(
        self,
        states: torch.Tensor,  # (B, T + 1, K, n, d) with teacher forcing, else (B, S, K, n, d), S >= 1
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, T + 1, K) or (B, K)
        actions: torch.Tensor,  # (B, T, A)
        teacher_forcing: bool = True,
        theta: torch.Tensor | None = None,  # (B, K, D) given latent parameters, or (B, T, K, D) per step
        edges: torch.Tensor | None = None,  # (B, T, K, K) given interaction edges
    ) -> InteractionUnroll:
        """Predict ``T`` steps like ``FactoredWorldModel.unroll``, with interactions and latent parameters.

        Edges: the given ones; else the posterior of the window with teacher forcing (it needs all ``T + 1``
        states); else the prior, run on the model's own predictions. Theta: the given one; else inferred from
        the observed states when there are at least two frames (with ``held_out_theta``, in training with teacher
        forcing, per step from the other transitions: ``ThetaEncoder``); else zero (the prior mean).
        """
        B, T, K, valid = self.check_unroll(states, valid, actions, teacher_forcing)
        if edges is not None and edges.shape != (B, T, K, K):
            raise ValueError(f"edges must have shape {(B, T, K, K)}, got {tuple(edges.shape)}")
        observed = states.shape[1]
        theta_kl = states.new_zeros(B, K)
        if theta is None and observed > 1 and self.latent_parameters:
            held_out = self.held_out_theta and self.training and teacher_forcing
            theta, theta_kl = self.infer_theta(states, classes, valid[:, :observed], held_out, actions)
        elif theta is None:
            theta = states.new_zeros(B, K, self.theta_dim)
        elif theta.shape not in ((B, K, self.theta_dim), (B, T, K, self.theta_dim)):
            raise ValueError(f"theta must have shape {(B, K, self.theta_dim)} or {(B, T, K, self.theta_dim)}, got {tuple(theta.shape)}")
        encoding = (self.encode_edges(states[:, : T + 1], classes, valid, actions)
                    if edges is None and teacher_forcing else None)
        if edges is None and not self.dynamic_edges:  # ablation: every pair that can interact does
            edges = transition_pairs(valid).to(states.dtype)
        elif edges is None and encoding is not None:
            edges = sample_edges(encoding.posterior_logits, encoding.mask, self.training)
        masks, patterns = self.masks(B).per_object(classes.clamp_min(0)), self.patterns(B)
        used, prior_h = [], None

        def context_at(t: int, current: torch.Tensor) -> torch.Tensor:
            nonlocal prior_h
            given = None if edges is None else edges[:, t]
            step_theta = theta[:, t] if theta.dim() == 4 else theta
            context, step_edges, prior_h = self.step_context(
                current, classes, valid[:, t : t + 2], actions[:, t], step_theta, patterns, masks, given, prior_h)
            used.append(step_edges)
            return context

        predicted = self.roll(states, classes, valid, actions, teacher_forcing, masks, context_at)
        edge_kl = states.new_zeros(B, T, K) if encoding is None else encoding.kl
        out = InteractionUnroll(*predicted, torch.stack(used, 1), edge_kl, theta, theta_kl, encoding)
        out.check_shapes(B, T, K)
        return out

    def step_context(
        self,
        current: torch.Tensor,  # (B, K, n, d)
        classes: torch.Tensor,  # (B, K)
        valid: torch.Tensor,  # (B, 2, K) at t and t + 1
        action: torch.Tensor,  # (B, A) features
        theta: torch.Tensor,  # (B, K, D)
        patterns: torch.Tensor,  # (B, k, k, n, n)
        masks: TemplateSample,
        edges: torch.Tensor | None,  # (B, K, K) given edges, or None for the prior
        prior_h: torch.Tensor | None,  # the prior's GRU state, None at the first step
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """One step's ``(context, edges (B, K, K), prior state)``: with no given edges, the prior's, on ``current``."""
        bound = None  # (B, K, A + 1), read by the prior with action encoders and by pair messages
        if self.pair_messages is not None or (edges is None and self.action_encoders):
            bound = self.action_inputs(current[:, None], classes, valid[:, :1], action[:, None])[:, 0]
        if edges is None:  # open loop: the prior, on the model's own predictions
            inputs = self.object_inputs(current, classes, valid[:, 0])  # (B, K, F)
            if self.action_encoders:
                inputs = torch.cat([inputs, bound], dim=-1)
            logits, prior_h = self.edge_encoder.prior_step(inputs, valid[:, 0], prior_h)
            edges = sample_edges(logits, transition_pairs(valid)[:, 0], self.training)
        return self.context(current, classes, edges, theta, patterns, masks, bound), edges, prior_h

    def transition(
        self, states: torch.Tensor, classes: torch.Tensor, valid: torch.Tensor, action: torch.Tensor,
        memory: Memory, theta: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, Memory]:
        """One closed-loop step (``FactoredWorldModel.transition``) with the prior's edges, carried in ``memory``,
        and ``theta`` (B, K, D) (default the prior mean 0)."""
        B, K = classes.shape
        theta = states.new_zeros(B, K, self.theta_dim) if theta is None else theta
        masks, patterns = self.masks(B).per_object(classes.clamp_min(0)), self.patterns(B)
        both = repeat(valid, "b k -> b t k", t=2)
        edges = None if self.dynamic_edges else transition_pairs(both)[:, 0].to(states.dtype)
        context, _, prior = self.step_context(states, classes, both, action, theta, patterns, masks, edges, memory.prior)
        next_states, reward, _, hidden = self.step(states, classes, valid, action, memory.hidden, masks, context)
        return next_states, reward, Memory(hidden, prior)

    def graphs(self) -> DAFTGraphs:
        """The hard class template graphs (with their theta edges) and the interaction pattern graphs of every
        ordered pair of classes that has an edge."""
        hard = self.patterns.hard().detach().cpu().bool().numpy()  # (k, k, n, n)
        names = self.spec.class_names
        patterns = tuple(
            InteractionPatternGraph(names[sender], names[receiver], self.spec.attribute_names, hard[receiver, sender])
            for receiver in range(len(names))
            for sender in range(len(names))
            if hard[receiver, sender].any()
        )
        return DAFTGraphs(super().graphs().class_templates, patterns)
