"""Step 2.2: dynamic interaction graph, interaction patterns and latent parameters, from a step-2.1 checkpoint."""

from __future__ import annotations

import dataclasses
from contextlib import nullcontext
from typing import Any

import torch
from einops import rearrange, repeat

from worldmodel.checkpoint import CORE_KEY, core_weights, read_core_checkpoint
from worldmodel.metrics import interaction_f1
from worldmodel.nn.interaction_model import InteractionUnroll, InteractionWorldModel
from worldmodel.nn.interactions import EdgeEncoding, bernoulli_kl
from worldmodel.nn.masks import expected_masks
from worldmodel.nn.model import object_transitions
from worldmodel.spec import DataSpec
from worldmodel.training.datamodule import TrajectoryBatch
from worldmodel.training.modules import WorldModelModule, check_positive

FIRST_DYNAMICS_LAYER = "dynamics.encode.0.weight"  # (n, inputs, hidden): grows by the context inputs
NEW_MODULES = ("patterns.", "edge_encoder.", "theta_encoder.", "pair_messages.")
EDGE_ESTIMATORS = ("counterfactual", "relaxed")
PRIOR_FITS = ("regression", "posterior")
EFFECT_MASKS = ("hard", "expected")


def edge_scores(encoding: EdgeEncoding, contacts: torch.Tensor) -> dict[str, torch.Tensor]:
    """Interaction-edge F1 of the hard posterior and prior edges of a window (both on the observed states)
    against the true ``contacts`` (B, T, K, K), and that of the all-ones graph for reference."""
    return {
        "edge_f1": interaction_f1(encoding.posterior_logits > 0, contacts, encoding.mask),
        "edge_f1_prior": interaction_f1(encoding.prior_logits > 0, contacts, encoding.mask),
        "edge_f1_all_ones": interaction_f1(encoding.mask, contacts, encoding.mask),
    }


def load_step21(path: str) -> dict[str, Any]:
    """The checkpoint dict of a step-2.1 world model; a clear ValueError for anything else."""
    checkpoint = read_core_checkpoint(path, "step-2.1")
    if not bool(checkpoint["state_dict"].get("core.binding_enabled", torch.tensor(False))):
        raise ValueError(f"init_from: {path} has no action binding (a step-1 checkpoint?); train step 2.1 first")
    return checkpoint


