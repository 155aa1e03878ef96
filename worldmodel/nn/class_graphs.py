"""Learnable class template graphs: one set of Bernoulli masks per class (paper Appendix C.1)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import nn

from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs
from worldmodel.nn.masks import BernoulliMask

THETA_OFF_LOGIT = -10.0  # theta edges stay off until latent parameters are learned (second training stage)


@dataclass(frozen=True)
class TemplateSample:
    """One draw of every class template mask per batch element (soft in training, hard in evaluation)."""

    state: torch.Tensor  # (B, k, n, n) [sample, class, target, source]
    action: torch.Tensor  # (B, k, n)
    theta: torch.Tensor  # (B, k, n)
    reward_state: torch.Tensor  # (B, k, n)
    reward_action: torch.Tensor  # (B, k)

    def per_object(self, classes: torch.Tensor) -> TemplateSample:
        """The masks of each object's class: ``classes`` (B, K) int64 (no padding ids) -> fields (B, K, ...)."""
        rows = torch.arange(classes.shape[0], device=classes.device)[:, None]  # (B, 1)
        return TemplateSample(*(getattr(self, f.name)[rows, classes] for f in fields(self)))


class ClassTemplateMasks(nn.Module):
    """The masks of the class template graphs of ``num_classes`` classes with ``num_attributes`` attributes."""

    def __init__(
        self, num_classes: int, num_attributes: int, init_logit: float = 2.0, tau: float = 1.0, straight_through: bool = False
    ) -> None:
        super().__init__()
        k, n = num_classes, num_attributes
        options = {"tau": tau, "straight_through": straight_through}
        self.state = BernoulliMask((k, n, n), init_logit, **options)
        self.action = BernoulliMask((k, n), init_logit, **options)
        self.theta = BernoulliMask((k, n), THETA_OFF_LOGIT, **options)
        self.theta.freeze()
        self.reward_state = BernoulliMask((k, n), init_logit, **options)
        self.reward_action = BernoulliMask((k,), init_logit, **options)

    def restrict(self, present: torch.Tensor) -> None:
        """Keep every edge of an attribute a class does not have off: ``present`` (k, n) bool."""
        absent = ~present
        self.state.keep_off(absent[:, :, None] | absent[:, None, :])  # [class, target, source]
        for mask in (self.action, self.theta, self.reward_state):
            mask.keep_off(absent)

    def learned(self) -> tuple[BernoulliMask, ...]:
        """The masks step 1 learns (the theta mask is learned later)."""
        return self.state, self.action, self.reward_state, self.reward_action

    def forward(self, batch: int) -> TemplateSample:
        """Draw every mask for ``batch`` samples."""
        masks = (self.state, self.action, self.theta, self.reward_state, self.reward_action)
        return TemplateSample(*(mask(batch) for mask in masks))

    def l1(self) -> torch.Tensor:
        """Step-1 sparsity penalty: expected edge count of the learned masks, summed over classes."""
        return sum(mask.l1() for mask in self.learned())

    def edge_counts(self) -> torch.Tensor:
        """(k,) number of hard edges of each class template (theta excluded)."""
        return sum(mask.hard().flatten(1).sum(1) if mask.logits.dim() > 1 else mask.hard() for mask in self.learned())

    def freeze(self) -> None:
        """Fix every mask at its hard value (later steps keep the class templates)."""
        for mask in (*self.learned(), self.theta):
            mask.freeze()

    def graphs(self, attribute_names: tuple[str, ...], class_names: tuple[str, ...]) -> DAFTGraphs:
        """The hard graphs, with names."""
        def hard(mask: BernoulliMask) -> torch.Tensor:
            return mask.hard().detach().cpu().bool().numpy()

        state, action, theta = hard(self.state), hard(self.action), hard(self.theta)
        reward_state, reward_action = hard(self.reward_state), hard(self.reward_action)
        return DAFTGraphs(tuple(
            ClassTemplateGraph(name, attribute_names, state[c], action[c], theta[c], reward_state[c], reward_action[c])
            for c, name in enumerate(class_names)
        ))
