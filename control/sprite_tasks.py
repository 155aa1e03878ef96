"""The sprite tasks' success and failure, batched in torch, from object attributes alone.

The world model's reward head is a sum of per-object terms, so it cannot say whether the agent touched *the odd
one out*: the tasks are relational. Imagination therefore scores each predicted state with the rule the scene
itself applies (``data.envs.sprites_tasks.outcome``), reading positions, colours and shapes. This goes beyond
the paper's factored reward. The one thing the scene knows that the attributes do not is which pairs collided
*during* a step; here a touch is read from the end of the step instead: centres closer than the sprite size,
or the agent's disc within ``TOUCH_SLACK`` of the sprite's outline (``PUSH_SLACK`` for a sprite that moves). ``tests/test_control_sprites.py`` checks
the agreement on real episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from data.envs.sprites_physics import SHAPE_NAMES, polygon
from data.envs.sprites_render import COLOUR_NAMES
from data.envs.sprites_tasks import COMPARISON_TASKS

GOAL_TASKS = ("object_goal", "object_interaction", "object_comparison", "property_comparison")
TOUCH_SLACK = 0.0005  # arena units between the agent's disc and a sprite's outline that count as touching
PUSH_SLACK = 0.004  # the same for a sprite that moves (was pushed): twice the physics' collision slop
MOVING = 1e-4  # arena units per step: a sprite at least this fast is moving


def check_task(task: str) -> str:
    if task not in GOAL_TASKS:
        raise ValueError(f"unknown sprite task {task!r}; tasks: {', '.join(GOAL_TASKS)}")
    return task


@dataclass(frozen=True)
class SpriteTask:
    """One task's rule on batches of scenes; object 0 of every scene is the agent."""

    task: str
    scale: float = 0.15
    target_look: tuple[str, str] = ("blue", "square")
    goal_region: tuple[float, float, float, float] = (0.0, 0.0, 0.3, 0.3)

    def __post_init__(self) -> None:
        check_task(self.task)

    def target(self, colours: Tensor, classes: Tensor, valid: Tensor) -> Tensor:
        """Index (N,) of each scene's target, -1 where it has none: colours, classes (N, K) int64, valid (N, K).

        Goal tasks: the sprite with the target look. Comparison tasks: the sprite whose colour or shape no other
        sprite has (the scene draws exactly one such)."""
        sprites = valid.clone()
        sprites[:, 0] = False  # the agent is never the target
        if self.task not in COMPARISON_TASKS:
            colour, shape = COLOUR_NAMES.index(self.target_look[0]), SHAPE_NAMES.index(self.target_look[1])
            hit = sprites & (colours == colour) & (classes == shape)
        else:
            hit = sprites & (_unique_among(colours, sprites) | _unique_among(classes, sprites))
        index = hit.float().argmax(1)
        return torch.where(hit.any(1), index, torch.full_like(index, -1))

    def outcome(self, states: Tensor, classes: Tensor, valid: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """``(success, failure)`` (N,) bool after a step: states (N, K, 4) ``x, y, vx, vy``, classes (N, K),
        valid (N, K), target (N,) from ``target``."""
        positions = states[..., :2]
        rows = torch.arange(len(target), device=target.device)
        if self.task == "object_interaction":
            hits = _inside(positions, self.goal_region) & valid
        else:
            hits = self.touched(positions, classes, states[..., 2:4]) & valid
        hits[:, 0] = False
        has_target = target >= 0
        success = hits[rows, target.clamp_min(0)] & has_target
        others = hits.clone()
        others[rows, target.clamp_min(0)] &= ~has_target
        return success, others.any(1) & ~success

    def progress(self, positions: Tensor, target: Tensor) -> Tensor:
        """(N,) the distance the scene's dense reward shrinks (``data.envs.sprites_tasks.progress_distance``): the
        target's centre to the goal region's (object interaction), else the agent's to the target's."""
        rows = torch.arange(len(target), device=target.device)
        at = positions[rows, target.clamp_min(0)]  # (N, 2)
        if self.task == "object_interaction":
            x0, y0, x1, y1 = self.goal_region
            goal = torch.tensor([(x0 + x1) / 2, (y0 + y1) / 2], dtype=positions.dtype, device=positions.device)
            return torch.linalg.vector_norm(at - goal, dim=-1)
        return torch.linalg.vector_norm(at - positions[:, 0], dim=-1)

    def touched(self, positions: Tensor, classes: Tensor, velocities: Tensor) -> Tensor:
        """(N, K) bool: sprites the agent (a disc of diameter ``scale``) touches at the end of a step; positions
        and velocities (N, K, 2). A pushed sprite moves, so a moving one counts from a little further away."""
        offsets = positions - positions[:, :1]  # (N, K, 2) from the agent's centre
        close = (offsets**2).sum(-1) < self.scale**2
        outline = torch.linalg.vector_norm(offsets, dim=-1) - self.scale / 2  # (N, K) to a circle's outline
        for shape in ("square", "triangle"):
            vertices = torch.as_tensor(polygon(shape, self.scale), dtype=positions.dtype, device=positions.device)
            to_shape = _distance_to_polygon(-offsets, vertices)  # the agent's centre, seen from the sprite's
            outline = torch.where(classes == SHAPE_NAMES.index(shape), to_shape, outline)
        moving = torch.linalg.vector_norm(velocities, dim=-1) > MOVING
        slack = torch.where(moving, PUSH_SLACK, TOUCH_SLACK)
        return close | (outline < self.scale / 2 + slack)


def _unique_among(values: Tensor, present: Tensor) -> Tensor:
    """(N, K) bool: present entries whose value no other present entry of the scene has."""
    same = (values[:, :, None] == values[:, None, :]) & present[:, :, None] & present[:, None, :]
    return present & (same.sum(-1) == 1)


def _inside(positions: Tensor, region: Sequence[float]) -> Tensor:
    x0, y0, x1, y1 = region
    x, y = positions[..., 0], positions[..., 1]
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def _distance_to_polygon(points: Tensor, vertices: Tensor) -> Tensor:
    """Distance (...) from points (..., 2) to a convex counter-clockwise polygon (V, 2); 0 inside."""
    a, b = vertices, vertices.roll(-1, 0)  # (V, 2) each edge from a to b
    edge = b - a
    rel = points[..., None, :] - a  # (..., V, 2)
    t = ((rel * edge).sum(-1) / (edge**2).sum(-1)).clamp(0, 1)
    nearest = torch.linalg.vector_norm(rel - t[..., None] * edge, dim=-1).amin(-1)
    cross = edge[:, 0] * rel[..., 1] - edge[:, 1] * rel[..., 0]  # >= 0 on the inner side of every edge
    return torch.where((cross >= 0).all(-1), torch.zeros_like(nearest), nearest)
