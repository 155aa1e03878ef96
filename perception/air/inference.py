"""AIR's generative and inference passes: up to N attend-infer steps, each glimpse composed into the image.

Per step ``i`` the inference core sees a code of the image minus the reconstruction so far (the "difference"
input of DAIR, Eslami et al. 2016, Sec. 3.1; ``residual=False`` gives AIR's plain image) and the previous
step's latents, and proposes ``z_pres`` (Bernoulli), ``z_where`` (Gaussian over scale and shift) and
``z_what`` (Gaussian, read from the glimpse under ``z_where``). Once a step says "absent", every later step
is absent. With ``propose=True`` the window posterior is centred on the peak of the residual (what the steps
so far leave unexplained) and the core learns an offset from it: the posterior stays a Gaussian conditioned on
the image and the earlier steps, so the ELBO and the generative model are AIR's. Objects are composed over a
learned static background: colours add up (premultiplied by the decoded opacity, as AIR adds its glimpses)
and the background shows where the summed opacity leaves room.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from data.divergence import DivergenceError
from perception.air.networks import GlimpseDecoder, GlimpseEncoder, ImageEncoder, InferenceCore
from perception.air.transform import extract, render


@dataclass(frozen=True)
class AIRSample:
    """One pass of AIR over images (B, C, H, W): latents and their posteriors per step (N steps).

    Attributes:
        z_pres: (B, N) float 0/1 presence (already 0 after the first absent step).
        pres_prob: (B, N) posterior presence probability of each step given the steps before.
        alive: (B, N) float 0/1, whether step i was taken at all (all earlier steps present).
        z_where: (B, N, 3) window (scale, x, y): the Gaussian latent, or it through :func:`squash_shift`.
        where_mean, where_std: (B, N, 3) posterior of the Gaussian latent behind z_where.
        z_what, what_mean, what_std: (B, N, D) appearance and its posterior.
        rgb: (B, N, C, H, W) each object's decoded colour placed in the image.
        alpha: (B, N, 1, H, W) each object's decoded opacity placed in the image (not yet times z_pres).
        background: (B, C, H, W) the background image.
        recon: (B, C, H, W) the composed reconstruction.
        state: (B, N, hidden) the inference core's hidden state per step (input of the NVIL baseline).
    """

    z_pres: Tensor
    pres_prob: Tensor
    alive: Tensor
    z_where: Tensor
    where_mean: Tensor
    where_std: Tensor
    z_what: Tensor
    what_mean: Tensor
    what_std: Tensor
    rgb: Tensor
    alpha: Tensor
    background: Tensor
    recon: Tensor
    state: Tensor


def squash_shift(raw_where: Tensor) -> Tensor:
    """Gaussian latent (..., 3) -> window (scale, tanh(x), tanh(y)): centres stay on the image, so a step that
    is proposed absent still looks at the scene and REINFORCE can find its object (else windows drift off and
    runs stick at one count)."""
    return torch.cat([raw_where[..., :1], torch.tanh(raw_where[..., 1:])], dim=-1)


def residual_peak(residual: Tensor, sigma: float) -> tuple[Tensor, Tensor]:
    """Where the most unexplained signal is: residual images (B, C, H, W) -> ((B, 2) normalised (x, y) centre,
    (B,) height) of the maximum of their absolute residual, summed over channels and blurred with a Gaussian of
    ``sigma`` pixels (a third of an object's side or so: the peak is then a blob's centre rather than its
    brightest pixel; 0 for no blur).

    The argmax is not differentiable; it only conditions the window posterior, whose gradients still reach the
    networks that refine it."""
    energy = residual.abs().sum(1, keepdim=True)  # (B, 1, H, W)
    if sigma > 0:  # zero padding: nothing lies outside the image (mirroring would pull an edge object's peak outwards)
        radius = math.ceil(2.5 * sigma)
        taps = torch.arange(-radius, radius + 1, dtype=energy.dtype, device=energy.device)
        kernel = torch.exp(-0.5 * (taps / sigma) ** 2)
        kernel = kernel / kernel.sum()
        energy = F.conv2d(energy, kernel.view(1, 1, 1, -1), padding=(0, radius))
        energy = F.conv2d(energy, kernel.view(1, 1, -1, 1), padding=(radius, 0))
    h, w = energy.shape[-2:]
    height, index = energy.flatten(1).max(1)
    row, col = (index // w).to(residual.dtype), (index % w).to(residual.dtype)
    return torch.stack([(2 * col + 1) / w - 1, (2 * row + 1) / h - 1], -1), height


class AIRInference(nn.Module):
    """The networks of AIR and the sequential attend-infer-repeat pass.

    Args:
        resolution: image (H, W).
        in_channels: image channels C.
        max_objects: N, the number of steps.
        glimpse_size: side g of the glimpses read and decoded (pixels).
        z_what_dim: size of z_what.
        encoder_channels: channels of the strided image-encoder convs.
        code_dim: size of the image code.
        hidden_dim: LSTM width and glimpse-network width.
        scale_prior_mean: initial mean of the window scale.
        pres_logit_bias: initial z_pres logit.
        residual: feed the image minus the reconstruction so far (DAIR) instead of the image.
        squash: map the window shift through tanh (:func:`squash_shift`); otherwise z_where is the Gaussian latent.
        propose: centre each step's window posterior on the :func:`residual_peak` of what is not yet explained
            (the core learns an offset from it, and sees the peak's place and height, both without gradient);
            otherwise the core alone places the window, as in AIR.
        proposal_sigma: blur of the residual peak (pixels).
    """

    def __init__(self, resolution: tuple[int, int], in_channels: int, max_objects: int, glimpse_size: int,
                 z_what_dim: int, encoder_channels: Sequence[int], code_dim: int, hidden_dim: int,
                 scale_prior_mean: float, pres_logit_bias: float, residual: bool, squash: bool = True,
                 propose: bool = False, proposal_sigma: float = 1.5) -> None:
        super().__init__()
        self.resolution, self.max_objects, self.glimpse_size = tuple(resolution), max_objects, glimpse_size
        self.z_what_dim, self.residual, self.squash = z_what_dim, residual, squash
        self.propose, self.proposal_sigma = propose, proposal_sigma
        self.image_encoder = ImageEncoder(self.resolution, in_channels, encoder_channels, code_dim)
        self.core = InferenceCore(code_dim + (3 if propose else 0), z_what_dim, hidden_dim, scale_prior_mean,
                                  pres_logit_bias)
        self.glimpse_encoder = GlimpseEncoder(in_channels, glimpse_size, hidden_dim, z_what_dim)
        self.decoder = GlimpseDecoder(z_what_dim, hidden_dim, in_channels, glimpse_size)
        self.background_logits = nn.Parameter(torch.full((in_channels, *self.resolution), -4.0))  # starts ~black

    def window(self, raw_where: Tensor) -> Tensor:
        """The window (..., 3) of a sample of the Gaussian latent behind z_where."""
        return squash_shift(raw_where) if self.squash else raw_where

    def modes(self, s: AIRSample) -> AIRSample:
        """``s`` with z_where and z_what at their posterior means (z_pres and the images kept)."""
        return replace(s, z_where=self.window(s.where_mean), z_what=s.what_mean)

    @torch.no_grad()
    def start_background(self, image: Tensor) -> None:
        """Set the background image to the per-pixel median of images (B, C, H, W) in [0, 1]."""
        median = image.median(dim=0).values.clamp(0.01, 0.99)
        self.background_logits.copy_(torch.logit(median))

    def decode(self, z_what: Tensor, z_where: Tensor) -> tuple[Tensor, Tensor]:
        """Decode and place objects: z_what (M, D), z_where (M, 3) -> colour (M, C, H, W), opacity (M, 1, H, W)."""
        rgb, alpha = self.decoder(z_what)
        placed = render(torch.cat([rgb, alpha], dim=1), z_where, self.resolution)
        return placed[:, :-1], placed[:, -1:]

    def forward(self, image: Tensor, sample: bool) -> AIRSample:
        """Run the N steps on images (B, C, H, W) in [0, 1]; ``sample=False`` takes posterior means and p > 0.5."""
        b = image.shape[0]
        background = torch.sigmoid(self.background_logits).expand(b, *self.background_logits.shape)
        previous = image.new_zeros(b, 3 + self.z_what_dim + 1)
        alive = image.new_ones(b)
        canvas, coverage = torch.zeros_like(image), image.new_zeros(b, 1, *self.resolution)
        state = None
        steps: dict[str, list[Tensor]] = {k: [] for k in ("z_pres", "pres_prob", "alive", "z_where", "where_mean",
                                                          "where_std", "z_what", "what_mean", "what_std", "rgb",
                                                          "alpha", "state")}
        for _ in range(self.max_objects):
            unexplained = image - (canvas + (1 - coverage.clamp(max=1.0)) * background)
            code = self.image_encoder(unexplained if self.residual else image)
            if self.propose:
                centre, height = residual_peak(unexplained.detach(), self.proposal_sigma)
                code = torch.cat([code, centre, height[:, None]], dim=-1)
            logit, (where_mean, where_std), state = self.core(code, previous, state)
            if self.propose:  # the core's shift is an offset from the peak, in the latent's units
                shift = torch.atanh(centre.clamp(-0.99, 0.99)) if self.squash else centre
                where_mean = torch.cat([where_mean[:, :1], where_mean[:, 1:] + shift], dim=-1)
            pres_prob = torch.sigmoid(logit)
            if sample and not torch.isfinite(pres_prob).all():  # torch.bernoulli would fail obscurely
                raise DivergenceError("training diverged: the z_pres probabilities are NaN; lower the learning rate or "
                                      "clip gradients")
            where_noise = torch.randn_like(where_mean) if sample else torch.zeros_like(where_mean)
            z_where = where_mean + where_std * where_noise
            z_where = self.window(z_where)
            what_mean, what_std = self.glimpse_encoder(extract(image, z_where, self.glimpse_size))
            z_what = what_mean + what_std * (torch.randn_like(what_mean) if sample else torch.zeros_like(what_mean))
            z_pres = (torch.bernoulli(pres_prob.detach()) if sample else (pres_prob > 0.5).to(image.dtype)) * alive
            rgb, alpha = self.decode(z_what, z_where)
            weight = z_pres[:, None, None, None] * alpha
            canvas, coverage = canvas + weight * rgb, coverage + weight
            for name, value in (("z_pres", z_pres), ("pres_prob", pres_prob), ("alive", alive), ("z_where", z_where),
                                ("where_mean", where_mean), ("where_std", where_std), ("z_what", z_what),
                                ("what_mean", what_mean), ("what_std", what_std), ("rgb", rgb), ("alpha", alpha),
                                ("state", state[0])):
                steps[name].append(value)
            previous = torch.cat([z_where * z_pres[:, None], z_what * z_pres[:, None], z_pres[:, None]], dim=-1)
            alive = z_pres
        stacked = {k: torch.stack(v, dim=1) for k, v in steps.items()}
        recon = canvas + (1 - coverage.clamp(max=1.0)) * background
        return AIRSample(**stacked, background=background, recon=recon)
