"""AIR: output shapes and conventions, bad input, tracking order, the objective, and learning to count."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from data.divergence import DivergenceError
from perception.air.inference import residual_peak
from perception.air.metrics import count_accuracy, position_errors
from perception.air.model import AIR, presence_prior
from perception.air.tracking import track_order
from perception.air.transform import centres_to_pixels

TINY = dict(resolution=(24, 24), max_objects=3, glimpse_size=8, z_what_dim=8, encoder_channels=(16, 32), code_dim=64,
            hidden_dim=64, baseline_width=32, classifier_hidden=16, likelihood_std=0.4, scale_prior_mean=0.3,
            pres_prior_start=0.3, pres_prior_end=0.01, lr=2e-3, baseline_lr=2e-3, background_lr=2e-3, squash_shift=False)


def white_squares(n: int, seed: int, size: int = 24, side: int = 5, max_count: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` images (n, 3, size, size) of 1 to ``max_count`` non-touching white squares on black, and their masks."""
    rng = np.random.default_rng(seed)
    images = np.zeros((n, 3, size, size), np.float32)
    masks = np.zeros((n, size, size), np.int64)
    for i, count in enumerate(rng.integers(1, max_count + 1, n)):
        placed: list[tuple[int, int]] = []
        while len(placed) < count:
            x, y = rng.integers(0, size - side + 1, 2)
            if all(abs(x - a) > side or abs(y - b) > side for a, b in placed):
                placed.append((x, y))
                images[i, :, y : y + side, x : x + side] = 1.0
                masks[i, y : y + side, x : x + side] = len(placed)
    return torch.from_numpy(images), torch.from_numpy(masks)


def test_output_shapes_and_conventions():
    torch.manual_seed(0)
    model = AIR(**TINY).eval()
    image, _ = white_squares(4, seed=0)
    out = model(image)
    out.check_shapes()
    k, d = 3 + 1, 3 + 8  # N steps + background; z_where + z_what
    assert out.slots.shape == (4, k, d) and out.class_logits.shape == (4, k, 4) and out.attn.shape == (4, k, 24, 24)
    assert torch.allclose(out.masks.sum(1), torch.ones(4, 1, 24, 24), atol=1e-5)
    assert out.recon.min() >= 0 and out.recon.max() <= 1
    s = model.infer(image)
    absent = s.z_pres == 0
    assert torch.all(out.slots[:, :-1][absent] == 0) and torch.all(out.slots[:, -1] == 0)
    assert torch.all(s.z_pres[:, 1:] <= s.z_pres[:, :-1])  # once absent, always absent
    assert torch.equal(model(image).slots, out.slots)  # modes: deterministic


def test_sampled_pass_is_reproducible_under_a_seed():
    model = AIR(**TINY)
    image, _ = white_squares(4, seed=1)
    torch.manual_seed(3)
    terms, s = model.elbo(image, 0)
    torch.manual_seed(3)
    again, s2 = model.elbo(image, 0)  # the loss differs: the running signal statistics moved
    assert torch.equal(again.elbo, terms.elbo) and torch.equal(s2.z_pres, s.z_pres) and torch.equal(s2.z_what, s.z_what)
    torch.manual_seed(4)
    assert not torch.equal(model.elbo(image, 0)[1].z_where, s.z_where)


def test_bad_input_and_options_are_clear_errors():
    model = AIR(**TINY)
    with pytest.raises(ValueError, match="3 channels at 24x24"):
        model(torch.rand(2, 3, 32, 32))
    with pytest.raises(ValueError, match="3 channels at 24x24"):
        model(torch.rand(2, 1, 24, 24))
    with pytest.raises(ValueError, match=r"encode_sequence takes \(B, T, C, H, W\)"):
        model.encode_sequence(torch.rand(2, 3, 24, 24))
    with pytest.raises(ValueError, match="pres_prior_end must lie in"):
        AIR(**{**TINY, "pres_prior_end": 0.0})
    with pytest.raises(ValueError, match="max_objects must be at least 1"):
        AIR(**{**TINY, "max_objects": 0})
    with pytest.raises(ValueError, match="scale_prior_mean must be positive"):
        AIR(**{**TINY, "scale_prior_mean": -0.1})
    with pytest.raises(ValueError, match="unknown background_init 'mean'; choose one of median, black"):
        AIR(**{**TINY, "background_init": "mean"})
    with pytest.raises(ValueError, match="NaN or infinite"):
        model(torch.full((2, 3, 24, 24), float("nan")))
    with torch.no_grad():
        for p in model.inference.core.parameters():
            p.fill_(float("nan"))
    with pytest.raises(DivergenceError, match="the z_pres probabilities are NaN"):  # a one-line error, as the guard's
        model.infer(white_squares(2, seed=0)[0], sample=True)


@pytest.mark.filterwarnings("ignore:You are trying to `self.log\\(\\)`")  # a step outside a Trainer
@pytest.mark.filterwarnings("ignore:train data has no ground-truth masks")
def test_a_fresh_run_starts_the_background_at_the_median_frame():
    image = white_squares(5, seed=0)[0]
    image[:, 1] = 0.6  # a green table
    median, black = AIR(**TINY), AIR(**{**TINY, "background_init": "black"})
    for model in (median, black):
        model.training_step({"image": image}, 0)
    expected = image.median(dim=0).values.clamp(0.01, 0.99)
    assert torch.allclose(torch.sigmoid(median.inference.background_logits), expected, atol=1e-5)
    assert torch.allclose(torch.sigmoid(black.inference.background_logits), torch.sigmoid(torch.tensor(-4.0)))


