"""Batched cross-entropy method (CEM) over action sequences, with MPPI weighting as an option.

Every iteration draws the whole population ``B`` of ``H``-step candidates from one search distribution, scores
them with a single call of the cost function (so a world model runs once per iteration on a ``(B, H)`` batch,
never in a Python loop over candidates), and refits the distribution to the best ``elite_frac`` of them.

A candidate step holds ``P`` numbers: when the distribution has a categorical part (the object to pick), its
index comes first as a float, then the ``D`` continuous parameters (the place point), clipped to their bounds.
The continuous part is conditional on the choice: each object keeps its own place distribution.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from torch import Tensor
from torch.nn.functional import one_hot

CostFn = Callable[[Tensor], Tensor]  # candidates (B, H, P) -> costs (B,), lower is better


@dataclass(frozen=True)
class SearchDistribution:
    """Independent per step: a categorical over ``C`` choices, then a diagonal Gaussian over ``D`` bounded
    parameters conditional on the choice (each object has its own place distribution). With ``categorical``
    false there is one choice and candidates hold the ``D`` parameters only."""

    probs: Tensor  # (H, C), rows sum to 1
    mean: Tensor  # (H, C, D)
    std: Tensor  # (H, C, D)
    low: Tensor  # (D,)
    high: Tensor  # (D,)
    categorical: bool = True

    @property
    def horizon(self) -> int:
        return self.mean.shape[0]

    def allows(self, candidates: Tensor) -> Tensor:
        """(n,) bool: every step of each candidate (n, H, P) makes a choice of nonzero probability."""
        if not self.categorical:
            return torch.ones(len(candidates), dtype=torch.bool)
        steps = torch.arange(self.horizon)
        return (self.probs[steps, candidates[..., 0].long()] > 0).all(-1)

    def sample(self, n: int, generator: torch.Generator, uniform: int = 0) -> Tensor:
        """``n`` candidates (n, H, P), continuous parts clipped to ``[low, high]``; the last ``uniform`` of them
        draw their continuous parts uniformly within the bounds instead (exploration beyond the Gaussians)."""
        choice = torch.multinomial(self.probs, n, replacement=True, generator=generator).T  # (n, H)
        steps = torch.arange(self.horizon)
        mean, std = self.mean[steps, choice], self.std[steps, choice]  # (n, H, D)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        continuous = torch.clamp(mean + std * noise, self.low, self.high)
        if uniform:
            spread = torch.rand((uniform, *mean.shape[1:]), generator=generator, dtype=mean.dtype)
            continuous[n - uniform:] = self.low + (self.high - self.low) * spread
        if not self.categorical:
            return continuous
        return torch.cat([choice[..., None].to(continuous.dtype), continuous], dim=-1)

    def refit(self, elites: Tensor, weights: Tensor, momentum: float, min_std: Tensor,
              min_prob: float) -> SearchDistribution:
        """Moment-match the weighted ``elites`` (E, H, P), keeping ``momentum`` of the old means and choice
        probabilities. A choice no elite made keeps its Gaussian; no std falls below ``min_std`` (D,) and no
        choice below ``min_prob``."""
        if self.categorical:
            choice, continuous = elites[..., 0].long(), elites[..., 1:]
        else:
            choice, continuous = torch.zeros(elites.shape[:2], dtype=torch.long), elites
        share = weights[:, None, None] * one_hot(choice, self.probs.shape[-1]).to(weights.dtype)  # (E, H, C)
        total = share.sum(0)  # (H, C), sums to 1 over C
        w = (share / total.clamp_min(1e-12))[..., None]  # (E, H, C, 1), per choice sums to 1
        x = continuous[:, :, None, :]  # (E, H, 1, D)
        fitted_mean = (w * x).sum(0)  # (H, C, D)
        fitted_std = (w * (x - fitted_mean) ** 2).sum(0).sqrt()
        seen = (total > 0)[..., None]  # (H, C, 1)
        mean = torch.where(seen, momentum * self.mean + (1 - momentum) * fitted_mean, self.mean)
        std = torch.where(seen, torch.maximum(fitted_std, min_std), self.std)
        # the floor keeps every allowed choice alive; a choice ruled out (an empty slot) stays out
        probs = torch.where(self.probs > 0, (momentum * self.probs + (1 - momentum) * total).clamp_min(min_prob), 0.0)
        return replace(self, probs=probs / probs.sum(-1, keepdim=True), mean=mean, std=std)

    def shifted(self, initial: SearchDistribution) -> SearchDistribution:
        """Warm start for the next real step: this plan from its second step on, then ``initial``'s last step;
        the spread starts afresh and the choice probabilities halfway back to ``initial``'s."""
        mean = torch.cat([self.mean[1:], initial.mean[-1:]])
        probs = (0.5 * torch.cat([self.probs[1:], initial.probs[-1:]]) + 0.5 * initial.probs) * (initial.probs > 0)
        return replace(initial, mean=mean, probs=probs / probs.sum(-1, keepdim=True))


