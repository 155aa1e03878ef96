"""Tasks of the sprite scenes (after Yoon et al., ICML 2023): who the sprites are, where they start, how it ends.

A *look* is a ``(colour, shape)`` pair. The agent is always ``AGENT_LOOK`` and no other sprite ever has it, so
the object that the action moves can be told from the pixels.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

TASKS = ("object_goal", "object_interaction", "object_comparison", "property_comparison", "free")
DEFAULT_TASK = "object_goal"
#: Tasks whose target is the one sprite that differs from the rest; they need at least this many sprites.
COMPARISON_TASKS = ("object_comparison", "property_comparison")
MIN_COMPARISON_SPRITES = 3
AGENT_LOOK = ("red", "circle")
PLACEMENT_GAP = 0.02  # arena units between the bounding circles of two sprites at reset
_PLACEMENT_TRIES = 200  # draws per sprite before a placement restarts
_PLACEMENT_RESTARTS = 20  # restarts before falling back to a shuffled grid
_LOOK_TRIES = 1000  # rejection-sampling draws for the comparison tasks' looks

Look = tuple[str, str]


def candidate_looks(colours: Sequence[str], shapes: Sequence[str]) -> list[Look]:
    """Every ``(colour, shape)`` a non-agent sprite may take."""
    return [look for look in itertools.product(colours, shapes) if look != AGENT_LOOK]


def sample_looks(
    task: str, n: int, colours: Sequence[str], shapes: Sequence[str], target: Look, rng: np.random.Generator
) -> tuple[list[Look], int]:
    """Looks of the ``n`` sprites besides the agent, and the index among them (0-based) of the task's target.

    The target index is -1 for the ``free`` task. Raises ``ValueError`` when the options admit no valid scene.
    """
    looks = candidate_looks(colours, shapes)
    if not looks:
        raise ValueError(
            f"colours {list(colours)} x shapes {list(shapes)} leave no look besides the agent's {AGENT_LOOK}"
        )
    if task == "free":
        return [looks[i] for i in rng.integers(len(looks), size=n)], -1
    if task in ("object_goal", "object_interaction"):
        distractors = [look for look in looks if look != target]
        if n > 1 and not distractors:
            raise ValueError(f"task {task!r} needs distractor looks besides the target {target}; add colours or shapes")
        chosen = [distractors[i] for i in rng.integers(len(distractors), size=n)] if distractors else [target] * n
        index = int(rng.integers(n))
        chosen[index] = target
        return chosen, index
    for _ in range(_LOOK_TRIES):
        chosen, index = _draw_comparison(task, n, colours, shapes, rng)
        if AGENT_LOOK not in chosen:
            return chosen, index
    raise ValueError(
        f"task {task!r} with colours {list(colours)} and shapes {list(shapes)} cannot avoid the agent's look"
    )


def _draw_comparison(
    task: str, n: int, colours: Sequence[str], shapes: Sequence[str], rng: np.random.Generator
) -> tuple[list[Look], int]:
    palettes = (list(colours), list(shapes))
    varying = [p for p in (0, 1) if len(palettes[p]) > 1]
    if not varying:
        raise ValueError(f"task {task!r} needs two colours or two shapes to tell the target apart")
    unique = varying[int(rng.integers(len(varying)))]  # 0: the target's colour differs, 1: its shape
    other = 1 - unique
    index = int(rng.integers(n))
    values = palettes[unique]
    odd = values[int(rng.integers(len(values)))]
    rest = [v for v in values if v != odd]
    columns: list[list[str]] = [[], []]
    if task == "object_comparison":
        # The others are identical; the target shares their other property.
        common = rest[int(rng.integers(len(rest)))]
        columns[unique] = [common] * n
        columns[unique][index] = odd
        columns[other] = [palettes[other][int(rng.integers(len(palettes[other])))]] * n
    else:
        # Each non-unique value appears at least twice, so only the target stands out, in one property.
        columns[unique] = _repeated_values(n - 1, rest, rng)
        columns[unique].insert(index, odd)
        columns[other] = _repeated_values(n, palettes[other], rng)
    return list(zip(columns[0], columns[1])), index


def _repeated_values(n: int, values: Sequence[str], rng: np.random.Generator) -> list[str]:
    """``n >= 2`` draws from ``values`` in random order, each drawn value appearing at least twice."""
    groups = int(rng.integers(1, min(len(values), n // 2) + 1))
    chosen = [values[i] for i in rng.permutation(len(values))[:groups]]
    out = [v for v in chosen for _ in range(2)] + [chosen[i] for i in rng.integers(groups, size=n - 2 * groups)]
    return [out[i] for i in rng.permutation(n)]


class Placement:
    """Initial centres: the agent (object 0) at ``agent_position`` or anywhere, the sprites anywhere else.

    Bounding circles (diameter ``scale * sqrt(2)``) stay ``PLACEMENT_GAP`` apart, inside the walls and off the
    ``keep_out`` rectangle. ``capacity`` is the largest object count (agent included) that is always placeable.
    """

    def __init__(
        self, scale: float, agent_position: Sequence[float] | None, keep_out: Sequence[float] | None
    ) -> None:
        self.scale = scale
        self.min_distance = scale * math.sqrt(2) + PLACEMENT_GAP
        self.low, self.high = scale / 2, 1.0 - scale / 2
        self.agent_position = None if agent_position is None else np.asarray(agent_position, dtype=np.float64)
        self.keep_out = keep_out
        axis = np.arange(self.low, self.high + 1e-12, self.min_distance)
        grid = np.array(list(itertools.product(axis, axis)))  # (G, 2)
        grid = grid[self._allowed(grid)]
        if self.agent_position is not None:
            grid = grid[np.linalg.norm(grid - self.agent_position, axis=1) >= self.min_distance]
        self._grid = grid
        self.capacity = len(grid) + (self.agent_position is not None)

    def _allowed(self, points: np.ndarray) -> np.ndarray:
        """Which ``(k, 2)`` centres keep a sprite's bounding circle off the keep-out rectangle."""
        if self.keep_out is None:
            return np.ones(len(points), dtype=bool)
        x0, y0, x1, y1 = self.keep_out
        margin = self.min_distance / 2
        inside_x = (points[:, 0] > x0 - margin) & (points[:, 0] < x1 + margin)
        inside_y = (points[:, 1] > y0 - margin) & (points[:, 1] < y1 + margin)
        return ~(inside_x & inside_y)

    def sample(self, m: int, rng: np.random.Generator) -> np.ndarray:
        """``(m, 2)`` centres for ``m <= capacity`` objects, object 0 the agent."""
        if m > self.capacity:
            raise ValueError(f"{m} objects do not fit in the arena at scale {self.scale}: at most {self.capacity} fit")
        for _ in range(_PLACEMENT_RESTARTS):
            placed = self._sequential(m, rng)
            if placed is not None:
                return placed
        return self._from_grid(m, rng)

    def _sequential(self, m: int, rng: np.random.Generator) -> np.ndarray | None:
        out = np.empty((m, 2))
        start = 0
        if self.agent_position is not None:
            out[0] = self.agent_position
            start = 1
        for i in range(start, m):
            draws = rng.uniform(self.low, self.high, size=(_PLACEMENT_TRIES, 2))
            ok = self._allowed(draws)
            if i > 0:
                gaps = np.linalg.norm(draws[:, None, :] - out[None, :i, :], axis=2)  # (tries, i)
                ok &= (gaps >= self.min_distance).all(axis=1)
            hits = np.flatnonzero(ok)
            if len(hits) == 0:
                return None
            out[i] = draws[hits[0]]
        return out

    def _from_grid(self, m: int, rng: np.random.Generator) -> np.ndarray:
        cells = self._grid[rng.permutation(len(self._grid))]
        if self.agent_position is None:
            return cells[:m].copy()
        return np.concatenate([self.agent_position[None], cells[: m - 1]])


