"""AIR's spatial transformer: glimpses land where z_where says, and reading them back recovers them."""

from __future__ import annotations

import pytest
import torch

from perception.air.transform import centres_to_pixels, extract, mask_centres, render, window_boxes


def blob(size: int = 12) -> torch.Tensor:
    """(1, size, size) smooth bump: interpolation errors stay small and its centroid is the glimpse centre."""
    r = torch.linspace(-1, 1, size)
    return torch.exp(-4 * (r[:, None] ** 2 + r[None] ** 2))[None]


@pytest.mark.parametrize("z_where", [(0.5, 0.0, 0.0), (0.4, -0.3, 0.5), (0.6, 0.35, -0.2)])
def test_render_places_the_glimpse_at_z_where(z_where):
    where = torch.tensor([z_where])
    placed = render(torch.ones(1, 1, 8, 8), where, (64, 64))[0, 0]  # (64, 64)
    rows, cols = torch.nonzero(placed > 0.5, as_tuple=True)
    x0, y0, w, h = window_boxes(where, (64, 64))[0].tolist()
    assert abs(cols.min().item() - x0) <= 1 and abs(cols.max().item() + 1 - (x0 + w)) <= 1
    assert abs(rows.min().item() - y0) <= 1 and abs(rows.max().item() + 1 - (y0 + h)) <= 1
    assert w == pytest.approx(z_where[0] * 64)
    centre = torch.stack([cols.float().mean(), rows.float().mean()])
    expected = centres_to_pixels(where[:, 1:], (64, 64))[0]
    assert torch.allclose(centre, expected, atol=0.6)


def test_render_then_extract_round_trip():
    glimpse = blob()[None].repeat(3, 1, 1, 1)  # (3, 1, 12, 12)
    where = torch.tensor([[0.5, 0.0, 0.0], [0.4, -0.4, 0.3], [0.7, 0.2, -0.1]])
    image = render(glimpse, where, (48, 48))
    back = extract(image, where, 12)
    assert back.shape == glimpse.shape
    assert (back - glimpse).abs().max() < 0.1 and (back - glimpse).abs().mean() < 0.02  # two bilinear resamplings
    wrong = extract(image, where.roll(1, dims=0), 12)
    assert (wrong - glimpse).abs().max() > 0.5  # another window does not recover it


def test_leading_dims_and_shape_errors():
    glimpse = torch.rand(2, 3, 3, 6, 6)
    where = torch.tensor([0.5, 0.1, -0.1]).expand(2, 3, 3)
    assert render(glimpse, where, (20, 24)).shape == (2, 3, 3, 20, 24)
    assert extract(torch.rand(2, 3, 3, 20, 24), where, 5).shape == (2, 3, 3, 5, 5)
    with pytest.raises(ValueError, match="z_where must be"):
        render(glimpse, torch.zeros(2, 3, 2), (20, 24))
    with pytest.raises(ValueError, match="z_where must be"):
        extract(torch.rand(4, 3, 20, 24), torch.zeros(2, 3), 5)


def test_mask_centres_are_pixel_centroids():
    masks = torch.zeros(1, 10, 10, dtype=torch.long)
    masks[0, 2:5, 6:9] = 1  # rows 2-4, columns 6-8
    centres, visible = mask_centres(masks, 2)
    assert centres[0, 0].tolist() == [7.0, 3.0]
    assert visible.tolist() == [[True, False]]
