"""Rerun views of slot decompositions: a training callback and whole-trajectory recordings.

Entity layout, under a prefix (``val/image_<i>`` during training, ``episode_<e>`` for trajectories):
``image``, ``recon`` (RGB), ``slots`` (SegmentationImage, id k = slot k), ``objects`` (the same, only the slots
the classifier calls an object; the rest transparent), ``labels`` (Points2D on each object slot, labelled
``k: class``), ``slot_<k>/recon`` (slot k's own masked image), ``slot_<k>/region`` (the pixels slot k wins),
``slot_<k>/attention`` (attention map), ``slot_<k>/label``, and ``metrics/<name>`` scalars for the training
curves. The prefix holds an AnnotationContext (slot k's colour and ``slot k: class``), and each file a blueprint
that lays these out.
"""

from __future__ import annotations

import colorsys
import os
from collections.abc import Sequence

import lightning.pytorch as pl
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch
from torch.nn import functional as F
from tqdm import tqdm

from data.output import close_stream, file_stream, send_blueprint
from data.recording import RecordingCallback
from perception.encode import encode_episode, episode_frames
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput

APPLICATION_ID = "daft-perception"
WHITE = (255, 255, 255)
SCORES = ("fg_ari", "class_acc", "tracking", "count_acc")  # metrics in [0, 1], plotted apart from the losses


def slot_colours(num_slots: int) -> np.ndarray:
    """(K, 3) uint8 well-separated colours, one per slot."""
    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(k / num_slots, 0.75, 0.95)] for k in range(num_slots)], np.uint8)


def to_hwc(image: torch.Tensor) -> np.ndarray:
    """(C, H, W) float in [0, 1] -> (H, W, C) uint8."""
    return (image.clamp(0, 1) * 255).round().byte().permute(1, 2, 0).cpu().numpy()


def annotation(labels: Sequence[str]) -> rr.AnnotationContext:
    """Slot k -> id k with its colour and ``labels[k]``; id K (no object) is transparent."""
    colours = slot_colours(len(labels))
    infos = [rr.AnnotationInfo(id=k, label=label, color=c.tolist()) for k, (label, c) in enumerate(zip(labels, colours))]
    return rr.AnnotationContext([*infos, rr.AnnotationInfo(id=len(labels), label="no object", color=[0, 0, 0, 0])])


def slot_names(out: ObjectsOutput, class_names: Sequence[str] | None) -> list[str | None]:
    """Per slot of an unbatched output: its predicted class name, or None where it is "empty" (or no names)."""
    if class_names is None:
        return [None] * out.slots.shape[0]
    classes = out.class_logits.argmax(-1).tolist()
    return [class_names[c] if c < len(class_names) else None for c in classes]


def log_decomposition(rec: rr.RecordingStream, prefix: str, image: torch.Tensor, out: ObjectsOutput,
                      model: ObjectCentricModule, class_names: Sequence[str] | None = None) -> None:
    """Log one frame: ``image`` (C, H, W) and its unbatched output (fields without a leading batch axis), slots
    labelled by the class the classifier gives them (one of ``class_names``, or "empty")."""
    num_slots = out.slots.shape[0]
    names = slot_names(out, class_names)
    rec.log(prefix, annotation([f"slot {k}: {n or 'empty'}" if class_names else f"slot {k}" for k, n in enumerate(names)]))
    rec.log(f"{prefix}/image", rr.Image(to_hwc(image)))
    rec.log(f"{prefix}/recon", rr.Image(to_hwc(out.recon)))
    ids = out.pred_ids.cpu().numpy().astype(np.uint16)  # (H, W)
    rec.log(f"{prefix}/slots", rr.SegmentationImage(ids))
    objects = [k for k, n in enumerate(names) if n is not None and (ids == k).any()]
    rec.log(f"{prefix}/objects", rr.SegmentationImage(np.where(np.isin(ids, objects), ids, num_slots).astype(np.uint16),
                                                      opacity=0.6))
    # each object's label where its mask peaks inside the pixels it wins (its argmax region may be scattered);
    # white text, which reads on any slot colour
    alpha = out.masks[:, 0].float().cpu().numpy()  # (K, H, W)
    peaks = {k: np.array(np.unravel_index(np.where(ids == k, alpha[k], -1).argmax(), ids.shape))[::-1] + 0.5
             for k in objects}  # (x, y)
    rec.log(f"{prefix}/labels", rr.Points2D([peaks[k] for k in objects], labels=[f"{k}: {names[k]}" for k in objects],
                                            colors=WHITE, radii=0.4, show_labels=True))
    h, w = image.shape[-2:]
    for k in range(num_slots):
        rec.log(f"{prefix}/slot_{k}/recon", rr.Image(to_hwc(out.masks[k] * out.slot_rgb[k])))
        # the pixels slot k wins, tinted in its colour: a slot of the (dark) background is otherwise a black square
        rec.log(f"{prefix}/slot_{k}/region", rr.SegmentationImage(np.where(ids == k, k, num_slots).astype(np.uint16),
                                                                  opacity=0.35))
        if class_names:  # the class at the top, "empty" included: each slot view says what the classifier makes of it
            rec.log(f"{prefix}/slot_{k}/label", rr.Points2D([[w / 2, 1]], labels=[names[k] or "empty"], colors=WHITE,
                                                            radii=0.01, show_labels=True))
        if out.attn is not None:
            attn = out.attn[k][None, None].float()
            attn = F.interpolate(attn / attn.max().clamp(min=1e-8), (h, w), mode="nearest")[0, 0]
            rec.log(f"{prefix}/slot_{k}/attention", rr.Image((attn * 255).round().byte().cpu().numpy()))
    model.log_extra_views(rec, prefix, image, out)


