"""Slot Attention, the auto-encoder's output contract, its stabilisers, sequences and its input checks."""

from __future__ import annotations

import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader

from data.divergence import DivergenceError, DivergenceGuard
from perception import ObjectClassifier, SlotAttention, SlotAttentionAutoEncoder, SlotAttentionOutput
from perception.networks import BroadcastDecoder
from perception.slot_attention.autoencoder import warmup_decay
from perception.slot_attention.slot_order import order_like

TINY = dict(resolution=(12, 16), num_slots=3, slot_dim=16, slot_mlp_dim=32, feature_dim=16, encoder_channels=(8, 8),
            encoder_kernel=3, decoder_channels=(8,), decoder_kernel=3, classifier_hidden=16, warmup_steps=2)


def tiny(**overrides) -> SlotAttentionAutoEncoder:
    torch.manual_seed(0)
    return SlotAttentionAutoEncoder(**{**TINY, **overrides})


def test_slot_attention_shapes_and_slot_count_at_call_time():
    sa = SlotAttention(num_slots=4, dim=8, input_dim=6)
    out = sa(torch.randn(2, 10, 6))
    assert out.slots.shape == (2, 4, 8) and out.attn.shape == (2, 4, 10)
    assert torch.allclose(out.attn.sum(1), torch.ones(2, 10))  # softmax over slots
    assert sa(torch.randn(2, 10, 6), num_slots=6).slots.shape == (2, 6, 8)
    with pytest.raises(ValueError, match="init_slots"):
        sa(torch.randn(2, 10, 6), init_slots=torch.randn(2, 4, 7))


def test_implicit_grad_cuts_the_graph_before_the_last_iteration():
    inputs, init = torch.randn(2, 10, 8), torch.randn(2, 3, 8, requires_grad=True)
    SlotAttention(3, 8).train()(inputs, init_slots=init).slots.sum().backward()
    assert init.grad is not None and init.grad.abs().sum() > 0
    init.grad = None
    SlotAttention(3, 8, implicit_grad=True)(inputs, init_slots=init).slots.sum().backward()
    assert init.grad is None
    torch.manual_seed(0)
    plain = SlotAttention(3, 8)
    torch.manual_seed(0)
    implicit = SlotAttention(3, 8, implicit_grad=True)
    assert torch.allclose(plain(inputs, init_slots=init).slots, implicit(inputs, init_slots=init).slots)  # same forward


def test_learned_init_trains_the_queries_and_fixes_the_slot_count():
    sa = SlotAttention(3, 8, learned_init=True).train()
    out = sa(torch.randn(2, 10, 8))
    assert torch.equal(sa.initial_slots(2)[0], sa.initial_slots(2)[1])  # no sampling noise
    out.slots.sum().backward()
    assert sa.queries.grad is not None and sa.queries.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="learned_init"):
        sa(torch.randn(2, 10, 8), num_slots=4)


def test_learned_init_implies_implicit_grad_in_training():
    inputs = torch.randn(2, 10, 8)
    grads = []
    for implicit in (False, True):
        torch.manual_seed(0)
        sa = SlotAttention(3, 8, learned_init=True, implicit_grad=implicit).train()
        sa(inputs).slots.square().sum().backward()
        grads.append([p.grad for p in sa.parameters()])
    for plain, implicit in zip(*grads, strict=True):
        assert torch.allclose(plain, implicit)


def test_output_contract_and_masks():
    model = tiny()
    image = torch.rand(2, 3, 12, 16)  # non-square on purpose
    out = model(image)
    out.check_shapes()
    assert out.recon.shape == (2, 3, 12, 16) and out.masks.shape == (2, 3, 1, 12, 16)
    assert out.slots.shape == (2, 3, 16) and out.class_logits.shape == (2, 3, 4) and out.attn.shape == (2, 3, 12, 16)
    assert torch.allclose(out.masks.sum(1), torch.ones(2, 1, 12, 16), atol=1e-5)
    assert torch.allclose(out.recon, (out.masks * out.slot_rgb).sum(1))
    assert out.pred_ids.shape == (2, 12, 16) and out.pred_ids.dtype == torch.int64
    with pytest.raises(ValueError, match="masks has shape"):
        type(out)(out.recon, out.masks[:, :2], out.slot_rgb, out.slots, out.class_logits).check_shapes()


def test_coarse_broadcast_decoder_upsamples_to_the_image():
    decoder = BroadcastDecoder(8, (12, 16), 3, channels=(8, 8), kernel_size=5, strides=(2, 2))
    assert decoder.broadcast == (3, 4)  # (12, 16) / 4
    rgb, alpha = decoder(torch.randn(2, 3, 8))
    assert rgb.shape == (2, 3, 3, 12, 16) and alpha.shape == (2, 3, 1, 12, 16)
    model = tiny(decoder_strides=(2,))
    assert model.decoder.broadcast == (6, 8)
    out = model(torch.rand(2, 3, 12, 16))
    out.check_shapes()
    assert torch.allclose(out.masks.sum(1), torch.ones(2, 1, 12, 16), atol=1e-5)


