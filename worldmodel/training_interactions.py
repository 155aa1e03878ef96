"""Step 2.2: dynamic interaction graph, interaction patterns and latent parameters, from a step-2.1 checkpoint."""

from __future__ import annotations

from typing import Any

import torch

from worldmodel.datamodule import TrajectoryBatch
from worldmodel.interaction_model import InteractionUnroll, InteractionWorldModel
from worldmodel.interactions import EdgeEncoding
from worldmodel.metrics import interaction_f1
from worldmodel.model import object_transitions
from worldmodel.spec import DataSpec
from worldmodel.training import CORE_KEY, WorldModelModule, core_weights, read_core_checkpoint

FIRST_DYNAMICS_LAYER = "dynamics.encode.0.weight"  # (n, inputs, hidden): grows by the context inputs
NEW_MODULES = ("patterns.", "edge_encoder.", "theta_encoder.")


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

    Loss: state and reward prediction + ``kl_weight`` KL(posterior || prior) of the edges + ``theta_kl_weight``
    KL of the latent parameters to N(0, I) + ``edge_weight`` times the expected number of interaction edges +
    ``sparsity_weight`` times the expected edge count of the pattern and theta masks. Every term is per valid
    object-step (KLs and edges summed over an object's incoming edges, its theta KL spread over the steps of the
    window), so the KL weight keeps the paper's balance with the prediction loss, while the sparsity weight, a
    per-edge price, is in the units of the step-1 one.
    The class template graphs and the action binding stay frozen.

    Args:
        data_spec: ``DataSpec`` dict of the multi-object data (linked by the CLI).
        init_from: step-2.1 checkpoint.
        kl_weight: weight of the edge KL (paper: 0.9).
        kl_warmup: optimiser steps over which the KL weights ramp up from 0. At full weight an informative
            posterior costs about the entropy of the contact rate in KL until the prior has learned to predict
            the contacts, more than the prediction gain of a weak interaction, so the edges would never start.
        theta_kl_weight: weight of the latent parameter KL.
        edge_weight: price of an interaction edge, per expected active edge (posterior probability) into an
            object at a step, ramped up with the KL. Our addition to the paper's loss: with a learned prior the
            KL puts no price on edges, and a decoder that reads the sender's position through the pattern
            masks can tell contacts apart by itself, so with every edge on it predicts as well and the edges
            mean nothing (F1 of the all-ones graph in every synthetic run without it).
        sparsity_weight: per-edge weight of the pattern and theta mask L1 (the paper's 0.2 is for a loss summed over
            a batch; per object-step it would price every interaction edge out of the model).
        sparsity_warmup: optimiser steps over which the sparsity weight ramps up from 0.
        reward_weight, likelihood, lr: as in the earlier steps.
        mask_lr: Adam learning rate of the pattern and theta mask logits; lower than in step 1, since the predictors
            must first learn to read the new inputs (at 2e-2 every pattern closed within 200 steps).
        theta_dim: size of each object's latent parameters.
        encoder_hidden, encoder_gru_hidden, theta_hidden: encoder widths.
        dynamic_edges, pattern_factorisation, latent_parameters: ``False`` for the ablations of
            ``InteractionWorldModel`` (every pair interacts; patterns fixed on; no theta).
    """

    def __init__(
        self,
        data_spec: dict,
        init_from: str,
        kl_weight: float = 0.9,
        kl_warmup: int = 500,
        theta_kl_weight: float = 1.0,
        edge_weight: float = 0.03,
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
    ) -> None:
        super().__init__(reward_weight, lr, likelihood)
        self.save_hyperparameters()
        if min(kl_weight, theta_kl_weight, edge_weight, sparsity_weight) < 0:
            raise ValueError(
                f"loss weights must be non-negative, got {kl_weight}, {theta_kl_weight}, {edge_weight}, {sparsity_weight}"
            )
        self.kl_weight, self.kl_warmup, self.theta_kl_weight = kl_weight, kl_warmup, theta_kl_weight
        self.edge_weight = edge_weight
        self.sparsity_weight, self.sparsity_warmup, self.mask_lr = sparsity_weight, sparsity_warmup, mask_lr
        checkpoint = load_step21(init_from)
        previous = checkpoint[CORE_KEY]
        self.core_config = {
            **previous, "theta_dim": theta_dim, "encoder_hidden": encoder_hidden,
            "encoder_gru_hidden": encoder_gru_hidden, "theta_hidden": theta_hidden, "dynamic_edges": dynamic_edges,
            "pattern_factorisation": pattern_factorisation, "latent_parameters": latent_parameters,
        }
        self.core = InteractionWorldModel(**self.core_config)
        self.core.spec.compatible_with(DataSpec.from_dict(data_spec))
        self._load_previous(checkpoint["state_dict"], init_from)
        self.core.masks.freeze()
        for parameter in self.core.binding.parameters():
            parameter.requires_grad_(False)
        if latent_parameters and not previous.get("template_factorisation", True):
            self.core.masks.theta.fix(True)  # the ablation without class templates: theta reaches every attribute
        elif latent_parameters:
            theta = self.core.masks.theta  # learned in this step, from a dense start
            theta.frozen.fill_(False)
            with torch.no_grad():
                theta.logits.fill_(previous.get("init_logit", 2.0))
            theta.logits.requires_grad_(True)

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
        return self.core.patterns.logits, self.core.masks.theta.logits

    def extra_loss(self, batch: TrajectoryBatch, out: InteractionUnroll) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        steps = object_transitions(batch.valid).to(out.states.dtype)  # (B, T, K)
        count = steps.sum().clamp_min(1)
        edge_kl = (out.edge_kl * steps).sum() / count
        theta_kl = out.theta_kl.sum() / count
        probs = torch.sigmoid(out.encoding.posterior_logits) * out.encoding.mask  # (B, T, K, K)
        expected_edges = (probs.sum(-2) * steps).sum() / count  # into an object at a step
        sparsity = self.core.patterns.l1() + self.core.masks.theta.l1()
        kl_ramp = self.ramp(self.kl_warmup)
        extra = (
            kl_ramp * (self.kl_weight * edge_kl + self.theta_kl_weight * theta_kl + self.edge_weight * expected_edges)
            + self.ramp(self.sparsity_warmup) * self.sparsity_weight * sparsity
        )
        return extra, {
            "train/edge_kl": edge_kl, "train/theta_kl": theta_kl, "train/sparsity": sparsity,
            "train/expected_edges": expected_edges,
        }

    def evaluate(self, batch: TrajectoryBatch, stage: str) -> InteractionUnroll:
        out = super().evaluate(batch, stage)
        if batch.contacts is not None:
            scores = edge_scores(out.encoding, batch.contacts)
            self.log_dict({f"{stage}/{k}": v for k, v in scores.items()}, batch_size=len(batch.rewards))
        return out

    def on_validation_epoch_end(self) -> None:
        super().on_validation_epoch_end()
        self.log("graph/pattern_edges", self.core.patterns.hard().sum())