def test_presence_prior_schedule():
    assert presence_prior(0, 0.5, 0.01, 100) == pytest.approx(0.5)
    assert presence_prior(50, 0.5, 0.01, 100) == pytest.approx((0.5 * 0.01) ** 0.5)
    assert presence_prior(1000, 0.5, 0.01, 100) == pytest.approx(0.01)


def test_track_order_follows_objects_and_gives_new_ones_free_slots():
    # frame 0: objects A (step 0) and B (step 1); frame 1: the steps swap; frame 2: C appears, A leaves
    a, b, c, off = [0.3, -0.6, -0.6], [0.3, 0.5, 0.5], [0.3, 0.6, -0.6], [0.3, 0.0, 0.0]
    z_where = torch.tensor([[[a, b, off], [b, a, off], [c, b, off]]])  # (1, 3 frames, 3 steps, 3)
    z_pres = torch.tensor([[[1.0, 1, 0], [1, 1, 0], [1, 1, 0]]])
    order = track_order(z_where, z_pres, miss_cost=0.5)  # C is 1.2 from A: a new track
    assert order[0, 0].tolist() == [0, 1, 2]
    assert order[0, 1].tolist() == [1, 0, 2]  # slot 0 keeps A, slot 1 keeps B
    assert order[0, 2, 1] == 1 and order[0, 2, 0] == 2 and order[0, 2, 2] == 0  # B stays; C takes a free slot


def test_encode_sequence_reorders_every_field_consistently():
    torch.manual_seed(0)
    model = AIR(**TINY).eval()
    frames, _ = white_squares(6, seed=2)
    seq = model.encode_sequence(frames.reshape(2, 3, 3, 24, 24))
    seq.check_shapes()
    flat = model(frames)
    for t in range(3):
        got, want = seq.slots[1, t], flat.slots[3 + t]
        order = [int(torch.nonzero((want == row).all(-1))[0]) for row in got]  # slot k of the sequence = step order[k]
        assert torch.equal(seq.masks[1, t], flat.masks[3 + t][order]) and order[-1] == 3  # background last


def test_tiny_air_learns_to_count():
    """1-2 white squares at 24x24: counting accuracy on held-out images beats 0.9 within 1400 steps (seed 0 reaches
    0.85 at 1000 steps, 0.905 at 1200 and 0.95 at 1400 on an AVX2 CPU; floating-point order differs across CPUs)."""
    torch.manual_seed(0)
    model = AIR(**{**TINY, "pres_prior_steps": 500})
    optimiser = model.configure_optimizers()
    train, _ = white_squares(2000, seed=0)
    test, test_masks = white_squares(200, seed=100)
    for step in range(1400):
        batch = train[torch.randint(0, len(train), (32,))]
        terms, _ = model.elbo(batch, step)
        optimiser.zero_grad()
        terms.loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimiser.step()
    model.eval()
    with torch.no_grad():
        s = model.infer(test)
    accuracy = count_accuracy(s.z_pres, test_masks, 2).mean().item()
    assert accuracy > 0.9, accuracy  # always guessing one count scores about 0.5
    assert position_errors(s.z_where, s.z_pres, test_masks, 2).nanmean() < 1.5  # pixels


def test_residual_peak_finds_the_strongest_blob():
    residual = torch.zeros(2, 3, 32, 32)
    residual[0, 0, 4:9, 20:25] = 1.0  # a 5-px square centred on pixel (col 22, row 6)
    residual[0, 1, 25:27, 2:4] = -0.3  # a weaker blob elsewhere: a negative residual counts by its size
    centre, height = residual_peak(residual, sigma=1.5)
    assert torch.allclose(centres_to_pixels(centre, (32, 32))[0], torch.tensor([22.0, 6.0]))
    assert height[0] > 0 and height[1] == 0  # nothing left to explain: height zero
    edge = torch.zeros(1, 3, 32, 32)
    edge[0, 2, 10:15, 28:32] = 1.0  # cut by the right edge, centre (29.5, 12)
    column, row = centres_to_pixels(residual_peak(edge, sigma=1.5)[0], (32, 32))[0].tolist()
    assert abs(column - 29.5) <= 1 and row == 12  # not pulled onto the border


def count_small_squares(propose: bool, steps: int) -> float:
    """Held-out count accuracy of a tiny AIR trained ``steps`` steps on 1 to 3 white 3-px squares at 32x32."""
    torch.manual_seed(0)
    model = AIR(**{**TINY, "resolution": (32, 32), "scale_prior_mean": 0.15, "scale_prior_std": 0.05,
                   "pres_prior_steps": steps // 2, "propose_windows": propose, "squash_shift": True})
    optimiser = model.configure_optimizers()
    train, _ = white_squares(1000, seed=0, size=32, side=3, max_count=3)
    test, test_masks = white_squares(200, seed=100, size=32, side=3, max_count=3)
    for step in range(steps):
        terms, _ = model.elbo(train[torch.randint(0, len(train), (32,))], step)
        optimiser.zero_grad()
        terms.loss.backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        return count_accuracy(model.infer(test).z_pres, test_masks, 3).mean().item()


def test_window_proposals_let_air_count_objects_it_cannot_find_alone():
    """3-px objects on a 32x32 image: AIR's core rarely lands a window on one by chance; centred on the residual
    peak, the windows start on the objects (then REINFORCE needs ~400 steps to stop at the right count)."""
    steps = 500
    proposed, plain = count_small_squares(True, steps), count_small_squares(False, steps)
    assert proposed > 0.9, proposed
    assert plain < proposed - 0.3, (plain, proposed)
