"""What every perception LightningModule shares: input checks, held-out metrics, and the classifier target.

A subclass implements ``forward(image) -> ObjectsOutput``, ``encode_sequence(frames) -> ObjectsOutput``,
``training_step`` and ``configure_optimizers``; this base scores both on validation and test data:

* frame batches (dataloader 0): reconstruction MSE, FG-ARI, classifier accuracy on matched objects;
* window batches (dataloader 1, optional): slot-tracking consistency of ``encode_sequence``.

Metrics that need ground-truth masks are skipped, with one warning per stage, when a batch has none.
"""

from __future__ import annotations

import warnings
from typing import ClassVar

import lightning.pytorch as pl
import torch
from einops import rearrange
from torch import Tensor
from torch.nn import functional as F

from data.errors import UserError
from perception.metrics import fg_ari, match_slots, object_accuracy, slot_labels, tracking_consistency
from perception.outputs import ObjectsOutput


class ObjectCentricModule(pl.LightningModule):
    """Base LightningModule for object-centric perception models (hparams ``resolution`` and ``in_channels``)."""

    def __init__(self) -> None:
        super().__init__()
        self._warned_no_masks: set[str] = set()

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(C, H, W) the model was built for."""
        return (int(self.hparams.in_channels), *map(int, self.hparams.resolution))

    def check_images(self, image: Tensor) -> None:
        """Raise ValueError unless ``image`` is (..., C, H, W) with the model's channels and size."""
        if image.dim() < 4 or tuple(image.shape[-3:]) != self.image_shape:
            c, h, w = self.image_shape
            raise ValueError(
                f"the model expects images of {c} channels at {h}x{w} (as (B, {c}, {h}, {w})), got shape {tuple(image.shape)}"
            )

    def setup(self, stage: str) -> None:
        if self._trainer is not None and getattr(self.trainer, "datamodule", None) is not None:
            self.check_data(self.trainer.datamodule)

    def check_data(self, datamodule: pl.LightningDataModule) -> None:
        """Raise UserError, with the fix, when ``datamodule``'s frames (``channels``, resized to its ``resolution``)
        or classes (``class_names``) do not fit the model; attributes a data module lacks are not checked."""
        resolution = getattr(datamodule, "resolution", None)
        if resolution is not None and tuple(resolution) != self.image_shape[1:]:
            raise UserError(f"the data is {resolution[0]}x{resolution[1]} but the model expects {self.image_shape[1]}x"
                            f"{self.image_shape[2]}: resize the data to the model's resolution")
        channels = getattr(datamodule, "channels", None)
        if channels is not None and channels != self.image_shape[0]:
            raise UserError(f"the data's frames have {channels} channels but the model's in_channels is "
                            f"{self.image_shape[0]}: set model.init_args.in_channels to {channels}")
        class_names = getattr(datamodule, "class_names", None)
        num_classes = self.hparams.get("num_classes")
        if class_names is not None and num_classes is not None and len(class_names) != num_classes:
            raise UserError(f"the data has {len(class_names)} classes {tuple(class_names)} but the model's num_classes is "
                            f"{num_classes}: set model.init_args.num_classes to {len(class_names)}")

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # lets `daft-perception encode/show` rebuild any model class from a bare checkpoint, and every later use
        # check its data against the training data
        checkpoint["model_class"] = f"{type(self).__module__}.{type(self).__qualname__}"
        kind = getattr(getattr(self._trainer, "datamodule", None), "kind", None)
        if kind is not None:
            checkpoint["data_kind"] = dict(kind)

    #: per-slot Rerun entities that ``log_extra_views`` adds (``slot_<k>/<name>`` -> the name of their tab)
    slot_views: ClassVar[dict[str, str]] = {}

    def log_extra_views(self, rec, prefix: str, image: Tensor, out: ObjectsOutput) -> None:
        """Model-specific Rerun views of one unbatched frame, called after the common ones; none by default."""

    # --- targets -------------------------------------------------------------------------------------------

    def slot_targets(self, out: ObjectsOutput, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Hungarian matches (B, K) of slots to ground-truth objects and the class label of each slot (B, K)."""
        num_objects = batch["classes"].shape[-1]
        matches = match_slots(out.pred_ids, batch["masks"], out.slots.shape[-2], num_objects)
        empty = out.class_logits.shape[-1] - 1
        return matches, slot_labels(matches, batch["classes"], empty)

    def classification_loss(self, out: ObjectsOutput, labels: Tensor) -> Tensor:
        """Cross-entropy of the slot classes against the matched labels."""
        return F.cross_entropy(rearrange(out.class_logits, "b k c -> (b k) c"), labels.flatten())

    @property
    def classifier_reaches_slots(self) -> bool:
        """Whether the classifier's loss trains the slots at this step (joint training); never by default."""
        return False

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None) -> None:
        """Clip to the ``grad_clip_norm`` hparam when set; a classifier on detached slots is clipped on its own.

        Its gradient must not shrink the model's through a shared norm: with one global norm the classifier's
        loss weight changed the auto-encoder's training though no gradient of it reached the auto-encoder.
        """
        max_norm = self.hparams.get("grad_clip_norm")
        if max_norm is None:
            self.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)
            return
        if self.classifier_reaches_slots:
            groups = [list(self.parameters())]
        else:
            model = [p for name, p in self.named_parameters() if not name.startswith("classifier.")]
            groups = [model, list(self.classifier.parameters())]
        for params in groups:
            torch.nn.utils.clip_grad_norm_(params, max_norm)

    def has_masks(self, batch: dict[str, Tensor], stage: str) -> bool:
        """Whether the batch carries ground-truth masks; warns once per stage when it does not."""
        if "masks" in batch and "classes" in batch:
            return True
        if stage not in self._warned_no_masks:
            self._warned_no_masks.add(stage)
            warnings.warn(
                f"{stage} data has no ground-truth masks: FG-ARI, classifier accuracy, tracking consistency and the "
                "classifier loss are skipped",
                stacklevel=2,
            )
        return False

    # --- evaluation ----------------------------------------------------------------------------------------

    def evaluate_frames(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        """Per-batch means of the frame metrics."""
        self.check_images(batch["image"])
        return self.frame_metrics(self(batch["image"]), batch, stage)

    def frame_metrics(self, out: ObjectsOutput, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        """The frame metrics of a decomposition ``out`` of ``batch["image"]`` (a subclass may add its own)."""
        out.check_shapes()
        metrics = {"mse": F.mse_loss(out.recon, batch["image"])}
        if self.has_masks(batch, stage):
            matches, _ = self.slot_targets(out, batch)
            pred_classes = out.class_logits.argmax(-1)
            metrics["fg_ari"] = fg_ari(batch["masks"], out.pred_ids, out.slots.shape[-2]).mean()
            metrics["class_acc"] = object_accuracy(pred_classes, matches, batch["classes"]).nanmean()
        return metrics

    def evaluate_sequences(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        """Slot-tracking consistency of ``encode_sequence`` on windows (B, T + 1, C, H, W)."""
        frames = batch["image"]
        self.check_images(frames)
        if not self.has_masks(batch, stage):
            return {}
        return self.sequence_metrics(self.encode_sequence(frames), batch)

    def sequence_metrics(self, out: ObjectsOutput, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Slot-tracking consistency of a sequence decomposition ``out`` of windows with ground-truth masks."""
        out.check_shapes()
        b, t = batch["image"].shape[:2]
        pred_ids = rearrange(out.pred_ids, "b t h w -> (b t) h w")
        true_ids = rearrange(batch["masks"], "b t h w -> (b t) h w")
        num_objects = batch["classes"].shape[-1]
        matches = match_slots(pred_ids, true_ids, out.slots.shape[-2], num_objects)
        consistency = tracking_consistency(rearrange(matches, "(b t) k -> b t k", b=b, t=t), num_objects)
        return {"tracking": consistency.nanmean()}

    def _evaluate(self, batch: dict[str, Tensor], stage: str, dataloader_idx: int) -> None:
        if dataloader_idx == 0:
            metrics = self.evaluate_frames(batch, stage)
        else:
            metrics = self.evaluate_sequences(batch, stage)
        for name, value in metrics.items():
            # a NaN (e.g. no object matched in this batch) weighs nothing; every rank logs the same names, as the
            # cross-rank mean (sync_dist) needs, and a name whose every batch was NaN reads NaN
            weight = 0 if value.isnan() else batch["image"].shape[0]
            self.log(f"{stage}/{name}", value.nan_to_num(), batch_size=weight, add_dataloader_idx=False, sync_dist=True)

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        self._evaluate(batch, "val", dataloader_idx)

    def test_step(self, batch: dict[str, Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        self._evaluate(batch, "test", dataloader_idx)
