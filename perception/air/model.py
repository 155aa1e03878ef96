"""Attend-Infer-Repeat (Eslami et al., 2016) as a LightningModule, with an object classifier on its latents.

Output convention (:class:`ObjectsOutput`, K = N + 1 slots): slots 0..N-1 are the inference steps (after
``encode_sequence``: tracks, see :mod:`perception.air.tracking`), slot N is the background.

* ``slots`` (..., K, 3 + D): ``concat(z_where, z_what)`` times z_pres, with ``z_where = (scale, x, y)`` in the
  spatial transformer's units (:mod:`perception.air.transform`); absent objects and the background are zero.
* ``masks``: each present object's placed opacity, normalised where opacities overlap; the background takes the rest.
* ``slot_rgb``: each object's decoded colour in the image; the background image for slot N.
* ``attn``: (..., K, H, W) the glimpse windows (1 inside a present object's window).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import rerun as rr
import torch
from einops import rearrange
from torch import Tensor

from perception.air.elbo import AIRObjective, ELBOTerms
from perception.air.inference import AIRInference, AIRSample
from perception.air.metrics import count_accuracy, position_errors
from perception.air.tracking import track_order
from perception.air.transform import render
from perception.air.views import log_air_views
from perception.classifier import ObjectClassifier
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput

#: Ways to start the background image (see ``AIR(background_init=...)``).
BACKGROUND_INITS = ("median", "black")


def presence_prior(step: int, start: float, end: float, steps: int) -> float:
    """z_pres prior probability at a training step: geometric interpolation from ``start`` to ``end``."""
    frac = min(1.0, step / steps) if steps > 0 else 1.0
    return float(start ** (1 - frac) * end**frac)


class AIR(ObjectCentricModule):
    """Attend-Infer-Repeat: up to N objects, each with presence, window and appearance latents.

    Args:
        resolution: input (H, W).
        in_channels: image channels.
        max_objects: N, the number of inference steps (at least the largest object count).
        glimpse_size: side of the glimpses (pixels).
        z_what_dim: size of z_what.
        encoder_channels: channels of the strided image-encoder convs.
        code_dim: size of the image code fed to the LSTM.
        hidden_dim: LSTM and glimpse-network width.
        residual: feed the image minus the reconstruction so far to each step (DAIR) rather than the image.
        squash_shift: pass the window shift through tanh so windows stay on the image (see
            :func:`perception.air.inference.squash_shift`).
        propose_windows: centre each step's window posterior on the peak of the (blurred) residual, the core
            learning an offset from it (:func:`perception.air.inference.residual_peak`); AIR's own inference
            network finds tiny objects on a large empty image too rarely to learn where they are.
        proposal_sigma: blur of that peak search, in pixels (about a third of an object's side).
        likelihood_std: standard deviation of the Gaussian pixel likelihood.
        scale_prior_mean: prior mean of the window scale (window side / image side): the object-size prior.
        scale_prior_std: prior standard deviation of the window scale.
        shift_prior_std: prior standard deviation of the window centre (image spans [-1, 1]).
        pres_prior_start: z_pres prior probability at step 0.
        pres_prior_end: z_pres prior probability after ``pres_prior_steps`` (geometric schedule).
        pres_prior_steps: training steps of the z_pres prior schedule.
        pres_logit_bias: initial z_pres logit (positive: the first proposals say "present").
        baseline_width: hidden width of the NVIL baseline.
        normalise_signal: divide the REINFORCE learning signal by its running standard deviation (NVIL).
        num_classes: number of object classes (the classifier adds "empty").
        classifier_hidden: hidden width of the classifier (trained on detached latents).
        classifier_weight: weight of the classifier loss.
        lr: Adam learning rate of the model.
        baseline_lr: Adam learning rate of the baseline.
        background_init: ``"median"`` starts the background image at the per-pixel median of the first training
            batch (a fixed camera sees the table in most frames; started black, AIR's first window grows to
            paint the table and never counts); ``"black"`` starts it black.
        background_lr: Adam learning rate of the background image's logits (fast: however it starts, objects
            would otherwise be spent on painting the table).
        grad_clip_norm: clip the gradient norm to this value (``None`` disables); the classifier (on detached
            objects) is clipped on its own.
        track_miss_cost: cost of starting or ending a track in ``encode_sequence`` (normalised image units).
    """

    slot_views: ClassVar[dict[str, str]] = {"glimpse": "glimpses", "glimpse_recon": "glimpse reconstructions"}

    def __init__(
        self,
        resolution: tuple[int, int] = (32, 32),
        in_channels: int = 3,
        max_objects: int = 5,
        glimpse_size: int = 12,
        z_what_dim: int = 16,
        encoder_channels: Sequence[int] = (32, 32, 64),
        code_dim: int = 256,
        hidden_dim: int = 256,
        residual: bool = True,
        squash_shift: bool = True,
        propose_windows: bool = False,
        proposal_sigma: float = 1.5,
        likelihood_std: float = 0.2,
        scale_prior_mean: float = 0.3,
        scale_prior_std: float = 0.1,
        shift_prior_std: float = 1.0,
        pres_prior_start: float = 0.5,
        pres_prior_end: float = 0.01,
        pres_prior_steps: int = 2000,
        pres_logit_bias: float = 2.0,
        baseline_width: int = 128,
        normalise_signal: bool = True,
        num_classes: int = 3,
        classifier_hidden: int = 64,
        classifier_weight: float = 1.0,
        lr: float = 1e-3,
        baseline_lr: float = 1e-3,
        background_init: str = "median",
        background_lr: float = 0.05,
        grad_clip_norm: float | None = 10.0,
        track_miss_cost: float = 1.0,
    ) -> None:
        super().__init__()
        for name, value in (("pres_prior_start", pres_prior_start), ("pres_prior_end", pres_prior_end)):
            if not 0 < value < 1:
                raise ValueError(f"{name} must lie in (0, 1), got {value}")
        for name, value in (("max_objects", max_objects), ("glimpse_size", glimpse_size), ("z_what_dim", z_what_dim)):
            if value < 1:
                raise ValueError(f"{name} must be at least 1, got {value}")
        for name, value in (("likelihood_std", likelihood_std), ("scale_prior_mean", scale_prior_mean),
                            ("scale_prior_std", scale_prior_std), ("shift_prior_std", shift_prior_std),
                            ("proposal_sigma", proposal_sigma),
                            ("lr", lr), ("baseline_lr", baseline_lr), ("background_lr", background_lr)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if background_init not in BACKGROUND_INITS:
            raise ValueError(f"unknown background_init {background_init!r}; choose one of {', '.join(BACKGROUND_INITS)}")
        if grad_clip_norm is not None and grad_clip_norm <= 0:
            raise ValueError(f"grad_clip_norm must be positive or None, got {grad_clip_norm}")
        self.save_hyperparameters()
        resolution = (int(resolution[0]), int(resolution[1]))
        self.inference = AIRInference(resolution, in_channels, max_objects, glimpse_size, z_what_dim, encoder_channels,
                                      code_dim, hidden_dim, scale_prior_mean, pres_logit_bias, residual,
                                      squash_shift, propose_windows, proposal_sigma)
        self.objective = AIRObjective(max_objects, hidden_dim, baseline_width, likelihood_std,
                                      (scale_prior_mean, 0.0, 0.0), (scale_prior_std, shift_prior_std, shift_prior_std),
                                      normalise_signal=normalise_signal)
        self.classifier = ObjectClassifier(3 + z_what_dim, num_classes, classifier_hidden)

    # --- passes ---------------------------------------------------------------------------------------------

    def infer(self, image: Tensor, sample: bool = False) -> AIRSample:
        """The AIR pass over images (B, C, H, W) in [0, 1]; ``sample`` draws latents, else takes the modes."""
        self.check_images(image)
        if image.dim() != 4:
            raise ValueError(f"AIR takes image batches (B, C, H, W), got {tuple(image.shape)}")
        if not torch.isfinite(image).all():
            raise ValueError("the images contain NaN or infinite values")
        return self.inference(image, sample)

    def objects(self, s: AIRSample) -> ObjectsOutput:
        """The model-agnostic output of a pass (K = N objects + the background)."""
        weights = s.z_pres[..., None, None, None] * s.alpha  # (B, N, 1, H, W)
        weights = weights / weights.sum(1, keepdim=True).clamp(min=1.0)
        masks = torch.cat([weights, 1 - weights.sum(1, keepdim=True)], dim=1)  # (B, N + 1, 1, H, W)
        latents = torch.cat([s.z_where, s.z_what], dim=-1) * s.z_pres[..., None]  # (B, N, 3 + D)
        slots = torch.cat([latents, torch.zeros_like(latents[:, :1])], dim=1)  # (B, N + 1, 3 + D)
        window = render(torch.ones_like(s.alpha[:, :, :, :1, :1]), s.z_where, tuple(s.recon.shape[-2:]))
        attn = torch.cat([window[:, :, 0] * s.z_pres[..., None, None], torch.zeros_like(window[:, :1, 0])], dim=1)
        return ObjectsOutput(
            recon=s.recon.clamp(0, 1),
            masks=masks,
            slot_rgb=torch.cat([s.rgb, s.background[:, None]], dim=1),
            slots=slots,
            class_logits=self.classifier(slots.detach()),
            attn=attn,
        )

    def forward(self, image: Tensor) -> ObjectsOutput:
        """Decompose images (B, C, H, W) in [0, 1] (posterior modes)."""
        return self.objects(self.infer(image))

    def encode_sequence(self, frames: Tensor) -> ObjectsOutput:
        """Decompose sequences (B, T, C, H, W) frame by frame, slots reordered so slot k follows one object."""
        self.check_images(frames)
        if frames.dim() != 5:
            raise ValueError(f"encode_sequence takes (B, T, C, H, W) frames, got {tuple(frames.shape)}")
        b, t = frames.shape[:2]
        s = self.infer(rearrange(frames, "b t c h w -> (b t) c h w"))
        out = self.objects(s)
        n = self.hparams.max_objects
        order = track_order(rearrange(s.z_where, "(b t) n d -> b t n d", b=b, t=t),
                            rearrange(s.z_pres, "(b t) n -> b t n", b=b, t=t), self.hparams.track_miss_cost)
        order = torch.cat([order, torch.full_like(order[..., :1], n)], dim=-1)  # the background stays last
        order = rearrange(order, "b t k -> (b t) k")

        def reorder(x: Tensor) -> Tensor:
            index = order.reshape(*order.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
            return rearrange(torch.gather(x, 1, index), "(b t) ... -> b t ...", b=b, t=t)

        return ObjectsOutput(
            recon=rearrange(out.recon, "(b t) c h w -> b t c h w", b=b, t=t),
            **{name: reorder(getattr(out, name)) for name in ("masks", "slot_rgb", "slots", "class_logits", "attn")},
        )

    # --- training -------------------------------------------------------------------------------------------

    def pres_prior(self, step: int) -> float:
        """The z_pres prior probability at a training step."""
        h = self.hparams
        return presence_prior(step, h.pres_prior_start, h.pres_prior_end, h.pres_prior_steps)

    def elbo(self, image: Tensor, step: int) -> tuple[ELBOTerms, AIRSample]:
        """The objective on a sampled pass over ``image`` (B, C, H, W) at training step ``step``."""
        s = self.infer(image, sample=True)
        return self.objective(image, s, self.pres_prior(step)), s

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        image = batch["image"]
        if self.global_step == 0 and self.hparams.background_init == "median":  # a fresh run (resumed ones are past 0)
            self.inference.start_background(image)
            if self._trainer is not None:  # DDP keeps the ranks' parameters equal only if they start equal: take rank 0's
                background = self.inference.background_logits.data
                background.copy_(self.trainer.strategy.broadcast(background))
        terms, s = self.elbo(image, self.global_step)
        loss = terms.loss
        if self.has_masks(batch, "train"):
            # the classifier learns on the latents' means, which is what it sees in use: on samples it
            # reached 0.65 held-out accuracy where one fitted afterwards on the means reached 0.96
            out = self.objects(self.inference.modes(s))
            _, labels = self.slot_targets(out, batch)
            class_loss = self.classification_loss(out, labels)
            loss = loss + self.hparams.classifier_weight * class_loss
            self.log("train/class_loss", class_loss)
        self.log_dict({"train/loss": loss, "train/elbo": terms.elbo, "train/count": s.z_pres.sum(1).mean()}, prog_bar=True)
        self.log_dict({"train/log_likelihood": terms.log_likelihood, "train/kl_pres": terms.kl_pres,
                       "train/kl_where": terms.kl_where, "train/kl_what": terms.kl_what,
                       "train/baseline_loss": terms.baseline_loss, "train/pres_prior": self.pres_prior(self.global_step)})
        return loss

    def evaluate_frames(self, batch: dict[str, Tensor], stage: str) -> dict[str, Tensor]:
        """The base's frame metrics plus counting accuracy and position error (pixels) when masks are given."""
        s = self.infer(batch["image"])  # one pass serves the shared metrics and the counting ones
        metrics = self.frame_metrics(self.objects(s), batch, stage)
        if "masks" in batch and "classes" in batch:
            num_objects = batch["classes"].shape[-1]
            metrics["count_acc"] = count_accuracy(s.z_pres, batch["masks"], num_objects).mean()
            metrics["position_error"] = position_errors(s.z_where, s.z_pres, batch["masks"], num_objects).nanmean().float()
        return metrics

    def configure_optimizers(self):
        baseline = list(self.objective.baseline.parameters())
        background = [self.inference.background_logits]
        ids = {id(p) for p in baseline + background}
        model = [p for p in self.parameters() if id(p) not in ids]
        return torch.optim.Adam([{"params": model, "lr": self.hparams.lr},
                                 {"params": baseline, "lr": self.hparams.baseline_lr},
                                 {"params": background, "lr": self.hparams.background_lr}])

    def log_extra_views(self, rec: rr.RecordingStream, prefix: str, image: Tensor, out: ObjectsOutput) -> None:
        """Rerun boxes and glimpses of one unbatched frame (see :func:`perception.air.views.log_air_views`)."""
        log_air_views(rec, prefix, image, out, self.hparams.glimpse_size)
