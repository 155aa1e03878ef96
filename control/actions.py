"""Action parameterisations of the stacking scene for the planner.

Each turns the planner's candidates into the scene's ``Box(4)`` actions ``(pick_x, pick_y, place_x, place_y)``
in the table frame, and gives the search distribution CEM starts from.

- ``ObjectPickPlace`` (the default, OP3's object-oriented action): a categorical over the objects present for the
  pick, whose pick point is that object's position, plus a Gaussian place point per object, which starts around
  that object's goal. A pick of an object that an earlier step of the same candidate moved aims at that step's
  place point, where the plan left it.
- ``BoxPickPlace``: the raw four numbers, a Gaussian over all of them (the baseline parameterisation).
"""

from __future__ import annotations

import torch
from einops import repeat
from torch import Tensor

from control.cem import SearchDistribution
from data.envs.stacking_goals import BW

LOW, HIGH = -1.0, 1.0  # the scene's action bounds, table frame
INITIAL_STD = 0.5 * BW  # table units: place points start within about half a block width of the object's goal
BOX_STD = 0.5  # table units: the raw action's first iteration covers the table


class ObjectPickPlace:
    """Pick one of the objects present (categorical), place at (x, y) (Gaussian per object); ``P = 3``."""

    name = "object"

    def initial(self, horizon: int, valid: Tensor, goal: Tensor, has_goal: Tensor) -> SearchDistribution:
        """Uniform over the valid objects (K,) bool; each object's place points start around its goal (K, 3)
        (the table's centre for an object without one), half a block width apart at first."""
        if not valid.any():
            raise ValueError("no object to pick: every slot is empty")
        probs = repeat(valid.double() / valid.sum(), "k -> h k", h=horizon)
        centre = torch.where(has_goal[:, None], goal[:, :2].double(), torch.zeros(1, dtype=torch.float64))
        return _gaussian(probs, repeat(centre, "k d -> h k d", h=horizon), INITIAL_STD, categorical=True)

    def to_env(self, candidates: Tensor, positions: Tensor) -> Tensor:
        """Candidates (B, H, 3) and the objects' positions (K, 3) -> scene actions (B, H, 4)."""
        pick = candidates[..., 0].long()  # (B, H)
        place = candidates[..., 1:]  # (B, H, 2)
        pick_xy = positions[pick, :2].to(place.dtype)  # (B, H, 2)
        for h in range(1, candidates.shape[1]):
            # where an earlier step of the plan put this object (the latest such step wins)
            for earlier in range(h):
                moved = pick[:, h] == pick[:, earlier]
                pick_xy[moved, h] = place[moved, earlier]
        return torch.cat([pick_xy, place], dim=-1)

    @staticmethod
    def picked(candidate: Tensor) -> Tensor:
        """The object index each step of a candidate (H, 3) picks, (H,)."""
        return candidate[..., 0].long()


class BoxPickPlace:
    """The scene's raw action: a Gaussian over (pick_x, pick_y, place_x, place_y) around the table's centre."""

    name = "box"

    def initial(self, horizon: int, valid: Tensor, goal: Tensor, has_goal: Tensor) -> SearchDistribution:
        probs = torch.ones(horizon, 1, dtype=torch.float64)
        return _gaussian(probs, torch.zeros(horizon, 1, 4, dtype=torch.float64), BOX_STD, categorical=False)

    def to_env(self, candidates: Tensor, positions: Tensor) -> Tensor:
        return candidates

    @staticmethod
    def picked(candidate: Tensor) -> Tensor:
        return torch.full(candidate.shape[:-1], -1, dtype=torch.long)


ACTION_SPACES = {space.name: space for space in (ObjectPickPlace, BoxPickPlace)}


def _gaussian(probs: Tensor, mean: Tensor, std: float, categorical: bool) -> SearchDistribution:
    dims = mean.shape[-1]
    return SearchDistribution(probs=probs, mean=mean, std=torch.full_like(mean, std),
                              low=torch.full((dims,), LOW, dtype=torch.float64),
                              high=torch.full((dims,), HIGH, dtype=torch.float64), categorical=categorical)