@dataclass(frozen=True)
class CEMConfig:
    """Planner settings (see the module docstring)."""

    samples: int = 200  # population B per iteration
    iterations: int = 4
    elite_frac: float = 0.1
    momentum: float = 0.1  # share of the previous mean kept at each refit
    min_std: float = 0.05  # std floor as a fraction of each parameter's range
    min_prob: float = 0.02  # floor of each categorical choice, so that no object is ruled out for good
    mppi_temperature: float | None = None  # weight elites by exp(-(cost - best) / T) instead of equally
    keep_frac: float = 0.3  # share of the elites that join the next iteration's population (iCEM)
    explore_frac: float = 0.0  # share of the population drawn uniformly within the bounds (continuous part)

    def __post_init__(self) -> None:
        if self.samples < 2 or self.iterations < 1:
            raise ValueError(f"CEM needs samples >= 2 and iterations >= 1, got {self.samples} and {self.iterations}")
        if not 0 < self.elite_frac <= 1 or not 0 <= self.keep_frac <= 1 or not 0 <= self.explore_frac < 1:
            raise ValueError(f"elite_frac must be in (0, 1], keep_frac in [0, 1] and explore_frac in [0, 1), got "
                             f"{self.elite_frac}, {self.keep_frac} and {self.explore_frac}")
        if not 0 <= self.momentum < 1 or self.min_std < 0:
            raise ValueError(f"momentum must be in [0, 1) and min_std >= 0, got {self.momentum} and {self.min_std}")
        if self.mppi_temperature is not None and not self.mppi_temperature > 0:
            raise ValueError(f"mppi_temperature must be positive, got {self.mppi_temperature}")

    @property
    def num_elites(self) -> int:
        return max(1, round(self.elite_frac * self.samples))

    @property
    def num_kept(self) -> int:
        return round(self.keep_frac * self.num_elites)


@dataclass(frozen=True)
class PlanResult:
    """The outcome of one ``CEM.plan`` call."""

    best: Tensor  # (H, P) the lowest-cost candidate seen in any iteration
    best_cost: float
    elites: Tensor  # (E, H, P) the last iteration's elites
    elite_costs: Tensor  # (E,)
    iteration_costs: Tensor  # (I, 2) per iteration: the best and the mean elite cost
    distribution: SearchDistribution  # after the last refit (the next warm start shifts it)


class CEM:
    """Cross-entropy method; ``plan`` minimises ``cost_fn`` from a start distribution."""

    def __init__(self, config: CEMConfig | None = None) -> None:
        self.config = config or CEMConfig()

    def plan(self, cost_fn: CostFn, start: SearchDistribution, generator: torch.Generator,
             carried: Tensor | None = None) -> PlanResult:
        """Minimise ``cost_fn`` from ``start``; ``carried`` (E', H, P) candidates, e.g. the previous real step's
        best plan shifted by one step, join the first population."""
        cfg = self.config
        min_std = cfg.min_std * (start.high - start.low)  # (D,)
        dist, best, best_cost, history = start, None, float("inf"), []
        kept = None if carried is None else carried[start.allows(carried)]  # (E', H, P), as iCEM keeps elites
        for _ in range(cfg.iterations):
            candidates = dist.sample(cfg.samples, generator, round(cfg.explore_frac * cfg.samples))  # (B, H, P)
            if kept is not None and len(kept):
                candidates[-len(kept):] = kept[:cfg.samples]
            costs = cost_fn(candidates)  # (B,)
            if costs.shape != (cfg.samples,):
                raise ValueError(f"cost_fn must return ({cfg.samples},) costs, got {tuple(costs.shape)}")
            costs = torch.nan_to_num(costs.float(), nan=float("inf"))
            elite_costs, order = torch.topk(costs, cfg.num_elites, largest=False)  # ascending
            elites = candidates[order]
            if elite_costs[0] < best_cost:
                best, best_cost = elites[0].clone(), float(elite_costs[0])
            history.append((float(elite_costs[0]), float(elite_costs[torch.isfinite(elite_costs)].mean())))
            dist = dist.refit(elites, self._weights(elite_costs), cfg.momentum, min_std, cfg.min_prob)
            kept = elites[:cfg.num_kept]
        if best is None:
            raise ValueError("every candidate's cost was infinite or NaN")
        return PlanResult(best, best_cost, elites, elite_costs, torch.tensor(history), dist)

    def _weights(self, elite_costs: Tensor) -> Tensor:
        """(E,) weights summing to 1: equal (CEM) or exponential in the cost (MPPI)."""
        finite = torch.isfinite(elite_costs)
        if not finite.any():  # nothing to prefer: keep the spread of the population
            finite = torch.ones_like(finite)
            elite_costs = torch.zeros_like(elite_costs)
        if self.config.mppi_temperature is None:
            weights = finite.float()
        else:
            weights = torch.exp(-(elite_costs - elite_costs[0]) / self.config.mppi_temperature).nan_to_num(0.0) * finite
        return weights / weights.sum()
