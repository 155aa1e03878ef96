"""World-model checkpoints without Lightning: the entries the training steps add, reading them back as a core.

A ``daft-worldmodel fit`` checkpoint is a Lightning one plus ``CORE_KEY`` (the core's constructor arguments) and
``CORE_CLASS_KEY`` (its class name), so that inference and planning rebuild the core from the file alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from data.errors import UserError
from worldmodel.nn.baselines import GNNWorldModel, MLPWorldModel
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.model import FactoredWorldModel, WorldModelCore

CORE_KEY = "daft_core"  # checkpoint entry holding the core's constructor arguments
CORE_CLASS_KEY = "daft_core_class"  # checkpoint entry naming the core's class (absent: FactoredWorldModel)
CORE_CLASSES = {
    cls.__name__: cls for cls in (FactoredWorldModel, InteractionWorldModel, GNNWorldModel, MLPWorldModel)
}


class CheckpointError(UserError):
    """A file that is missing, unreadable or not the world-model checkpoint it should be."""


def core_weights(state_dict: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The core's weights in a LightningModule state dict (keys without the ``core.`` prefix)."""
    return {k.removeprefix("core."): v for k, v in state_dict.items() if k.startswith("core.")}


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The dict of a world-model checkpoint (``weights_only=True``); a one-line CheckpointError for anything else."""
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"no world-model checkpoint at {path} (no such file)") from None
    except Exception as error:  # torch raises many types for a truncated or foreign file
        raise CheckpointError(f"cannot read world-model checkpoint {path}: {type(error).__name__}") from None
    if not isinstance(checkpoint, dict) or CORE_KEY not in checkpoint:
        raise CheckpointError(f"{path} is not a world-model checkpoint (no {CORE_KEY!r} entry)")
    return checkpoint


def core_class(checkpoint: dict[str, Any]) -> str:
    """The class name of a checkpoint's core (files written before the entry existed hold a FactoredWorldModel)."""
    return checkpoint.get(CORE_CLASS_KEY, "FactoredWorldModel")


def load_core(path: str | Path, map_location: str | torch.device = "cpu") -> WorldModelCore:
    """The trained core of a world-model checkpoint, on ``map_location``."""
    checkpoint = read_checkpoint(path, map_location)
    kind = core_class(checkpoint)
    if kind not in CORE_CLASSES:
        raise CheckpointError(f"{path}: unknown world-model class {kind!r} (known: {', '.join(CORE_CLASSES)})")
    core = CORE_CLASSES[kind](**checkpoint[CORE_KEY])
    core.load_state_dict(core_weights(checkpoint["state_dict"]))
    return core.to(map_location)


def read_core_checkpoint(path: str, step: str) -> dict[str, Any]:
    """The checkpoint dict of a DAFT model that a later step's ``init_from`` names; a one-line CheckpointError
    otherwise."""
    try:
        checkpoint = read_checkpoint(path)
    except CheckpointError as error:
        raise CheckpointError(f"init_from (the {step} checkpoint): {error}") from None
    kind = core_class(checkpoint)
    if kind == "InteractionWorldModel":
        raise CheckpointError(f"init_from: {path} is already a step-2.2 checkpoint; resume it with --ckpt_path instead")
    if kind != "FactoredWorldModel":
        raise CheckpointError(f"init_from: {path} holds a {kind}, not the {step} DAFT model this step starts from")
    return checkpoint
