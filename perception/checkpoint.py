"""Rebuilding any perception model from a Lightning checkpoint, without unpickling."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import torch

from data.errors import UserError
from perception.object_centric import ObjectCentricModule


class CheckpointError(UserError):
    """A checkpoint that is missing, unreadable, or not of a perception model."""


def read_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """A checkpoint's dict, read with ``weights_only=True``; clear errors for a missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or foreign files
        # torch's own messages run to many lines, and past the first sentence advise turning weights_only off
        reason = next(iter(str(err).splitlines()), "").split(". ")[0]
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: {reason})") from None
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path}: not a Lightning checkpoint")
    return checkpoint


def training_interpolation(checkpoint: dict) -> str:
    """How the frames of a checkpoint's (``read_checkpoint``) training were resized: its data module's
    ``image_interpolation``, "area" when it does not say (an older one, or trained without the CLI)."""
    return checkpoint.get("datamodule_hyper_parameters", {}).get("image_interpolation", "area")


def training_kind(checkpoint: dict) -> dict | None:
    """The kind of a checkpoint's training data (``perception.datamodule.data_kind``), None when it does not
    record it (an older one, or trained without the data module)."""
    return checkpoint.get("data_kind")


def load_model(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> ObjectCentricModule:
    """Load a model saved by ``daft-perception fit`` (or any ``Trainer``), in eval mode (``model_from_checkpoint``
    of ``read_checkpoint``)."""
    return model_from_checkpoint(read_checkpoint(path, map_location), path)


def model_from_checkpoint(checkpoint: dict, path: str | os.PathLike) -> ObjectCentricModule:
    """The model of a read checkpoint (from ``path``, named in errors), in eval mode.

    The class comes from the checkpoint (``_class_path`` written by the CLI, or ``model_class`` written by
    :class:`ObjectCentricModule`).
    """
    if "state_dict" not in checkpoint or "hyper_parameters" not in checkpoint:
        raise CheckpointError(f"{path}: not a Lightning checkpoint of a perception model (no state_dict/hyper_parameters)")
    hparams = dict(checkpoint["hyper_parameters"])
    class_path = hparams.pop("_class_path", None) or checkpoint.get("model_class")
    hparams.pop("_instantiator", None)
    if class_path is None:
        raise CheckpointError(f"{path}: the checkpoint does not name its model class")
    module_name, _, class_name = class_path.rpartition(".")
    if module_name.split(".")[0] != "perception":  # never import a module a file names, outside our own package
        raise CheckpointError(f"{path}: model class {class_path} is not from the perception package")
    cls = getattr(importlib.import_module(module_name), class_name)
    if not issubclass(cls, ObjectCentricModule):
        raise CheckpointError(f"{path}: {class_path} is not a perception model")
    model = cls(**hparams)
    model.load_state_dict(checkpoint["state_dict"])
    return model.eval()
