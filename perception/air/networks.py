"""Networks of AIR (Eslami et al., 2016): image encoder, recurrent inference core, glimpse encoder and decoder."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from einops import rearrange
from torch import Tensor, nn

from perception.networks import conv_output_size


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class ImageEncoder(nn.Module):
    """Strided conv stack -> flatten -> linear: one vector per image (B, C, H, W) -> (B, out_dim)."""

    def __init__(self, resolution: tuple[int, int], in_channels: int, channels: Sequence[int], out_dim: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for c_in, c_out in zip([in_channels, *channels[:-1]], channels):
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        h, w = (conv_output_size(r, [2] * len(channels)) for r in resolution)
        self.proj = nn.Sequential(nn.Linear(channels[-1] * h * w, out_dim), nn.ReLU(inplace=True))

    def forward(self, image: Tensor) -> Tensor:
        return self.proj(rearrange(self.convs(image), "b c h w -> b (c h w)"))


class GaussianHead(nn.Module):
    """Linear map to the mean and standard deviation (softplus) of a diagonal Gaussian."""

    def __init__(self, in_dim: int, dim: int, mean_bias: Sequence[float] | None = None, std_bias: float = 0.0) -> None:
        super().__init__()
        self.linear = nn.Linear(in_dim, 2 * dim)
        with torch.no_grad():  # start near the prior's mean with a small spread
            self.linear.weight[:] *= 0.1
            self.linear.bias[:dim] = torch.tensor(mean_bias) if mean_bias is not None else 0.0
            self.linear.bias[dim:] = std_bias

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        mean, raw = self.linear(x).chunk(2, dim=-1)
        return mean, nn.functional.softplus(raw) + 1e-4


class InferenceCore(nn.Module):
    """The recurrent step: LSTM over (image code, previous z) -> z_pres logit and z_where Gaussian.

    Args:
        code_dim: size of the image (or residual) code.
        z_what_dim: size of z_what.
        hidden_dim: LSTM width.
        scale_prior_mean: initial mean of the window scale (the posterior starts at the prior).
        pres_logit_bias: initial z_pres logit (positive: start by proposing objects rather than none).
    """

    def __init__(self, code_dim: int, z_what_dim: int, hidden_dim: int, scale_prior_mean: float,
                 pres_logit_bias: float) -> None:
        super().__init__()
        self.lstm = nn.LSTMCell(code_dim + 3 + z_what_dim + 1, hidden_dim)
        self.pres = nn.Linear(hidden_dim, 1)
        with torch.no_grad():
            self.pres.bias.fill_(pres_logit_bias)
        self.where = GaussianHead(hidden_dim, 3, mean_bias=[scale_prior_mean, 0.0, 0.0], std_bias=-3.0)

    def forward(self, code: Tensor, previous: Tensor, state: tuple[Tensor, Tensor] | None
                ) -> tuple[Tensor, tuple[Tensor, Tensor], tuple[Tensor, Tensor]]:
        """Returns the z_pres logit (B,), the z_where (mean, std) (B, 3) and the new LSTM state."""
        h, c = self.lstm(torch.cat([code, previous], dim=-1), state)
        return self.pres(h).squeeze(-1), self.where(h), (h, c)


class GlimpseEncoder(nn.Module):
    """Glimpse (B, C, g, g) -> z_what Gaussian (mean, std) (B, D)."""

    def __init__(self, in_channels: int, glimpse_size: int, hidden_dim: int, z_what_dim: int) -> None:
        super().__init__()
        self.body = nn.Sequential(mlp([in_channels * glimpse_size**2, hidden_dim, hidden_dim]), nn.ReLU(inplace=True))
        self.head = GaussianHead(hidden_dim, z_what_dim)

    def forward(self, glimpse: Tensor) -> tuple[Tensor, Tensor]:
        return self.head(self.body(rearrange(glimpse, "b c h w -> b (c h w)")))


class GlimpseDecoder(nn.Module):
    """z_what (B, D) -> glimpse colour (B, C, g, g) and opacity (B, 1, g, g), both in [0, 1]."""

    def __init__(self, z_what_dim: int, hidden_dim: int, out_channels: int, glimpse_size: int) -> None:
        super().__init__()
        self.glimpse_size, self.out_channels = glimpse_size, out_channels
        self.net = mlp([z_what_dim, hidden_dim, hidden_dim, (out_channels + 1) * glimpse_size**2])

    def forward(self, z_what: Tensor) -> tuple[Tensor, Tensor]:
        g = self.glimpse_size
        out = torch.sigmoid(rearrange(self.net(z_what), "b (c h w) -> b c h w", c=self.out_channels + 1, h=g, w=g))
        return out[:, :-1], out[:, -1:]


class Baseline(nn.Module):
    """NVIL baseline: predicts the centred learning signal of a step from its (detached) inference state."""

    def __init__(self, hidden_dim: int, width: int) -> None:
        super().__init__()
        self.net = mlp([hidden_dim, width, 1])

    def forward(self, state: Tensor) -> Tensor:
        return self.net(state).squeeze(-1)