def test_seeded_models_agree():
    image = torch.rand(2, 3, 12, 16)
    torch.manual_seed(1)
    a = tiny()(image).recon
    torch.manual_seed(1)
    b = tiny()(image).recon
    assert torch.equal(a, b)


def test_encode_sequence_carries_slots_from_frame_to_frame():
    model = tiny(learned_init=True).eval()
    frames = torch.rand(2, 4, 3, 12, 16)
    with torch.no_grad():
        seq = model.encode_sequence(frames)
        seq.check_shapes()
        assert seq.slots.shape == (2, 4, 3, 16) and seq.masks.shape == (2, 4, 3, 1, 12, 16)
        first = model(frames[:, 0])
        second = model(frames[:, 1], init_slots=first.slots, iters=1)  # sequence_iters defaults to SAVi's one
        model.hparams.sequence_iters = 3
        second_3 = model(frames[:, 1], init_slots=first.slots)
        seq_3 = model.encode_sequence(frames)
    assert torch.allclose(seq.slots[:, 0], first.slots, atol=1e-6)
    assert torch.allclose(seq.slots[:, 1], second.slots, atol=1e-5)
    assert torch.allclose(seq_3.slots[:, 1], second_3.slots, atol=1e-5)
    assert not torch.allclose(second.slots, second_3.slots, atol=1e-3)
    with pytest.raises(ValueError, match="B, T, C, H, W"):
        model.encode_sequence(frames[:, 0])
    with pytest.raises(ValueError, match="sequence_iters"):
        tiny(sequence_iters=0)
    with pytest.raises(ValueError, match="iters must be at least 1"):
        model(frames[:, 0], iters=0)


@pytest.mark.parametrize("reorder", [False, True])
def test_sequence_reorder_puts_back_slots_the_iterations_exchanged(monkeypatch, reorder):
    model = tiny(sequence_reorder=reorder).eval()
    attend = model.slot_attention.forward

    def exchanging(inputs, init_slots=None, iters=None):  # a carried-over frame keeps its slots, but reversed
        out = attend(inputs, init_slots=init_slots, iters=iters)
        return out if init_slots is None else SlotAttentionOutput(init_slots.flip(1), out.attn.flip(1))

    monkeypatch.setattr(model.slot_attention, "forward", exchanging)
    frames = torch.rand(2, 1, 3, 12, 16).expand(2, 4, 3, 12, 16)  # a still scene
    with torch.no_grad():
        seq = model.encode_sequence(frames)
    seq.check_shapes()
    kept = [torch.equal(seq.slots[:, t], seq.slots[:, 0]) for t in range(1, 4)]
    assert kept == ([True] * 3 if reorder else [False, True, False])


def test_order_like_recovers_a_permutation_and_permute_slots_applies_it():
    torch.manual_seed(0)
    out = tiny().eval()(torch.rand(3, 3, 12, 16))
    order = torch.stack([torch.randperm(3) for _ in range(3)])  # (B, K)
    shuffled = out.permute_slots(order)
    assert torch.equal(shuffled.recon, out.recon) and torch.equal(shuffled.slots[1, 0], out.slots[1, order[1, 0]])
    restored = shuffled.permute_slots(order_like(out.masks, shuffled.masks))
    for name in ("masks", "slot_rgb", "slots", "class_logits", "attn"):
        assert torch.equal(getattr(restored, name), getattr(out, name)), name
    with pytest.raises(ValueError, match="order"):
        out.permute_slots(order[:, :2])


def test_wrong_image_size_or_channels_is_a_clear_error():
    model = tiny()
    with pytest.raises(ValueError, match=r"3 channels at 12x16"):
        model(torch.rand(2, 3, 16, 16))
    with pytest.raises(ValueError, match=r"3 channels at 12x16"):
        model(torch.rand(2, 1, 12, 16))


def test_bad_hyperparameters_are_refused():
    with pytest.raises(ValueError, match="decay_rate"):
        tiny(decay_rate=1.5)
    with pytest.raises(ValueError, match="grad_clip_norm"):
        tiny(grad_clip_norm=0.0)
    with pytest.raises(ValueError, match="divisible"):
        tiny(decoder_strides=(8,))  # 12 rows cannot come from an upsampling by 8
    with pytest.raises(ValueError, match="num_classes"):
        ObjectClassifier(8, 0)


