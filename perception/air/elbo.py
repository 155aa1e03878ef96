"""AIR's objective: the ELBO, with REINFORCE and an NVIL baseline (Mnih & Gregor, 2014) for the discrete z_pres.

The ELBO of one sample is ``log p(x | z) - sum_i cost_i`` with, for every step ``i`` that was taken,
``cost_i = log q(z_pres_i) - log p(z_pres_i) + z_pres_i (KL_where_i + KL_what_i)`` (Gaussian KLs in closed
form). z_where and z_what are reparameterised; z_pres_i gets the score-function gradient with the learning
signal ``log p(x | z) - sum_{j >= i} cost_j`` (only later terms depend on z_pres_i), centred by a running
mean and a learned baseline, and divided by a running standard deviation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from perception.air.inference import AIRSample
from perception.air.networks import Baseline

EPS = 1e-6  # keeps Bernoulli log-probabilities finite


def gaussian_kl(mean: Tensor, std: Tensor, prior_mean: Tensor, prior_std: Tensor) -> Tensor:
    """KL(N(mean, std) || N(prior_mean, prior_std)) summed over the last axis."""
    var_ratio = (std / prior_std) ** 2
    return 0.5 * (var_ratio + ((mean - prior_mean) / prior_std) ** 2 - 1 - var_ratio.log()).sum(-1)


def bernoulli_log_prob(value: Tensor, prob: Tensor) -> Tensor:
    return value * (prob + EPS).log() + (1 - value) * (1 - prob + EPS).log()


@dataclass(frozen=True)
class ELBOTerms:
    """Batch means of the objective's parts (nats per image), and the loss to minimise."""

    loss: Tensor
    elbo: Tensor
    log_likelihood: Tensor
    kl_pres: Tensor
    kl_where: Tensor
    kl_what: Tensor
    baseline_loss: Tensor


class AIRObjective(nn.Module):
    """ELBO with REINFORCE/NVIL for z_pres; holds the learned baseline and the running signal statistics.

    Args:
        max_objects: N.
        hidden_dim: size of the inference state fed to the baseline.
        baseline_width: hidden width of the baseline MLP.
        likelihood_std: standard deviation of the Gaussian pixel likelihood.
        where_prior_mean: prior mean of (scale, x, y).
        where_prior_std: prior standard deviation of (scale, x, y).
        signal_decay: decay of the running mean and variance of the learning signal.
        normalise_signal: divide the centred signal by its running standard deviation (NVIL's variance
            normalisation); off, the score-function term keeps the ELBO's scale.
    """

    def __init__(self, max_objects: int, hidden_dim: int, baseline_width: int, likelihood_std: float,
                 where_prior_mean: tuple[float, float, float], where_prior_std: tuple[float, float, float],
                 signal_decay: float = 0.9, normalise_signal: bool = True) -> None:
        super().__init__()
        self.likelihood_std, self.signal_decay, self.normalise_signal = likelihood_std, signal_decay, normalise_signal
        self.baseline = Baseline(hidden_dim, baseline_width)
        self.register_buffer("where_prior_mean", torch.tensor(where_prior_mean, dtype=torch.float32))
        self.register_buffer("where_prior_std", torch.tensor(where_prior_std, dtype=torch.float32))
        self.register_buffer("signal_mean", torch.zeros(max_objects))
        self.register_buffer("signal_var", torch.ones(max_objects))
        self.register_buffer("signal_started", torch.zeros((), dtype=torch.bool))

    def log_likelihood(self, image: Tensor, recon: Tensor) -> Tensor:
        """(B,) Gaussian log-likelihood of the images, summed over pixels."""
        sigma = self.likelihood_std
        squared = ((image - recon) / sigma) ** 2
        return -0.5 * (squared + math.log(2 * math.pi * sigma**2)).sum((1, 2, 3))

    def forward(self, image: Tensor, s: AIRSample, pres_prior: float) -> ELBOTerms:
        """The terms of the ELBO of the sampled pass ``s`` over ``image`` (B, C, H, W) with z_pres prior ``pres_prior``."""
        log_lik = self.log_likelihood(image, s.recon)  # (B,)
        prior = torch.full_like(s.pres_prob, pres_prior)
        log_q = bernoulli_log_prob(s.z_pres, s.pres_prob)  # (B, N)
        kl_pres = s.alive * (log_q - bernoulli_log_prob(s.z_pres, prior))
        kl_where = s.z_pres * gaussian_kl(s.where_mean, s.where_std, self.where_prior_mean, self.where_prior_std)
        kl_what = s.z_pres * gaussian_kl(s.what_mean, s.what_std, torch.zeros_like(s.what_mean), torch.ones_like(s.what_std))
        cost = kl_pres + kl_where + kl_what  # (B, N)
        elbo = log_lik - cost.sum(1)
        # the part of the ELBO that z_pres_i can change: the likelihood and the costs of step i onwards
        signal = (log_lik[:, None] - cost.flip(1).cumsum(1).flip(1)).detach()  # (B, N)
        baseline = self.baseline(s.state.detach())  # (B, N)
        taken = s.alive.detach()
        self.update_statistics(signal, baseline.detach(), taken)
        centred = signal - self.signal_mean
        advantage = centred - baseline.detach()
        if self.normalise_signal:
            advantage = advantage / self.signal_var.sqrt().clamp(min=1.0)
        surrogate = (taken * advantage * log_q).sum(1)  # its gradient is REINFORCE's
        baseline_loss = (taken * (centred - baseline) ** 2).sum() / taken.sum().clamp(min=1)
        num_values = image[0].numel()
        loss = -(elbo + surrogate).mean() / num_values + baseline_loss / num_values
        return ELBOTerms(loss=loss, elbo=elbo.mean(), log_likelihood=log_lik.mean(), kl_pres=kl_pres.sum(1).mean(),
                         kl_where=kl_where.sum(1).mean(), kl_what=kl_what.sum(1).mean(), baseline_loss=baseline_loss)

    @torch.no_grad()
    def update_statistics(self, signal: Tensor, baseline: Tensor, taken: Tensor) -> None:
        """Running per-step mean of the signal and variance of its residual after the baseline (training only)."""
        if not self.training:
            return
        count = taken.sum(0).clamp(min=1)  # (N,)
        mean = (taken * signal).sum(0) / count
        if not bool(self.signal_started):
            self.signal_mean.copy_(mean)
            self.signal_started.fill_(True)
        decay = torch.where(taken.sum(0) > 0, torch.full_like(mean, self.signal_decay), torch.ones_like(mean))
        self.signal_mean.mul_(decay).add_((1 - decay) * mean)
        var = (taken * (signal - self.signal_mean - baseline) ** 2).sum(0) / count
        self.signal_var.mul_(decay).add_((1 - decay) * var)
