"""LightningModules of the world-model training steps: class learning (1) and action binding (2.1)."""

from __future__ import annotations

import warnings
from typing import Any

import lightning as L
import torch

from data.errors import UserError
from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY, core_weights, read_core_checkpoint
from worldmodel.graphs import DAFTGraphs
from worldmodel.metrics import binding_accuracy, graphs_recovery, open_loop_error
from worldmodel.nn.baselines import ARCHITECTURES, GNNWorldModel, MLPWorldModel
from worldmodel.nn.model import FactoredWorldModel, Unroll, WorldModelCore, object_transitions
from worldmodel.spec import SPREAD_WARNING, DataSpec
from worldmodel.training.datamodule import TrajectoryBatch

LIKELIHOODS = ("gaussian", "mse")
LOG_VAR_MIN = -9.0  # floor of the learned log-variance, standardised units (an std of about 0.01)


def gaussian_nll(error2: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """Gaussian negative log-likelihood (without the constant) of squared errors under a log-variance."""
    log_var = log_var.clamp_min(LOG_VAR_MIN)
    return 0.5 * (error2 * torch.exp(-log_var) + log_var)


def check_positive(**settings: float | None) -> None:
    """Raise UserError naming every given setting that is not positive: a width of 0 builds an empty network
    that trains without an error, a rate of 0 one that never learns."""
    bad = [f"{name} {value}" for name, value in settings.items() if value is not None and not value > 0]
    if bad:
        raise UserError(f"{', '.join(bad)}: must be positive")


class WorldModelModule(L.LightningModule):
    """Shared loss, evaluation and logging of the training steps; subclasses build ``self.core``."""

    core: WorldModelCore
    core_config: dict[str, Any]
    binds_actions = True  # the model has an action binding whose accuracy validation reports

    def __init__(self, reward_weight: float, lr: float, likelihood: str) -> None:
        super().__init__()
        check_positive(lr=lr)
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
        self.reward_weight, self.lr, self.likelihood = reward_weight, lr, likelihood

    def prepare(self, batch: TrajectoryBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardised states (B, T + 1, K, n, d) and action features (B, T, A) of a batch."""
        self.core.spec.check_classes(batch.classes)
        return self.core.standardize(batch.objects), self.core.spec.action_features(batch.actions)

    def state_terms(self, predicted: torch.Tensor, states: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
        """Per-object state loss of each step, summed over attributes: predicted (B, T, K, n, d), standardised
        states (B, T + 1, K, n, d), classes (B, K) -> (B, T, K)."""
        error2 = (predicted - states[:, 1:]) ** 2  # (B, T, K, n, d)
        if self.likelihood == "gaussian":
            error2 = gaussian_nll(error2, self.core.state_log_var[classes.clamp_min(0)][:, None])
        present = self.core.present[classes.clamp_min(0)][:, None, :, :, None]  # (B, 1, K, n, 1): padding not scored
        return (error2 * present).sum((-1, -2))

    def prediction_losses(
        self, batch: TrajectoryBatch, teacher_forcing: bool = True, **given: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Unroll]:
        """``(state loss, reward loss, per-step state MSE (T,), predictions)``; ``given`` goes to the core's unroll.

        The state loss (Gaussian NLL or squared error, by ``likelihood``) is summed over attributes and
        averaged over the valid object-steps (an object counts when it exists at ``t`` and ``t + 1``); all in
        standardised units. The NLL makes an edge worth the log of the error it removes, whatever the scale
        of the attribute, so one sparsity weight suits every attribute.
        """
        states, actions = self.prepare(batch)
        out = self.core.unroll(states, batch.classes, batch.valid, actions, teacher_forcing, **given)
        weight = object_transitions(batch.valid).to(states.dtype)  # (B, T, K)
        error2_reward = (out.rewards - (batch.rewards - self.core.reward_mean) / self.core.reward_std) ** 2  # (B, T)
        reward_terms = gaussian_nll(error2_reward, self.core.reward_log_var) if self.likelihood == "gaussian" else error2_reward
        state_loss = (self.state_terms(out.states, states, batch.classes) * weight).sum() / weight.sum().clamp_min(1)
        per_step = open_loop_error(out.states.flatten(-2), states[:, 1:].flatten(-2), weight.bool())
        return state_loss, reward_terms.mean(), per_step, out

    def training_unroll(self, batch: TrajectoryBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Unroll]:
        """The ``prediction_losses`` a training step optimises (a step may choose what the unroll is given)."""
        return self.prediction_losses(batch)

    def extra_loss(self, batch: TrajectoryBatch, out: Unroll) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Step-specific regulariser (e.g. sparsity, KL) of a batch and its predictions, and its logs."""
        return torch.zeros((), device=self.device), {}

    def ramp(self, warmup: int) -> float:
        """Linear warm-up factor in [0, 1] after ``global_step`` of ``warmup`` steps."""
        return min(1.0, self.global_step / warmup) if warmup > 0 else 1.0

    def mask_parameters(self) -> tuple[torch.nn.Parameter, ...]:
        """Mask logits this step learns, optimised with ``self.mask_lr`` (none by default)."""
        return ()

    def training_step(self, batch: TrajectoryBatch, batch_idx: int) -> torch.Tensor:
        state_loss, reward_loss, _, out = self.training_unroll(batch)
        extra, logs = self.extra_loss(batch, out)
        loss = state_loss + self.reward_weight * reward_loss + extra
        self.log_dict({"train/loss": loss, "train/state_loss": state_loss, "train/reward_loss": reward_loss, **logs})
        return loss

    def evaluate(self, batch: TrajectoryBatch, stage: str) -> Unroll:
        """Log one-step (teacher-forced) and open-loop errors, and the binding accuracy where targets exist;
        return the teacher-forced predictions (a step may score more of them)."""
        state_loss, reward_loss, one_step, out = self.prediction_losses(batch)
        _, _, open_loop, _ = self.prediction_losses(batch, teacher_forcing=False)
        logs = {
            f"{stage}/loss": state_loss + self.reward_weight * reward_loss,
            f"{stage}/state_mse": one_step.mean(),
            f"{stage}/reward_loss": reward_loss,
            f"{stage}/open_loop_mse": open_loop[-1],
        }
        if self.binds_actions and batch.valid.shape[-1] > 1 and (batch.action_targets >= 0).any():
            logs[f"{stage}/binding_acc"] = binding_accuracy(out.alpha, batch.action_targets)
        self.log_dict(logs, batch_size=len(batch.rewards), sync_dist=True)  # the mean over every rank's batches
        return out

    def validation_step(self, batch: TrajectoryBatch, batch_idx: int) -> None:
        self.evaluate(batch, "val")

    def test_step(self, batch: TrajectoryBatch, batch_idx: int) -> None:
        self.evaluate(batch, "test")

    def on_validation_epoch_end(self) -> None:
        graphs = self.graphs()
        for c, name in enumerate(graphs.class_names):
            self.log(f"graph/edges_{name}", float(graphs.class_templates[c].vector().sum()))
        truth = getattr(getattr(self.trainer, "datamodule", None), "true_graphs", None)
        if truth is not None and truth.class_names == graphs.class_names:
            recovery = graphs_recovery(graphs, truth)
            self.log("val/shd", float(sum(r["shd"] for r in recovery.values())))

    def graphs(self) -> DAFTGraphs:
        """The current hard graphs of the model."""
        return self.core.graphs()

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[CORE_KEY] = self.core_config
        checkpoint[CORE_CLASS_KEY] = type(self.core).__name__

    def freeze_idle(self) -> None:
        """Freeze the weights this step never reaches, the binding before step 2.1 and the hidden-to-hidden GRU
        weights of a model without memory: DDP fails on a trainable weight that gets no gradient."""
        core = self.core
        idle = [] if core.recurrent else [core.dynamics.gru.hidden_map.weight, core.reward.gru.hidden_map.weight]
        if not bool(core.binding_enabled):
            idle += list(core.binding.parameters())
        for parameter in idle:
            parameter.requires_grad_(False)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        masks = self.mask_parameters()
        ids = {id(p) for p in masks}
        rest = [p for p in self.parameters() if p.requires_grad and id(p) not in ids]
        groups = [{"params": rest}] + ([{"params": list(masks), "lr": self.mask_lr}] if masks else [])
        return torch.optim.Adam(groups, lr=self.lr)


class ClassLearning(WorldModelModule):
    """Step 1: class template graphs with factored dynamics and reward, from single-object data.

    Loss: state MSE + ``reward_weight`` reward MSE + ``sparsity_weight`` times the expected edge count.

    Args:
        data_spec: ``DataSpec`` dict of the training data (linked from the data module by the CLI).
        sparsity_weight: weight of the L1 penalty on the masks.
        sparsity_warmup: optimiser steps over which that weight ramps up from 0, so that the predictors learn to
            use their inputs before the penalty prunes the edges.
        reward_weight: weight of the reward loss.
        likelihood: ``"gaussian"`` (NLL with a learned variance per class and attribute) or ``"mse"``.
        lr: Adam learning rate of the predictors.
        mask_lr: Adam learning rate of the mask logits.
        mlp_hidden, gru_hidden: predictor widths (paper: 64 and 128).
        init_logit, tau, straight_through: mask options (``BernoulliMask``).
        recurrent: carry the GRU state across steps (``FactoredWorldModel``).
        template_factorisation: ``False`` for the ablation without class template graphs (masks fixed on).
        residual: predict each attribute's change (``FactoredWorldModel``): a constant attribute needs only a
            zero. Later steps keep this choice.
        self_edges: every attribute's self edge kept on (``FactoredWorldModel``): an attribute constant in
            single-object data keeps its value once other objects move it. Later steps keep this choice.
    """

    def __init__(
        self,
        data_spec: dict,
        sparsity_weight: float = 0.005,
        sparsity_warmup: int = 1500,
        reward_weight: float = 1.0,
        likelihood: str = "gaussian",
        lr: float = 2e-3,
        mask_lr: float = 2e-2,
        mlp_hidden: int = 64,
        gru_hidden: int = 128,
        init_logit: float = 2.0,
        tau: float = 1.0,
        straight_through: bool = False,
        recurrent: bool = False,
        template_factorisation: bool = True,
        residual: bool = True,
        self_edges: bool = True,
    ) -> None:
        super().__init__(reward_weight, lr, likelihood)
        self.save_hyperparameters()
        check_positive(mask_lr=mask_lr, mlp_hidden=mlp_hidden, gru_hidden=gru_hidden, tau=tau)
        self.sparsity_weight, self.sparsity_warmup, self.mask_lr = sparsity_weight, sparsity_warmup, mask_lr
        self.core_config = {
            "spec": data_spec, "mlp_hidden": mlp_hidden, "gru_hidden": gru_hidden,
            "init_logit": init_logit, "tau": tau, "straight_through": straight_through,
            "recurrent": recurrent, "template_factorisation": template_factorisation, "residual": residual,
            "self_edges": self_edges,
        }
        self.core = FactoredWorldModel(**self.core_config)
        self.freeze_idle()

    def extra_loss(self, batch: TrajectoryBatch, out: Unroll) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        l1 = self.core.masks.l1()
        return self.ramp(self.sparsity_warmup) * self.sparsity_weight * l1, {"train/sparsity": l1}

    def mask_parameters(self) -> tuple[torch.nn.Parameter, ...]:
        return tuple(mask.logits for mask in self.core.masks.learned())


class ActionBindingLearning(WorldModelModule):
    """Step 2.1: action binding on multi-object data, from a step-1 checkpoint.

    The class template graphs are frozen at their hard values; the binding (``f_k``, ``f_q``, ``f_v``) is learned
    and the dynamics and reward predictors are fine-tuned, with the state and reward prediction losses.

    Args:
        data_spec: ``DataSpec`` dict of the multi-object data (must name the same attributes, classes and actions).
        init_from: step-1 checkpoint.
        reward_weight: weight of the reward loss.
        likelihood: ``"gaussian"`` or ``"mse"``, as in step 1.
        lr: Adam learning rate.
        binding_hidden: width of the hidden layer of ``f_k``, ``f_q`` and ``f_v`` (paper: 128).
        key_dim: size of keys and queries.
    """

    def __init__(
        self,
        data_spec: dict,
        init_from: str,
        reward_weight: float = 1.0,
        likelihood: str = "gaussian",
        lr: float = 1e-3,
        binding_hidden: int = 128,
        key_dim: int = 32,
    ) -> None:
        super().__init__(reward_weight, lr, likelihood)
        self.save_hyperparameters()
        check_positive(binding_hidden=binding_hidden, key_dim=key_dim)
        checkpoint = read_core_checkpoint(init_from, "step-1")
        self.core_config = {**checkpoint[CORE_KEY], "binding_hidden": binding_hidden, "key_dim": key_dim}
        self.core = FactoredWorldModel(**self.core_config)
        self.core.spec.compatible_with(DataSpec.from_dict(data_spec))
        outgrown = self.core.spec.outgrown_by(DataSpec.from_dict(data_spec))
        if outgrown:
            warnings.warn(
                f"attributes {', '.join(outgrown)} vary over {SPREAD_WARNING:.0f}x more in these data than in the "
                "step-1 data; standardised with the step-1 statistics they are far outside anything step 1 saw. "
                "Leave them out (data.attributes) or give step 1 data in which they vary.",
                stacklevel=2,
            )
        weights = core_weights(checkpoint["state_dict"])
        weights = {k: v for k, v in weights.items() if not k.startswith("binding.")}  # untrained in step 1
        missing, unexpected = self.core.load_state_dict(weights, strict=False)
        if unexpected or any(not key.startswith("binding.") for key in missing):
            raise ValueError(f"init_from: {init_from} does not match the model (missing {missing}, unexpected {unexpected})")
        self.core.masks.freeze()
        self.core.binding_enabled.fill_(True)
        self.freeze_idle()


class BaselineLearning(WorldModelModule):
    """Train a baseline on multi-object data with the DAFT prediction losses (no sparsity or KL terms).

    Args:
        data_spec: ``DataSpec`` dict of the training data (linked by the CLI).
        architecture: ``"gnn"`` (``GNNWorldModel``) or ``"mlp"`` (``MLPWorldModel``).
        hidden: width of the networks (default: the architecture's, sized like the DAFT model).
        max_objects: object slots of the MLP baseline.
        reward_weight, likelihood, lr: as in the DAFT steps.
    """

    binds_actions = False  # every object gets the action: no binding accuracy to report

    def __init__(
        self,
        data_spec: dict,
        architecture: str = "gnn",
        hidden: int | None = None,
        max_objects: int = 4,
        reward_weight: float = 1.0,
        likelihood: str = "gaussian",
        lr: float = 1e-3,
    ) -> None:
        super().__init__(reward_weight, lr, likelihood)
        self.save_hyperparameters()
        check_positive(hidden=hidden, max_objects=max_objects)
        if architecture not in ARCHITECTURES:
            raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {architecture!r}")
        self.core_config: dict[str, Any] = {"spec": data_spec, **({} if hidden is None else {"hidden": hidden})}
        if architecture == "mlp":
            self.core_config["max_objects"] = max_objects
        self.core = (GNNWorldModel if architecture == "gnn" else MLPWorldModel)(**self.core_config)