def frame_views(prefix: str, num_slots: int, slot_views: dict[str, str], name: str,
                size: tuple[int, int]) -> rrb.Container:
    """The layout of one frame's entities: frame, reconstruction, slot map and objects on top; below, a tab per
    kind of per-slot image (``slot_views``: entity name -> tab name), each a grid with a view per slot. Views of
    frame-sized images (``size``, H x W) show exactly the image, whatever labels stick out of it."""
    bounds = rrb.VisualBounds2D(x_range=[0, size[1]], y_range=[0, size[0]])

    def view(title: str, *entities: str, framed: bool = True) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=prefix, contents=[f"{prefix}/{e}" for e in entities], name=title,
                                 visual_bounds=bounds if framed else None)

    def slot(k: int, entity: str) -> rrb.Spatial2DView:  # the slot's region and class over its own image
        extra = [f"slot_{k}/region", f"slot_{k}/label"] if entity == "recon" else []
        return view(f"slot {k}", f"slot_{k}/{entity}", *extra, framed=entity in ("recon", "attention"))

    top = rrb.Horizontal(view("frame", "image"), view("reconstruction", "recon"),
                         view("slot map (slot k = colour k)", "slots"),
                         view("objects: slots with a class", "image", "objects", "labels", "boxes"))
    columns = int(np.ceil(num_slots / 2)) if num_slots > 6 else num_slots  # at most two rows of slots
    tabs = rrb.Tabs(*(rrb.Grid(*(slot(k, entity) for k in range(num_slots)), grid_columns=columns, name=tab)
                      for entity, tab in slot_views.items()))
    return rrb.Vertical(top, tabs, row_shares=[1, 1], name=name)


def layout(timeline: str, *parts: rrb.Container | rrb.View) -> rrb.Blueprint:
    """A blueprint of ``parts`` as tabs, the side panels folded away so the views get the room, paused on
    ``timeline`` (the play bar stays)."""
    return rrb.Blueprint(rrb.Tabs(*parts), rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline=timeline, play_state="paused"))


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
        self.laid_out = False  # the blueprint is sent with the first views

    def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0) -> None:
        if self.rec is not None and self.images is None and dataloader_idx == 0:
            self.images = batch["image"][: self.num_images].detach().clone()

    @torch.no_grad()
    def on_validation_end(self, trainer: pl.Trainer, pl_module: ObjectCentricModule) -> None:
        if self.rec is None or self.images is None or trainer.sanity_checking:
            return
        self.rec.set_time("step", sequence=trainer.global_step)
        out = pl_module(self.images.to(pl_module.device))
        if not self.laid_out:
            size = tuple(self.images.shape[-2:])
            frames = [frame_views(f"val/image_{i}", out.slots.shape[1], slot_views(pl_module, out), f"image {i}", size)
                      for i in range(out.slots.shape[0])]
            scores = [f"metrics/val/{name}" for name in SCORES]
            rest = ["metrics/**", *(f"- {s}" for s in scores)]
            curves = rrb.Horizontal(rrb.TimeSeriesView(origin="metrics", contents=scores, name="validation scores"),
                                    rrb.TimeSeriesView(origin="metrics", contents=rest, name="losses and errors"), name="metrics")
            send_blueprint(self.rec, layout("step", *frames, curves))
            self.laid_out = True
        class_names = getattr(getattr(trainer, "datamodule", None), "class_names", None)
        for i in range(out.slots.shape[0]):
            log_decomposition(self.rec, f"val/image_{i}", self.images[i], _unbatch(out, i), pl_module, class_names)
        self.log_metrics(trainer)
        self.rec.flush()


def slot_views(model: ObjectCentricModule, out: ObjectsOutput) -> dict[str, str]:
    """The per-slot entities a model's output gives (entity name -> tab name), for :func:`frame_views`."""
    views = {"recon": "slot images"} | ({"attention": "attention"} if out.attn is not None else {})
    return views | model.slot_views


def show_episodes(model: ObjectCentricModule, data_path: str | os.PathLike, episodes: Sequence[int], out_path: str | os.PathLike,
                  class_names: Sequence[str], resize: str | None = None) -> None:
    """Record the slot decomposition of whole episodes over time (timeline ``frame``), slots labelled by class
    (written also under ``RERUN=off``)."""
    with torch.no_grad():
        probe = model(torch.zeros(1, *model.image_shape, device=next(model.parameters()).device))
    size = model.image_shape[1:]
    views = [frame_views(f"episode_{e}", probe.slots.shape[1], slot_views(model, probe), f"episode {e}", size) for e in episodes]
    rec = file_stream(APPLICATION_ID, out_path, default_blueprint=layout("frame", *views))
    for e, _, _, batch in tqdm(episode_frames(data_path, model, resize, episodes), total=len(episodes), desc="show",
                               unit="episode", disable=None):  # None: shown on a terminal only
        out, _ = encode_episode(model, batch)
        for t in range(out.slots.shape[0]):
            rec.set_time("frame", sequence=t)
            log_decomposition(rec, f"episode_{e}", batch["image"][t], _unbatch(out, t), model, class_names)
    close_stream(rec)
