"""Observers: what the agent knows of the scene at each real step, in the layout its planning model reads.

``SymbolicObserver`` reads the simulator's attributes (``info["objects"]``) and takes each block's goal from
``info["goal_positions"]`` by identity (block i is block i). ``Observation`` is also the shape a pixel observer
will fill from the camera and goal images (slots as objects, goals matched by ``goals.match_goal``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from control.models import position_columns
from data.envs.stacking import ATTRIBUTE_NAMES
from data.envs.stacking_scene import COLOUR_NAMES, PALETTE


@dataclass(frozen=True)
class Observation:
    """One real step as the agent sees it; ``K`` objects (slots in pixel mode)."""

    states: np.ndarray  # (K, S) float32, the planning model's attribute columns
    positions: np.ndarray  # (K, 3) table frame (x, y table units, z block widths)
    classes: np.ndarray  # (K,) int64, -1 for empty slots
    valid: np.ndarray  # (K,) bool, the slot holds an object
    goal: np.ndarray  # (K, 3) each object's goal position (rows without a goal: anything)
    has_goal: np.ndarray  # (K,) bool, the object was matched to a goal block
    masks: np.ndarray | None = None  # (H, W) uint8 object ids (0 background) for the recording
    colours: np.ndarray | None = None  # (K, 3) uint8 each object's colour as seen, for the recording
    slots_are_blocks: bool = True  # object k is the scene's block k (symbolic mode), not a slot

    def __post_init__(self) -> None:
        k = self.states.shape[0]
        shapes = {"positions": (k, 3), "classes": (k,), "valid": (k,), "goal": (k, 3), "has_goal": (k,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"Observation.{name} has shape {getattr(self, name).shape}, expected {shape}")


class SymbolicObserver:
    """The simulator's ground truth, in the columns ``attribute_names`` of ``info["objects"]``."""

    def __init__(self, attribute_names: tuple[str, ...]) -> None:
        unknown = [name for name in attribute_names if name not in ATTRIBUTE_NAMES]
        if unknown:
            raise ValueError(f"the model reads attributes {unknown} that the stacking scene does not have "
                             f"({', '.join(ATTRIBUTE_NAMES)})")
        self.columns = [ATTRIBUTE_NAMES.index(name) for name in attribute_names]
        self.position_columns = position_columns(ATTRIBUTE_NAMES)

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        """Start of an episode (nothing to carry over in symbolic mode)."""

    def observe(self, obs: dict[str, Any], info: dict[str, Any]) -> Observation:
        objects = info["objects"]
        k = objects.shape[0]
        return Observation(states=objects[:, self.columns].astype(np.float32),
                           positions=objects[:, self.position_columns].astype(np.float64),
                           classes=info["classes"].astype(np.int64), valid=np.ones(k, bool),
                           goal=info["goal_positions"].astype(np.float64), has_goal=np.ones(k, bool),
                           masks=info["masks"], colours=block_colours(objects[:, ATTRIBUTE_NAMES.index("colour")]))


def block_colours(indices: np.ndarray) -> np.ndarray:
    """(m,) colour indices of the stacking scene -> (m, 3) uint8 RGB."""
    rgb = np.array([PALETTE[COLOUR_NAMES[int(i)]] for i in indices]).reshape(-1, 3)
    return (rgb * 255).round().astype(np.uint8)
