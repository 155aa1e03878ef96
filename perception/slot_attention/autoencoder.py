"""Slot Attention auto-encoder (Locatello et al., 2020) as a LightningModule, with an object classifier."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from einops import rearrange
from torch import Tensor, nn
from torch.nn import functional as F

from perception.classifier import ObjectClassifier
from perception.networks import BroadcastDecoder, CNNEncoder
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput
from perception.slot_attention.attention import SlotAttention
from perception.slot_attention.slot_order import order_like


def warmup_decay(step: int, warmup_steps: int, decay_rate: float, decay_steps: int) -> float:
    """Learning-rate factor: linear warm-up to 1, then ``decay_rate ** ((step - warmup) / decay_steps)``."""
    warmup = min(1.0, (step + 1) / warmup_steps) if warmup_steps > 0 else 1.0
    return warmup * decay_rate ** (max(0, step - warmup_steps) / decay_steps)


def keras_init(module: nn.Module) -> None:
    """The reference's Keras defaults: Glorot-uniform weights, zero biases, orthogonal GRU recurrent weights.

    PyTorch's defaults give ~3x smaller attention logits at the start, which keeps the slots symmetric longer.
    """
    if isinstance(module, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.GRUCell):
        nn.init.xavier_uniform_(module.weight_ih)
        nn.init.orthogonal_(module.weight_hh)
        nn.init.zeros_(module.bias_ih)
        nn.init.zeros_(module.bias_hh)


class SlotAttentionAutoEncoder(ObjectCentricModule):
    """CNN encoder -> Slot Attention -> spatial-broadcast decoder, trained on pixel MSE; plus a slot classifier.

    Args:
        resolution: input (H, W).
        in_channels: image channels.
        num_slots: K.
        slot_dim: slot size D.
        slot_mlp_dim: hidden width of the residual slot MLP.
        iters: Slot Attention iterations.
        sequence_iters: iterations on every frame after the first in ``encode_sequence``, whose slots start
            from the previous frame's (as in SAVi); fewer iterations exchange fewer slots between objects.
        sequence_reorder: in ``encode_sequence``, put each later frame's slots in the order of the previous
            frame's (Hungarian on soft-mask overlap, :func:`perception.slot_attention.order_like`), for models whose
            iterations exchange slots between objects; the masks are unchanged, only their order.
        feature_dim: size of the encoder's output vectors.
        encoder_channels: channels of the encoder conv layers.
        encoder_kernel: encoder kernel size.
        encoder_strides: encoder strides (default all 1).
        decoder_channels: channels of the decoder's hidden layers.
        decoder_kernel: decoder kernel size.
        decoder_strides: decoder upsampling per hidden layer (default all 1: broadcast at full resolution).
        implicit_grad: detach the slots before the last iteration (Chang et al., 2022).
        learned_init: learnable slot queries (BO-QSA) instead of Gaussian samples.
        num_classes: number of object classes (the classifier adds "empty").
        classifier_hidden: hidden width of the classifier.
        classifier_joint: let the classifier loss reach the slots (joint training); otherwise it trains on
            detached (frozen) slots and leaves the auto-encoder unchanged.
        classifier_joint_start: with ``classifier_joint``, the training step from which the classifier loss
            reaches the slots; before it the classifier trains on detached slots. Its labels come from matching
            the predicted masks, which are meaningless until the segmentation forms: joint from step 0 keeps
            the sprite auto-encoder on its empty-frame plateau.
        classifier_weight: weight of the classifier loss.
        lr: peak Adam learning rate.
        warmup_steps: linear warm-up steps (0 disables).
        decay_rate: learning-rate factor per ``decay_steps`` after the warm-up.
        decay_steps: steps per ``decay_rate`` factor.
        grad_clip_norm: clip the gradient norm to this value (``None`` disables); a classifier on detached slots
            is clipped on its own.
        compile: compile the encoder, Slot Attention and decoder in place (``nn.Module.compile``).
    """

    def __init__(
        self,
        resolution: tuple[int, int] = (64, 64),
        in_channels: int = 3,
        num_slots: int = 7,
        slot_dim: int = 64,
        slot_mlp_dim: int = 128,
        iters: int = 3,
        sequence_iters: int = 1,
        sequence_reorder: bool = False,
        feature_dim: int = 64,
        encoder_channels: Sequence[int] = (32, 32, 32, 32),
        encoder_kernel: int = 5,
        encoder_strides: Sequence[int] | None = None,
        decoder_channels: Sequence[int] = (32, 32, 32),
        decoder_kernel: int = 5,
        decoder_strides: Sequence[int] | None = None,
        implicit_grad: bool = False,
        learned_init: bool = False,
        num_classes: int = 3,
        classifier_hidden: int = 64,
        classifier_joint: bool = False,
        classifier_joint_start: int = 0,
        classifier_weight: float = 1.0,
        lr: float = 4e-4,
        warmup_steps: int = 10_000,
        decay_rate: float = 0.5,
        decay_steps: int = 100_000,
        grad_clip_norm: float | None = None,
        compile: bool = False,
    ) -> None:
        super().__init__()
        if lr <= 0 or decay_steps <= 0 or not 0 < decay_rate <= 1 or warmup_steps < 0:
            raise ValueError(f"need lr > 0, decay_steps > 0, 0 < decay_rate <= 1, warmup_steps >= 0; got {lr}, "
                             f"{decay_steps}, {decay_rate}, {warmup_steps}")
        if classifier_joint_start < 0:
            raise ValueError(f"classifier_joint_start must be at least 0, got {classifier_joint_start}")
        if sequence_iters < 1:
            raise ValueError(f"sequence_iters must be at least 1, got {sequence_iters}")
        if grad_clip_norm is not None and grad_clip_norm <= 0:
            raise ValueError(f"grad_clip_norm must be positive or None, got {grad_clip_norm}")
        self.save_hyperparameters()
        resolution = (int(resolution[0]), int(resolution[1]))
        self.encoder = CNNEncoder(resolution, in_channels, encoder_channels, encoder_kernel, encoder_strides, feature_dim)
        self.slot_attention = SlotAttention(
            num_slots, slot_dim, feature_dim, iters, slot_mlp_dim, implicit_grad=implicit_grad, learned_init=learned_init
        )
        self.decoder = BroadcastDecoder(slot_dim, resolution, in_channels, decoder_channels, decoder_kernel, decoder_strides)
        self.classifier = ObjectClassifier(slot_dim, num_classes, classifier_hidden)
        self.apply(keras_init)

    def configure_model(self) -> None:
        if self.hparams.compile:
            for module in (self.encoder, self.slot_attention, self.decoder):
                module.compile()

    def forward(self, image: Tensor, init_slots: Tensor | None = None, iters: int | None = None) -> ObjectsOutput:
        """Decompose images (B, C, H, W) in [0, 1]; ``init_slots`` (B, K, D) overrides the slot initialisation and
        ``iters`` the number of Slot Attention iterations."""
        self.check_images(image)
        features = self.encoder(image * 2.0 - 1.0)  # (B, N, F)
        bound = self.slot_attention(features, init_slots=init_slots, iters=iters)
        slot_rgb, alpha = self.decoder(bound.slots)  # (B, K, C, H, W), (B, K, 1, H, W)
        masks = alpha.softmax(dim=1)
        h, w = self.encoder.feature_resolution
        slots_for_classes = bound.slots if self.classifier_reaches_slots else bound.slots.detach()
        return ObjectsOutput(
            recon=(masks * slot_rgb).sum(dim=1),
            masks=masks,
            slot_rgb=slot_rgb,
            slots=bound.slots,
            class_logits=self.classifier(slots_for_classes),
            attn=rearrange(bound.attn, "b k (h w) -> b k h w", h=h, w=w),
        )

    @property
    def classifier_reaches_slots(self) -> bool:
        return self.hparams.classifier_joint and self.global_step >= self.hparams.classifier_joint_start

    def encode_sequence(self, frames: Tensor) -> ObjectsOutput:
        """Decompose sequences (B, T, C, H, W), each frame's slots initialised from the previous frame's (SAVi) and
        refined for ``sequence_iters`` iterations (and, with ``sequence_reorder``, put back in its order).

        Returns an output whose fields carry (B, T) leading dims; slot k follows one object through time.
        """
        self.check_images(frames)
        if frames.dim() != 5:
            raise ValueError(f"encode_sequence takes (B, T, C, H, W) frames, got {tuple(frames.shape)}")
        outputs: list[ObjectsOutput] = []
        slots = None
        for t in range(frames.shape[1]):
            out = self(frames[:, t], init_slots=slots, iters=None if slots is None else self.hparams.sequence_iters)
            if outputs and self.hparams.sequence_reorder:
                out = out.permute_slots(order_like(outputs[-1].masks, out.masks))
            slots = out.slots
            outputs.append(out)
        return ObjectsOutput(
            **{name: torch.stack([getattr(o, name) for o in outputs], dim=1) for name in ObjectsOutput.__dataclass_fields__}
        )

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        image = batch["image"]
        out = self(image)
        out.check_shapes()
        mse = F.mse_loss(out.recon, image)
        loss = mse
        if self.has_masks(batch, "train"):
            _, labels = self.slot_targets(out, batch)
            class_loss = self.classification_loss(out, labels)
            loss = loss + self.hparams.classifier_weight * class_loss
            self.log("train/class_loss", class_loss)
        self.log_dict({"train/loss": loss, "train/mse": mse}, prog_bar=True)
        return loss

    def configure_optimizers(self):
        optimizer = torch.optim.Adam(self.parameters(), lr=self.hparams.lr)
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimizer,
            lambda step: warmup_decay(step, self.hparams.warmup_steps, self.hparams.decay_rate, self.hparams.decay_steps),
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

    def on_before_optimizer_step(self, optimizer) -> None:
        norms = [p.grad.detach().norm() for p in self.parameters() if p.grad is not None]
        if norms:
            self.log("train/grad_norm", torch.stack(norms).norm())
        self.log("train/lr", optimizer.param_groups[0]["lr"])