def touched(positions: np.ndarray, contacts: np.ndarray, scale: float) -> np.ndarray:
    """``(m,)`` bool: sprites the agent touches, by a collision during the step or centres closer than ``scale``.

    Rigid bodies cannot overlap, so two sprites of the agent's size meet at a centre distance of about
    ``scale``; the collision test makes such a face-to-face touch count. Entry 0 (the agent) is False.
    """
    offsets = positions - positions[0]  # (m, 2)
    out = (np.einsum("ij,ij->i", offsets, offsets) < scale**2) | contacts[0]
    out[0] = False
    return out


def in_region(positions: np.ndarray, region: Sequence[float]) -> np.ndarray:
    """``(m,)`` bool: centres inside the ``(x0, y0, x1, y1)`` rectangle."""
    x0, y0, x1, y1 = region
    return (positions[:, 0] >= x0) & (positions[:, 0] <= x1) & (positions[:, 1] >= y0) & (positions[:, 1] <= y1)


def outcome(
    task: str, positions: np.ndarray, contacts: np.ndarray, target: int, scale: float, goal_region: Sequence[float]
) -> tuple[bool, bool]:
    """``(success, failure)`` after a step; ``target`` is an object index (agent = 0), -1 for ``free``."""
    if task == "free":
        return False, False
    if task == "object_interaction":
        on_goal = in_region(positions, goal_region)
        on_goal[0] = False
        success = bool(on_goal[target])
        on_goal[target] = False
        return success, bool(on_goal.any()) and not success
    hit = touched(positions, contacts, scale)
    success = bool(hit[target])
    hit[target] = False
    return success, bool(hit.any()) and not success


def progress_distance(task: str, positions: np.ndarray, target: int, goal_region: Sequence[float]) -> float:
    """Distance the dense reward shrinks: agent to target, or target to the goal centre (interaction)."""
    if task == "free":
        return 0.0
    if task == "object_interaction":
        x0, y0, x1, y1 = goal_region
        return float(np.hypot(positions[target, 0] - (x0 + x1) / 2, positions[target, 1] - (y0 + y1) / 2))
    return float(np.hypot(*(positions[target] - positions[0])))
