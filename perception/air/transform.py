"""Spatial transformer of AIR: glimpse windows placed by ``z_where = (scale, x, y)``.

Coordinates follow ``torch.nn.functional.affine_grid`` with ``align_corners=False``: the image spans [-1, 1]
in x (left to right) and y (top to bottom); a window of scale ``s`` centred at ``(x, y)`` covers
``[x - s, x + s] x [y - s, y + s]``, i.e. ``s`` times the image width and height.
"""

from __future__ import annotations

import torch
from einops import rearrange
from torch import Tensor
from torch.nn import functional as F

#: Smallest window scale the transformer accepts (fraction of the image side); keeps 1 / s finite.
MIN_SCALE = 0.02


def _theta(z_where: Tensor, inverse: bool) -> Tensor:
    """(M, 3) z_where -> (M, 2, 3) affine maps: window -> image (``inverse=False``) or image -> window."""
    s, x, y = z_where.unbind(-1)
    s = s.clamp(min=MIN_SCALE)
    zero = torch.zeros_like(s)
    if inverse:
        rows = [torch.stack([1 / s, zero, -x / s], -1), torch.stack([zero, 1 / s, -y / s], -1)]
    else:
        rows = [torch.stack([s, zero, x], -1), torch.stack([zero, s, y], -1)]
    return torch.stack(rows, -2)


def _flat(z_where: Tensor, tensor: Tensor) -> tuple[Tensor, Tensor, tuple[int, ...]]:
    if z_where.shape[-1] != 3 or tuple(z_where.shape[:-1]) != tuple(tensor.shape[: z_where.dim() - 1]):
        raise ValueError(f"z_where must be (..., 3) with the leading dims of the images; got {tuple(z_where.shape)} "
                         f"for {tuple(tensor.shape)}")
    lead = tuple(z_where.shape[:-1])
    return z_where.reshape(-1, 3), tensor.reshape(-1, *tensor.shape[len(lead):]), lead


def render(glimpse: Tensor, z_where: Tensor, size: tuple[int, int]) -> Tensor:
    """Place glimpses (..., C, g, g) into empty images (..., C, H, W) at the windows ``z_where`` (..., 3)."""
    where, flat, lead = _flat(z_where, glimpse)
    grid = F.affine_grid(_theta(where, inverse=True), [flat.shape[0], flat.shape[1], *size], align_corners=False)
    return F.grid_sample(flat, grid, align_corners=False, padding_mode="zeros").reshape(*lead, flat.shape[1], *size)


def extract(image: Tensor, z_where: Tensor, glimpse_size: int) -> Tensor:
    """Read the windows ``z_where`` (..., 3) of images (..., C, H, W) as glimpses (..., C, g, g)."""
    where, flat, lead = _flat(z_where, image)
    grid = F.affine_grid(_theta(where, inverse=False), [flat.shape[0], flat.shape[1], glimpse_size, glimpse_size],
                         align_corners=False)
    out = F.grid_sample(flat, grid, align_corners=False, padding_mode="zeros")
    return out.reshape(*lead, flat.shape[1], glimpse_size, glimpse_size)


def window_boxes(z_where: Tensor, size: tuple[int, int]) -> Tensor:
    """(..., 3) z_where -> (..., 4) boxes (x_min, y_min, width, height) in pixels of an (H, W) image."""
    h, w = size
    s, x, y = z_where.unbind(-1)
    half_w, half_h = s * w / 2, s * h / 2
    cx, cy = (x + 1) * w / 2, (y + 1) * h / 2  # pixel-edge coordinates: pixel j spans [j, j + 1)
    return torch.stack([cx - half_w, cy - half_h, 2 * half_w, 2 * half_h], -1)


def centres_to_pixels(xy: Tensor, size: tuple[int, int]) -> Tensor:
    """(..., 2) normalised (x, y) centres -> (..., 2) (column, row) in pixel-index units (pixel j's centre is j)."""
    h, w = size
    scale = torch.tensor([w / 2, h / 2], dtype=xy.dtype, device=xy.device)
    return (xy + 1) * scale - 0.5


def mask_centres(masks: Tensor, num_objects: int) -> tuple[Tensor, Tensor]:
    """Centroids of ground-truth instance masks (B, H, W) -> ((B, O, 2) (column, row) pixels, (B, O) visible)."""
    onehot = F.one_hot(masks.long(), num_objects + 1)[..., 1:].float()  # (B, H, W, O)
    area = onehot.sum((1, 2))  # (B, O)
    rows = torch.arange(masks.shape[-2], dtype=torch.float32, device=masks.device)
    cols = torch.arange(masks.shape[-1], dtype=torch.float32, device=masks.device)
    row = torch.einsum("bhwo,h->bo", onehot, rows) / area.clamp(min=1)
    col = torch.einsum("bhwo,w->bo", onehot, cols) / area.clamp(min=1)
    return rearrange([col, row], "two b o -> b o two"), area > 0