def test_warmup_then_decay():
    assert warmup_decay(0, 10, 0.5, 100) == pytest.approx(0.1)
    assert warmup_decay(9, 10, 0.5, 100) == pytest.approx(1.0)
    assert warmup_decay(110, 10, 0.5, 100) == pytest.approx(0.5)
    assert warmup_decay(5, 0, 0.5, 100) == pytest.approx(0.5 ** 0.05)


class GradientProbe(pl.Callback):
    """Records the global gradient norm after clipping and the learning rate set for the next step."""

    def __init__(self) -> None:
        self.norms: list[float] = []
        self.lrs: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        optimizer = trainer.optimizers[0]
        grads = [p.grad.norm() for p in pl_module.parameters() if p.grad is not None]
        if grads:
            self.norms.append(float(torch.stack(grads).norm()))
        self.lrs.append(optimizer.param_groups[0]["lr"])


def fit_steps(model, steps: int, batch: dict[str, torch.Tensor], callbacks=()) -> pl.Trainer:
    loader = DataLoader([{k: v[i] for k, v in batch.items()} for i in range(len(batch["image"]))], batch_size=4)
    trainer = pl.Trainer(max_steps=steps, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, accelerator="cpu", callbacks=list(callbacks), limit_val_batches=0)
    trainer.fit(model, loader)
    return trainer


@pytest.mark.filterwarnings("ignore:train data has no ground-truth masks")  # image-only batches on purpose
def test_gradient_clipping_and_warmup_in_training():
    batch = {"image": torch.rand(8, 3, 12, 16)}
    probe = GradientProbe()
    with pytest.warns(UserWarning, match="no ground-truth masks"):
        fit_steps(tiny(grad_clip_norm=1e-3, warmup_steps=4, lr=1e-3), 4, batch, [probe])
    assert probe.norms and max(probe.norms) <= 1e-3 * 1.01
    assert probe.lrs == pytest.approx([5e-4, 7.5e-4, 1e-3, 1e-3])  # the scheduler has stepped: next step's lr
    unclipped = GradientProbe()
    fit_steps(tiny(), 2, batch, [unclipped])
    assert max(unclipped.norms) > 1e-2


def test_a_detached_classifier_does_not_change_the_auto_encoder_through_clipping():
    torch.manual_seed(0)
    masks = torch.randint(0, 3, (8, 12, 16))
    batch = {"image": torch.rand(8, 3, 12, 16), "masks": masks, "classes": torch.randint(0, 3, (8, 2))}
    weights = {}
    for weight in (1.0, 1e-3):
        model = tiny(grad_clip_norm=1e-2, classifier_weight=weight)
        fit_steps(model, 3, batch)
        weights[weight] = torch.cat([p.detach().flatten() for n, p in model.named_parameters() if not n.startswith("classifier")])
    assert torch.equal(weights[1.0], weights[1e-3])  # they differed under one shared norm


@pytest.mark.parametrize("joint, start, step, reaches", [(False, 0, 0, False), (True, 0, 0, True), (True, 5, 4, False),
                                                         (True, 5, 5, True)])
def test_classifier_gradient_reaches_slots_only_when_joint_from_its_start_step(monkeypatch, joint, start, step, reaches):
    monkeypatch.setattr(SlotAttentionAutoEncoder, "global_step", property(lambda self: step))
    model = tiny(classifier_joint=joint, classifier_joint_start=start)
    model(torch.rand(2, 3, 12, 16)).class_logits.sum().backward()
    encoder_grad = sum(p.grad.abs().sum() for p in model.encoder.parameters() if p.grad is not None)
    assert (encoder_grad > 0) == reaches
    assert all(p.grad is not None for p in model.classifier.parameters())


def test_negative_classifier_joint_start_is_a_clear_error():
    with pytest.raises(ValueError, match="classifier_joint_start"):
        tiny(classifier_joint_start=-1)


@pytest.mark.filterwarnings("ignore:train data has no ground-truth masks")  # image-only batches on purpose
def test_a_nan_loss_stops_training_through_the_guard():
    model = tiny()
    with torch.no_grad():
        model.decoder.convs[-1].bias.fill_(float("nan"))
    with pytest.raises(DivergenceError, match="training diverged at step 0: the loss is nan"):
        fit_steps(model, 1, {"image": torch.rand(4, 3, 12, 16)}, [DivergenceGuard()])


def test_validation_without_masks_warns_and_scores_what_it_can():
    images = [{"image": torch.rand(3, 12, 16)} for _ in range(4)]
    model = tiny()
    trainer = pl.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False, accelerator="cpu")
    with pytest.warns(UserWarning, match="val data has no ground-truth masks"):
        metrics = trainer.validate(model, DataLoader(images, batch_size=2), verbose=False)[0]
    assert set(metrics) == {"val/mse"}
