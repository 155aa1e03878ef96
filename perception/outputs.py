"""The typed output every perception model returns, so metrics, encoding and views stay model-agnostic."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor


@dataclass(frozen=True)
class ObjectsOutput:
    """Per-object decomposition of images; leading dims ``...`` are (B,) for frames or (B, T) for sequences.

    Attributes:
        recon: (..., C, H, W) reconstructed image in [0, 1] scale.
        masks: (..., K, 1, H, W) per-object masks, summing to 1 over K at every pixel.
        slot_rgb: (..., K, C, H, W) each object's own image before masking.
        slots: (..., K, D) object feature vectors.
        class_logits: (..., K, num_classes + 1) logits, the last class meaning "empty".
        attn: (..., K, h, w) attention over the feature map (or ``None`` for models without one).
    """

    recon: Tensor
    masks: Tensor
    slot_rgb: Tensor
    slots: Tensor
    class_logits: Tensor
    attn: Tensor | None = None

    @property
    def pred_ids(self) -> Tensor:
        """(..., H, W) int64 index of the object owning each pixel (argmax of the masks)."""
        return self.masks.squeeze(-3).argmax(-3)

    def check_shapes(self) -> None:
        """Raise ValueError when the fields disagree on batch, object count, channels or image size."""
        lead, (k, d) = self.slots.shape[:-2], self.slots.shape[-2:]
        n = len(lead)
        c, h, w = self.recon.shape[n:]
        expected = {
            "recon": (*lead, c, h, w),
            "masks": (*lead, k, 1, h, w),
            "slot_rgb": (*lead, k, c, h, w),
            "slots": (*lead, k, d),
        }
        for name, shape in expected.items():
            if tuple(getattr(self, name).shape) != shape:
                raise ValueError(f"{name} has shape {tuple(getattr(self, name).shape)}, expected {shape}")
        if tuple(self.class_logits.shape[:-1]) != (*lead, k):
            raise ValueError(f"class_logits has shape {tuple(self.class_logits.shape)}, expected {(*lead, k, 'C')}")
        if self.attn is not None and tuple(self.attn.shape[: n + 1]) != (*lead, k):
            raise ValueError(f"attn has shape {tuple(self.attn.shape)}, expected {(*lead, k, 'h', 'w')}")

    def permute_slots(self, order: Tensor) -> ObjectsOutput:
        """Frames (B, K, ...) with slot k taken from slot ``order[b, k]``; ``order`` is (B, K) int64."""
        if order.shape != self.slots.shape[:2] or self.slots.dim() != 3:
            raise ValueError(f"order {tuple(order.shape)} must be (B, K) of frame slots {tuple(self.slots.shape)}")
        batch = torch.arange(order.shape[0], device=order.device)[:, None]
        per_slot = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "recon"}
        return replace(self, **{name: v[batch, order] for name, v in per_slot.items() if v is not None})

    def detach(self) -> ObjectsOutput:
        """The same output cut from the graph."""
        return ObjectsOutput(**{f.name: v.detach() if (v := getattr(self, f.name)) is not None else None for f in fields(self)})
