"""Rerun views of slot decompositions: a training callback and whole-trajectory recordings.

Entity layout, under a prefix (``val`` during training, ``episode_<e>`` for trajectories):
``image``, ``recon`` (RGB), ``slots`` (SegmentationImage, id k = slot k, labelled by an AnnotationContext),
``slot_<k>/recon`` (slot k's own masked image), ``slot_<k>/attention`` (attention map), and ``metrics/<name>``
scalars for the training curves.
"""

from __future__ import annotations

import colorsys
import os
from collections.abc import Sequence

import lightning.pytorch as pl
import numpy as np
import rerun as rr
import torch
from torch.nn import functional as F
from tqdm import tqdm

from data.recording import RecordingCallback
from perception.encode import encode_episode, episode_frames
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput

APPLICATION_ID = "daft-perception"


def slot_colours(num_slots: int) -> np.ndarray:
    """(K, 3) uint8 well-separated colours, one per slot."""
    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(k / num_slots, 0.75, 0.95)] for k in range(num_slots)], np.uint8)


def to_hwc(image: torch.Tensor) -> np.ndarray:
    """(C, H, W) float in [0, 1] -> (H, W, C) uint8."""
    return (image.clamp(0, 1) * 255).round().byte().permute(1, 2, 0).cpu().numpy()


def annotation(num_slots: int, labels: Sequence[str] | None = None) -> rr.AnnotationContext:
    """Slot k -> id k with its colour and label (default ``slot k``)."""
    labels = labels or [f"slot {k}" for k in range(num_slots)]
    return rr.AnnotationContext([rr.AnnotationInfo(id=k, label=labels[k], color=c.tolist()) for k, c in enumerate(slot_colours(num_slots))])


def log_decomposition(rec: rr.RecordingStream, prefix: str, image: torch.Tensor, out: ObjectsOutput,
                      model: ObjectCentricModule) -> None:
    """Log one frame: ``image`` (C, H, W) and its unbatched output (fields without a leading batch axis)."""
    rec.log(f"{prefix}/image", rr.Image(to_hwc(image)))
    rec.log(f"{prefix}/recon", rr.Image(to_hwc(out.recon)))
    rec.log(f"{prefix}/slots", rr.SegmentationImage(out.pred_ids.cpu().numpy().astype(np.uint16)))
    h, w = image.shape[-2:]
    for k in range(out.slots.shape[0]):
        rec.log(f"{prefix}/slot_{k}/recon", rr.Image(to_hwc(out.masks[k] * out.slot_rgb[k])))
        if out.attn is not None:
            attn = out.attn[k][None, None].float()
            attn = F.interpolate(attn / attn.max().clamp(min=1e-8), (h, w), mode="nearest")[0, 0]
            rec.log(f"{prefix}/slot_{k}/attention", rr.Image((attn * 255).round().byte().cpu().numpy()))
    model.log_extra_views(rec, prefix, image, out)


def _unbatch(out: ObjectsOutput, index: int | tuple[int, ...]) -> ObjectsOutput:
    return ObjectsOutput(**{k: (v[index] if v is not None else None) for k, v in vars(out).items()})


class RerunCallback(RecordingCallback):
    """At each validation, log a few held-out images, their decomposition and the metric curves to a ``.rrd`` file.

    Args:
        path: the ``.rrd`` file to write; ``None`` switches the callback off.
        num_images: held-out images logged per validation (the first of validation loader 0).
    """

    application_id = APPLICATION_ID

    def __init__(self, path: str | None = None, num_images: int = 4) -> None:
        super().__init__(path)
        self.num_images = num_images
        self.images: torch.Tensor | None = None

    def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0) -> None:
        if self.rec is not None and self.images is None and dataloader_idx == 0:
            self.images = batch["image"][: self.num_images].detach().clone()

    @torch.no_grad()
    def on_validation_end(self, trainer: pl.Trainer, pl_module: ObjectCentricModule) -> None:
        if self.rec is None or self.images is None or trainer.sanity_checking:
            return
        self.rec.set_time("step", sequence=trainer.global_step)
        out = pl_module(self.images.to(pl_module.device))
        self.rec.log("val", annotation(out.slots.shape[1]), static=True)
        for i in range(out.slots.shape[0]):
            log_decomposition(self.rec, f"val/image_{i}", self.images[i], _unbatch(out, i), pl_module)
        self.log_metrics(trainer)
        self.rec.flush()


def show_episodes(model: ObjectCentricModule, data_path: str | os.PathLike, episodes: Sequence[int], out_path: str | os.PathLike,
                  class_names: Sequence[str], resize: str | None = None) -> None:
    """Record the slot decomposition of whole episodes over time (timeline ``frame``), slots labelled by class."""
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.save(str(out_path))
    names = [*class_names, "empty"]
    for e, _, _, batch in tqdm(episode_frames(data_path, model, resize, episodes), total=len(episodes), desc="show",
                               unit="episode", disable=None):  # None: shown on a terminal only
        out, _ = encode_episode(model, batch)
        classes = out.class_logits.argmax(-1)  # (T, K)
        for t in range(out.slots.shape[0]):
            rec.set_time("frame", sequence=t)
            labels = [f"slot {k}: {names[c]}" for k, c in enumerate(classes[t].tolist())]
            rec.log(f"episode_{e}", annotation(out.slots.shape[1], labels))
            log_decomposition(rec, f"episode_{e}", batch["image"][t], _unbatch(out, t), model)
    rec.flush()
    rec.disconnect()
