"""Placements, goal arrangements and a scripted goal-reaching policy for the stacking scene.

Everything here works in the table frame of ``stacking_scene`` (x, y in [-1, 1], heights in block widths), the
frame of the actions and of ``info``, so the scripted policy can act on ``info`` directly.
"""

from __future__ import annotations

import numpy as np

from data.envs.stacking_scene import BLOCK_SIZE, TABLE_HALF

BW = BLOCK_SIZE / TABLE_HALF  # one block width in table-frame x, y units
PLACEMENT_LIMIT = 0.85  # table frame, blocks and goal towers stay within |x|, |y| <= this
MIN_BLOCK_GAP = 1.1 * BW  # table frame, smallest distance between block centres at reset
TOWER_GAP = 2.5 * BW  # table frame, smallest distance between goal towers
MAX_TOWER_HEIGHT = 4  # blocks per goal tower
MAX_DRAWS = 10_000  # rejection-sampling attempts before giving up


def sample_spots(rng: np.random.Generator, n: int, min_gap: float) -> np.ndarray:
    """``n`` points (n, 2) in the placement square, pairwise at least ``min_gap`` apart (rejection sampling)."""
    spots: list[np.ndarray] = []
    for _ in range(MAX_DRAWS):
        if len(spots) == n:
            break
        p = rng.uniform(-PLACEMENT_LIMIT, PLACEMENT_LIMIT, size=2)
        if all(np.linalg.norm(p - q) >= min_gap for q in spots):
            spots.append(p)
    if len(spots) < n:
        raise RuntimeError(f"could not place {n} points {min_gap:.3f} apart in the placement square")
    return np.array(spots)


def sample_goal(rng: np.random.Generator, num_blocks: int) -> np.ndarray:
    """Goal positions (m, 3) in the table frame: the blocks shuffled into towers at separate target places.

    A goal with ``m >= 2`` blocks has at most ``m // 2`` towers, so it always needs stacking; no tower is taller
    than ``MAX_TOWER_HEIGHT``. Any such arrangement is reachable by picking and placing one block at a time.
    """
    fewest = -(-num_blocks // MAX_TOWER_HEIGHT)
    num_towers = int(rng.integers(fewest, max(fewest, num_blocks // 2) + 1))
    # Tower heights: start with one block each, then add the rest one by one to towers that still have room.
    heights = np.ones(num_towers, dtype=int)
    for _ in range(num_blocks - num_towers):
        heights[rng.choice(np.flatnonzero(heights < MAX_TOWER_HEIGHT))] += 1
    places = sample_spots(rng, num_towers, TOWER_GAP)
    order = rng.permutation(num_blocks)
    goal = np.zeros((num_blocks, 3))
    start = 0
    for place, h in zip(places, heights, strict=True):
        for level, block in enumerate(order[start:start + h]):
            goal[block] = (*place, level + 0.5)
        start += h
    return goal


def towers_of(goal: np.ndarray) -> list[list[int]]:
    """The goal's towers as lists of block indices, bottom first (blocks sharing a goal x, y form a tower)."""
    towers: dict[tuple[float, float], list[int]] = {}
    for block in np.argsort(goal[:, 2], kind="stable"):
        towers.setdefault((round(goal[block, 0], 6), round(goal[block, 1], 6)), []).append(int(block))
    return list(towers.values())


def goal_errors(positions: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Distance (m,) in block widths of each block (table frame (m, 3)) from its goal position."""
    delta = (positions - goal) * np.array([1 / BW, 1 / BW, 1.0])
    return np.linalg.norm(delta, axis=1)


def _spot_grid(n: int) -> np.ndarray:
    """(n * n, 2) points of the placement square."""
    axis = np.linspace(-PLACEMENT_LIMIT, PLACEMENT_LIMIT, n)
    return np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)


def _clearance(grid: np.ndarray, positions: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """(n,) distance of each grid point (n, 2) from the nearest block (m, 3) or point of ``avoid`` (k, 2)."""
    obstacles = np.concatenate([positions[:, :2], avoid])
    if not len(obstacles):
        return np.full(len(grid), np.inf)
    return np.linalg.norm(grid[:, None] - obstacles[None], axis=-1).min(axis=1)


def free_spot(positions: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """The point (2,) of a grid on the table farthest from every block and every point of ``avoid`` (k, 2)."""
    grid = _spot_grid(15)
    return grid[np.argmax(_clearance(grid, positions, avoid))]


def clear_spots(positions: np.ndarray, avoid: np.ndarray, near: np.ndarray, clearance: float) -> np.ndarray:
    """For each point of ``near`` (n, 2), the nearest point (n, 2) of a grid on the table at least ``clearance``
    from every block (m, 3) and every point of ``avoid`` (k, 2); ``free_spot`` where no point is that clear."""
    grid = _spot_grid(29)  # a quarter of a block width apart
    clear = grid[_clearance(grid, positions, avoid) >= clearance]
    if not len(clear):
        return np.repeat(free_spot(positions, avoid)[None], len(near), axis=0)
    return clear[np.linalg.norm(near[:, None] - clear[None], axis=-1).argmin(axis=1)]


def scripted_action(positions: np.ndarray, goal: np.ndarray, tolerance: float) -> np.ndarray | None:
    """A pick-and-place (4,) that makes progress towards ``goal``, or None when every block is within tolerance.

    Closed loop, from the current positions (m, 3) in the table frame: build each goal tower bottom up; before
    placing a block, move away whatever covers it or occupies its goal place (to the freest spot on the table).
    A block that lands short (heavy, carried far) is simply picked again on a later call.
    """
    placed = goal_errors(positions, goal) <= tolerance
    towers = towers_of(goal)
    tower_places = np.array([goal[t[0], :2] for t in towers])
    for tower in towers:
        # Blocks that are in place with their whole support in place stay; the first one that is not is next.
        level = 0
        while level < len(tower) and placed[tower[:level + 1]].all():
            level += 1
        if level == len(tower):
            continue
        block = tower[level]
        keep = set(tower[:level])
        near_block = np.linalg.norm(positions[:, :2] - positions[block, :2], axis=1) < 0.5 * BW
        covering = [b for b in np.flatnonzero(near_block) if positions[b, 2] > positions[block, 2] + 0.5]
        near_place = np.linalg.norm(positions[:, :2] - goal[block, :2], axis=1) < 1.2 * BW
        in_the_way = [b for b in np.flatnonzero(near_place) if b not in keep and b != block]
        obstacle = max(covering or in_the_way, key=lambda b: positions[b, 2], default=None)
        if obstacle is not None:
            action = np.array([*positions[obstacle, :2], *free_spot(positions, tower_places)])
        else:
            action = np.array([*positions[block, :2], *goal[block, :2]])
        return np.clip(action, -1.0, 1.0)
    return None