class InteractionLearning(WorldModelModule):
    """Step 2.2: learn the dynamic interaction graph (dNRI encoder), the interaction patterns, the latent parameter
    encoder and the theta masks; fine-tune the dynamics and reward predictors.

    Loss: state and reward prediction + ``theta_kl_weight`` KL of the latent parameters to N(0, I) +
    ``sparsity_weight`` times the expected edge count of the pattern and theta masks, plus the edge terms of the
    ``edge_estimator``:

    - ``"counterfactual"`` (default): the decoder learns from hard edges drawn from the posterior (uniform
      ones for the first ``edge_warmup`` steps). For every pair, ``edge_effects`` measures what switching the
      edge on rather than off changes in the receiver's loss, the other edges as drawn. The posterior logits
      are regressed onto the prior's plus ``-(effect + edge_weight)``, the exact per-edge optimum of the ELBO
      given the prior (so the posterior cannot turn its view of the future into a code for the receiver's next
      state), and the prior learns that optimum's edge probability by cross-entropy (``prior_fit``): the prior
      that maximises the ELBO given the posterior, so it learns the edges that pay on average from the past.
    - ``"relaxed"``: dNRI's Gumbel-sigmoid edges with the ELBO's ``kl_weight`` KL(posterior || prior) and a
      price of ``edge_weight`` per expected edge. With sparse contacts its edges switch off early: a relaxed
      sample's gradient tells an edge only the local slope of the loss, and the fresh interaction inputs first
      add noise (docs/experiments/2026-12-24-worldmodel-step22-edges.md).

    Every term is per valid object-step (the edge fits per valid pair), so the KL weight keeps the paper's
    balance with the prediction loss, while the sparsity weight, a per-edge price, is in the units of the
    step-1 one. The class template graphs and the action binding stay frozen.

    Args:
        data_spec: ``DataSpec`` dict of the multi-object data (linked by the CLI).
        init_from: step-2.1 checkpoint.
        edge_estimator: ``"counterfactual"`` or ``"relaxed"`` (above).
        edge_weight: price of an interaction edge in nats per object-step (with ``"relaxed"``: per expected
            active edge, ramped up with the KL). Our addition to the paper's loss: with a learned prior the KL
            puts no price on edges, and a decoder that reads the sender's position through the pattern masks
            can tell contacts apart by itself, so with every edge on it predicts as well and the edges mean
            nothing.
        edge_tau: nats per unit of prior logit (``"counterfactual"`` with ``prior_fit="regression"``); smaller
            makes the prior's edges surer.
        prior_fit: how the counterfactual prior learns: ``"posterior"`` (default), by the cross-entropy to the
            posterior goal's edge probability; ``"regression"``, by regression onto
            ``-(effect + edge_weight) / edge_tau``. An edge that changes nothing (its pattern closed, say) has
            the goal ``-edge_weight / edge_tau`` there (-0.3 at the defaults), a logit that the shared encoder's
            errors cross often; by cross-entropy it is driven down for good (without bound: should such an
            edge start to pay later, its prior recovers slowly).
        effect_masks: the pattern and theta masks under which ``edge_effects`` scores the edges: ``"expected"``
            (default), their probabilities, or ``"hard"``, the evaluation masks. Under hard masks an edge changes
            nothing once its pattern entry's logit dips below zero, so its edges switch off and the entry, which
            then gets no gradient but the sparsity's, closes for good.
        edge_warmup: optimiser steps of uniform random edges (``"counterfactual"``), so that the predictors learn
            to read the interaction inputs before any edge is judged by them.
        kl_weight: weight of the edge KL (paper: 0.9; ``"relaxed"`` only, the counterfactual fits log it).
        kl_warmup: optimiser steps over which the KL weights ramp up from 0. At full weight an informative
            posterior costs about the entropy of the contact rate in KL until the prior has learned to predict
            the contacts, more than the prediction gain of a weak interaction, so the edges would never start.
        theta_kl_weight: weight of the latent parameter KL. Off by default: at 1 the amortised theta collapses
            towards its prior mean before the predictors learn to read it. Without the KL theta still cannot
            code for the state it predicts when it is held out (``held_out_theta``).
        sparsity_weight: per-edge weight of the pattern and theta mask L1 (the paper's 0.2 is for a loss summed over
            a batch; per object-step it would price every interaction edge out of the model).
        sparsity_warmup: optimiser steps over which the sparsity weight ramps up from 0.
        reward_weight, likelihood, lr: as in the earlier steps.
        mask_lr: Adam learning rate of the pattern and theta mask logits; lower than in step 1, since the predictors
            must first learn to read the new inputs (at step 1's rate the patterns close before they do).
        theta_dim: size of each object's latent parameters.
        encoder_hidden, encoder_gru_hidden, theta_hidden: encoder widths.
        dynamic_edges, pattern_factorisation, latent_parameters: ``False`` for the ablations of
            ``InteractionWorldModel`` (every pair interacts; patterns fixed on; no theta).
        held_out_theta: theta of each step from the window's other transitions (``ThetaEncoder``), so that theta
            cannot carry the window's interaction kicks; ``False`` pools every transition.
        action_encoders: the edge and theta encoders also read each object's bound action (``InteractionWorldModel``):
            for scenes whose action chooses the interaction partner (pick-and-place stacking).
        pair_messages, message_hidden: learned messages of every pair (``InteractionWorldModel``) and their width.
        refine_templates: learn the class templates' state and action masks again here, from every edge on and
            outside the sparsity penalty. Single objects cannot show an edge whose effect needs another object: a
            lone stacking block always rests on the table, so in step 1 its height needs neither its own value
            nor the action, while a placed block lands at the height of the blocks under the place point and a
            block beneath another stays at its height. Under the penalty the height's action edge closed before
            the predictor had learned to read the action. ``False`` is the paper's (the templates stay as step 1
            left them).
    """

    def __init__(
        self,
        data_spec: dict,
        init_from: str,
        edge_estimator: str = "counterfactual",
        edge_weight: float = 0.03,
        edge_tau: float = 0.1,
        prior_fit: str = "posterior",
        edge_warmup: int = 300,
        effect_masks: str = "expected",
        kl_weight: float = 0.9,
        kl_warmup: int = 500,
        theta_kl_weight: float = 0.0,
        sparsity_weight: float = 0.005,
        sparsity_warmup: int = 500,
        reward_weight: float = 1.0,
        likelihood: str = "gaussian",
        lr: float = 1e-3,
        mask_lr: float = 3e-3,
        theta_dim: int = 1,
        encoder_hidden: int = 64,
        encoder_gru_hidden: int = 64,
        theta_hidden: int = 64,
        dynamic_edges: bool = True,
        pattern_factorisation: bool = True,
        latent_parameters: bool = True,
        held_out_theta: bool = True,
        action_encoders: bool = False,
        pair_messages: bool = False,
        message_hidden: int = 64,
        refine_templates: bool = False,
    ) -> None:
        super().__init__(reward_weight, lr, likelihood)
        self.save_hyperparameters()
        check_positive(mask_lr=mask_lr, theta_dim=theta_dim, encoder_hidden=encoder_hidden,
                       encoder_gru_hidden=encoder_gru_hidden, theta_hidden=theta_hidden)
        if min(kl_weight, theta_kl_weight, edge_weight, sparsity_weight) < 0:
            raise ValueError(
                f"loss weights must be non-negative, got {kl_weight}, {theta_kl_weight}, {edge_weight}, {sparsity_weight}"
            )
        if edge_estimator not in EDGE_ESTIMATORS:
            raise ValueError(f"edge_estimator must be one of {EDGE_ESTIMATORS}, got {edge_estimator!r}")
        if prior_fit not in PRIOR_FITS:
            raise ValueError(f"prior_fit must be one of {PRIOR_FITS}, got {prior_fit!r}")
        if effect_masks not in EFFECT_MASKS:
            raise ValueError(f"effect_masks must be one of {EFFECT_MASKS}, got {effect_masks!r}")
        if edge_tau <= 0:
            raise ValueError(f"edge_tau must be positive, got {edge_tau}")
        self.kl_weight, self.kl_warmup, self.theta_kl_weight = kl_weight, kl_warmup, theta_kl_weight
        self.edge_estimator, self.edge_weight, self.edge_tau, self.edge_warmup = edge_estimator, edge_weight, edge_tau, edge_warmup
        self.prior_fit, self.effect_masks = prior_fit, effect_masks
        self.sparsity_weight, self.sparsity_warmup, self.mask_lr = sparsity_weight, sparsity_warmup, mask_lr
        checkpoint = load_step21(init_from)
        previous = checkpoint[CORE_KEY]
        self.core_config = {
            **previous, "theta_dim": theta_dim, "encoder_hidden": encoder_hidden,
            "encoder_gru_hidden": encoder_gru_hidden, "theta_hidden": theta_hidden, "dynamic_edges": dynamic_edges,
            "pattern_factorisation": pattern_factorisation, "latent_parameters": latent_parameters,
            "held_out_theta": held_out_theta, "action_encoders": action_encoders, "pair_messages": pair_messages,
            "message_hidden": message_hidden,
        }
        self.core = InteractionWorldModel(**self.core_config)
        self.core.spec.compatible_with(DataSpec.from_dict(data_spec))
        self._load_previous(checkpoint["state_dict"], init_from)
        self.core.masks.freeze()
        for parameter in self.core.binding.parameters():
            parameter.requires_grad_(False)
        self.freeze_idle()
        templates = previous.get("template_factorisation", True)
        self.refine_templates = refine_templates and templates  # without class templates every edge is on
        if self.refine_templates:
            for mask in (self.core.masks.state, self.core.masks.action):
                mask.unfreeze(previous.get("init_logit", 2.0))
        if latent_parameters and not templates:
            self.core.masks.theta.fix(True)  # the ablation without class templates: theta reaches every attribute
        elif latent_parameters:
            self.core.masks.theta.unfreeze(previous.get("init_logit", 2.0))  # learned in this step, from dense

    def _load_previous(self, state_dict: dict[str, torch.Tensor], path: str) -> None:
        """Step-2.1 weights; the first dynamics layer keeps its step-2.1 weights for the old inputs and its fresh
        random ones for the new context inputs (zeros there would give the pattern masks no gradient at first,
        and the sparsity penalty would close them before the predictors learn to use the messages)."""
        weights = core_weights(state_dict)
        old = weights.get(FIRST_DYNAMICS_LAYER)
        new = self.core.state_dict()[FIRST_DYNAMICS_LAYER]
        if old is None or old.shape[0] != new.shape[0] or old.shape[2] != new.shape[2] or old.shape[1] >= new.shape[1]:
            raise ValueError(f"init_from: {path} does not match the model ({FIRST_DYNAMICS_LAYER})")
        grown = new.clone()
        grown[:, : old.shape[1]] = old
        weights[FIRST_DYNAMICS_LAYER] = grown
        missing, unexpected = self.core.load_state_dict(weights, strict=False)
        if unexpected or any(not key.startswith(NEW_MODULES) for key in missing):
            raise ValueError(f"init_from: {path} does not match the model (missing {missing}, unexpected {unexpected})")

    def mask_parameters(self) -> tuple[torch.nn.Parameter, ...]:
        refined = (self.core.masks.state, self.core.masks.action) if self.refine_templates else ()
        return tuple(mask.logits for mask in (self.core.patterns, self.core.masks.theta, *refined))

    @property
    def counterfactual(self) -> bool:
        """Whether this step trains its edges by their counterfactual effects (not without dynamic edges)."""
        return self.edge_estimator == "counterfactual" and self.core.dynamic_edges

    def context_theta(self, batch: TrajectoryBatch) -> dict[str, torch.Tensor]:
        """With a context episode in the batch (``SymbolicTrajectoryData(theta_context=True)``), the latent
        parameters inferred from it, ``{"theta": (B, K, D)}`` and their KL ``"theta_kl"`` (B, K); else empty. Another
        episode of the same objects holds their parameters but none of this window's contacts, so theta cannot
        stand in for the window's interactions."""
        if batch.context_objects is None or not self.core.latent_parameters:
            return {}
        if self.core.action_encoders:
            raise ValueError("theta_context: the context episode carries no actions, which the theta encoder of an "
                             "action_encoders model reads; drop data.init_args.theta_context")
        theta, kl = self.core.infer_theta(self.core.standardize(batch.context_objects), batch.classes, batch.context_valid)
        return {"theta": theta, "theta_kl": kl}

    def training_unroll(self, batch: TrajectoryBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, InteractionUnroll]:
        context = self.context_theta(batch)
        given = {"theta": context["theta"]} if context else {}
        replaced = {"theta_kl": context["theta_kl"]} if context else {}
        if self.counterfactual:
            states, actions = self.prepare(batch)
            encoding = self.core.encode_edges(states, batch.classes, batch.valid, actions)
            odds = torch.sigmoid(encoding.posterior_logits.detach()) if self.global_step >= self.edge_warmup else 0.5
            edges = (torch.rand_like(encoding.posterior_logits) < odds) & encoding.mask  # (B, T, K, K)
            given["edges"] = edges.to(states.dtype)
            replaced.update(encoding=encoding, edge_kl=encoding.kl)
        state_loss, reward_loss, per_step, out = self.prediction_losses(batch, **given)
        return state_loss, reward_loss, per_step, dataclasses.replace(out, **replaced)

    @torch.no_grad()
    def edge_effects(self, batch: TrajectoryBatch, edges: torch.Tensor, theta: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, T, K, K) [sender, receiver]: the receiver's one-step loss (nats) with the edge ``j -> i`` on minus
        with it off, the other edges as in ``edges`` (B, T, K, K), under ``theta`` (B, [T,] K, D), in evaluation mode;
        zero outside ``mask``. A receiver's loss depends on its own incoming edges only, so one teacher-forced
        unroll per sender slot, with that slot's outgoing edges flipped, scores all its pairs at once."""
        states, actions = self.prepare(batch)
        K = edges.shape[-1]
        flip = torch.eye(K, dtype=torch.bool, device=edges.device)[:, None, None, :, None]  # (K variants, 1, 1, K, 1)
        variants = torch.cat([edges[None], torch.where(flip, 1 - edges, edges) * mask])  # (K + 1, B, T, K, K)
        tile = lambda x: repeat(x, "b ... -> (v b) ...", v=K + 1)  # noqa: E731
        training = self.core.training
        self.core.eval()
        try:
            with expected_masks(self.core) if self.effect_masks == "expected" else nullcontext():
                out = self.core.unroll(tile(states), tile(batch.classes), tile(batch.valid), tile(actions), True,
                                       theta=tile(theta), edges=rearrange(variants, "v b ... -> (v b) ..."))
        finally:
            self.core.train(training)
        terms = rearrange(self.state_terms(out.states, tile(states), tile(batch.classes)), "(v b) t i -> v b t i", v=K + 1)
        change = rearrange(terms[1:] - terms[:1], "j b t i -> b t j i")  # flipped minus as drawn
        return change * (1 - 2 * edges) * mask

    def edge_loss(self, batch: TrajectoryBatch, out: InteractionUnroll, count: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The edge terms of the loss (see the class docstring) and their logs."""
        encoding, steps = out.encoding, object_transitions(batch.valid).to(out.states.dtype)
        probs = torch.sigmoid(encoding.posterior_logits) * encoding.mask  # (B, T, K, K)
        expected_edges = (probs.sum(-2) * steps).sum() / count  # into an object at a step
        edge_kl = (out.edge_kl * steps).sum() / count
        logs = {"train/edge_kl": edge_kl, "train/expected_edges": expected_edges}
        if not self.counterfactual:
            return self.ramp(self.kl_warmup) * (self.kl_weight * edge_kl + self.edge_weight * expected_edges), logs
        cost = self.edge_effects(batch, out.edges, out.theta.detach(), encoding.mask) + self.edge_weight  # (B, T, K, K)
        posterior_goal = encoding.prior_logits.detach() - cost
        if self.prior_fit == "posterior":  # KL(q* || p) in p, q* = the posterior goal: the cross-entropy's gradient
            prior_term = bernoulli_kl(posterior_goal, encoding.prior_logits)
        else:
            prior_term = (encoding.prior_logits + cost / self.edge_tau) ** 2
        fit = prior_term + (encoding.posterior_logits - posterior_goal) ** 2
        logs["train/edge_fit"] = (fit * encoding.mask).sum() / encoding.mask.sum().clamp_min(1)
        return logs["train/edge_fit"], logs

    def configure_gradient_clipping(
        self, optimizer: torch.optim.Optimizer, gradient_clip_val: float | None = None, gradient_clip_algorithm: str | None = None
    ) -> None:
        """With counterfactual edges, clip the edge encoder's gradient norm apart from the rest's: the edge fits
        alone train the encoder, and their gradient, in logit units, would take over one shared clipped norm
        and starve the pattern masks."""
        if not self.counterfactual or not gradient_clip_val or gradient_clip_algorithm not in (None, "norm"):
            return super().configure_gradient_clipping(optimizer, gradient_clip_val, gradient_clip_algorithm)
        encoder = {id(p) for p in self.core.edge_encoder.parameters()}
        groups = [[], []]
        for group in optimizer.param_groups:
            for p in group["params"]:
                if p.grad is not None:
                    groups[id(p) in encoder].append(p)
        for params in groups:
            torch.nn.utils.clip_grad_norm_(params, gradient_clip_val)

    def extra_loss(self, batch: TrajectoryBatch, out: InteractionUnroll) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        count = object_transitions(batch.valid).sum().clamp_min(1)
        edge_terms, logs = self.edge_loss(batch, out, count)
        theta_kl = out.theta_kl.sum() / count
        sparsity = self.core.patterns.l1() + self.core.masks.theta.l1()
        extra = (
            edge_terms + self.ramp(self.kl_warmup) * self.theta_kl_weight * theta_kl
            + self.ramp(self.sparsity_warmup) * self.sparsity_weight * sparsity
        )
        return extra, {**logs, "train/theta_kl": theta_kl, "train/sparsity": sparsity}

    def evaluate(self, batch: TrajectoryBatch, stage: str) -> InteractionUnroll:
        out = super().evaluate(batch, stage)
        if batch.contacts is not None:
            scores = edge_scores(out.encoding, batch.contacts)
            self.log_dict({f"{stage}/{k}": v for k, v in scores.items()}, batch_size=len(batch.rewards), sync_dist=True)
        return out

    def on_validation_epoch_end(self) -> None:
        super().on_validation_epoch_end()
        self.log("graph/pattern_edges", self.core.patterns.hard().sum())
