"""Action parameterisations of the stacking scene for the planner.

Each turns the planner's candidates into the scene's ``Box(4)`` actions ``(pick_x, pick_y, place_x, place_y)``
in the table frame, and gives the search distribution CEM starts from.

- ``ObjectPickPlace`` (the default, OP3's object-oriented action): a categorical over the objects present for the
  pick, whose pick point is that object's position, plus a Gaussian place point per choice. Each object is two
  choices: towards its goal (the place points start around it), or aside (they start around the point nearest its
  goal that is clear of every block and goal place). A pick of an object that an earlier step of the same
  candidate moved aims at that step's place point, where the plan left it.
- ``BoxPickPlace``: the raw four numbers, a Gaussian over all of them (the baseline parameterisation).

Why an aside choice: a block standing on or beside a goal place stops the gripper from putting that place's block
down there, and place points drawn around the goals almost never move it out of the way, so the plan built on a
block that had landed off its place (``docs/experiments/2026-12-24-stacking-planner-oracle.md``).
"""

from __future__ import annotations

import torch
from einops import repeat
from torch import Tensor

from control.cem import SearchDistribution
from data.envs.stacking_goals import BW, clear_spots

LOW, HIGH = -1.0, 1.0  # the scene's action bounds, table frame
INITIAL_STD = 0.5 * BW  # table units: place points start within about half a block width of the object's goal
ASIDE_CLEARANCE = 1.5 * BW  # table units: two blocks this far apart stand side by side whatever their headings
ASIDE_STD = 0.5 * BW  # table units
ASIDE_SHARE = 0.25  # of the first iteration's picks, the share that sets a block aside
BOX_STD = 0.5  # table units: the raw action's first iteration covers the table


class ObjectPickPlace:
    """Pick one of the ``K`` objects present and place it towards its goal (choice ``k``) or aside (choice
    ``K + k``); the place (x, y) is a Gaussian per choice; ``P = 3``."""

    name = "object"

    def initial(self, horizon: int, valid: Tensor, goal: Tensor, has_goal: Tensor,
                positions: Tensor) -> SearchDistribution:
        """For the valid objects (K,) bool at ``positions`` (K, 3): picks uniform over them, towards the goal or
        aside; place points start around each object's goal (K, 3) (the table's centre for an object without one)
        or its aside spot, half a block width apart at first."""
        if not valid.any():
            raise ValueError("no object to pick: every slot is empty")
        share = valid.double() / valid.sum()
        probs = repeat(torch.cat([(1 - ASIDE_SHARE) * share, ASIDE_SHARE * share]), "c -> h c", h=horizon)
        towards = torch.where(has_goal[:, None], goal[:, :2].double(), torch.zeros(1, dtype=torch.float64))
        spots = clear_spots(positions[valid].double().numpy(), goal[has_goal & valid, :2].double().numpy(),
                            towards.numpy(), ASIDE_CLEARANCE)
        aside = torch.from_numpy(spots)  # (K, 2)
        mean = repeat(torch.cat([towards, aside]), "c d -> h c d", h=horizon)
        std = torch.cat([torch.full_like(towards, INITIAL_STD), torch.full_like(aside, ASIDE_STD)])
        return _gaussian(probs, mean, repeat(std, "c d -> h c d", h=horizon), categorical=True)

    def to_env(self, candidates: Tensor, positions: Tensor) -> Tensor:
        """Candidates (B, H, 3) and the objects' positions (K, 3) -> scene actions (B, H, 4)."""
        pick = self.picked(candidates, len(positions))  # (B, H)
        place = candidates[..., 1:]  # (B, H, 2)
        pick_xy = positions[pick, :2].to(place.dtype)  # (B, H, 2)
        for h in range(1, candidates.shape[1]):
            # where an earlier step of the plan put this object (the latest such step wins)
            for earlier in range(h):
                moved = pick[:, h] == pick[:, earlier]
                pick_xy[moved, h] = place[moved, earlier]
        return torch.cat([pick_xy, place], dim=-1)

    @staticmethod
    def picked(candidate: Tensor, num_objects: int) -> Tensor:
        """The object index each step of candidates (..., H, 3) over ``num_objects`` objects picks, (..., H)."""
        return candidate[..., 0].long() % num_objects


class BoxPickPlace:
    """The scene's raw action: a Gaussian over (pick_x, pick_y, place_x, place_y) around the table's centre."""

    name = "box"

    def initial(self, horizon: int, valid: Tensor, goal: Tensor, has_goal: Tensor,
                positions: Tensor) -> SearchDistribution:
        probs = torch.ones(horizon, 1, dtype=torch.float64)
        mean = torch.zeros(horizon, 1, 4, dtype=torch.float64)
        return _gaussian(probs, mean, torch.full_like(mean, BOX_STD), categorical=False)

    def to_env(self, candidates: Tensor, positions: Tensor) -> Tensor:
        return candidates

    @staticmethod
    def picked(candidate: Tensor, num_objects: int) -> Tensor:
        return torch.full(candidate.shape[:-1], -1, dtype=torch.long)


ACTION_SPACES = {space.name: space for space in (ObjectPickPlace, BoxPickPlace)}


def _gaussian(probs: Tensor, mean: Tensor, std: Tensor, categorical: bool) -> SearchDistribution:
    dims = mean.shape[-1]
    return SearchDistribution(probs=probs, mean=mean, std=std,
                              low=torch.full((dims,), LOW, dtype=torch.float64),
                              high=torch.full((dims,), HIGH, dtype=torch.float64), categorical=categorical)
