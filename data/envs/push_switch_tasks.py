"""Push & Switch task pieces: the paper's settings and parameter sets, placements, goals and the exploration policy.

Everything here is in the table frame (``push_switch_scene``): x, y in [-1, 1] over the table top, z in box widths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.envs.push_switch_scene import ANGLE_LIMIT, BOX_SIZE, LEVER_LENGTH, TABLE_HALF

MAX_PER_CLASS = 3  # boxes, and switches, per scene at most
#: The paper's latent parameter sets (Feng & Magliacane 2023, App. D): training, and the two test sets whose
#: union the ``test`` split draws from (outside the training range, and between its values).
TRAIN_MASSES = (4.0, 6.0, 8.0, 10.0)
TRAIN_FRICTIONS = (0.4, 0.6, 0.8, 1.0)
TEST_MASSES_OUTSIDE, TEST_MASSES_BETWEEN = (1.0, 2.0, 3.0, 11.0, 13.0), (3.0, 5.0, 7.0, 9.0)
TEST_FRICTIONS_OUTSIDE, TEST_FRICTIONS_BETWEEN = (0.1, 0.2, 1.1, 1.3), (0.5, 0.7, 0.9)
SPLITS = {
    "train": (TRAIN_MASSES, TRAIN_FRICTIONS),
    "test": (tuple(sorted(set(TEST_MASSES_OUTSIDE) | set(TEST_MASSES_BETWEEN))),
             tuple(sorted(set(TEST_FRICTIONS_OUTSIDE) | set(TEST_FRICTIONS_BETWEEN)))),
}
#: The paper's training tasks and its eight test settings (Table 1): (boxes, switches, split).
TRAINING_TASKS = ((1, 0), (0, 1), (2, 0), (0, 2))
#: The training tasks as evaluation settings (training masses and frictions).
TRAINING_SETTINGS = {"1-Push": (1, 0, "train"), "1-Switch": (0, 1, "train"), "2-Push": (2, 0, "train"),
                     "2-Switch": (0, 2, "train")}
SETTINGS = {
    "2-Push + 2-Switch (S)": (2, 2, "train"),
    "3-Push + 3-Switch (S+O)": (3, 3, "train"),
    "2-Push (L)": (2, 0, "test"),
    "2-Switch (L)": (0, 2, "test"),
    "3-Push (L+O)": (3, 0, "test"),
    "3-Switch (L+O)": (0, 3, "test"),
    "2-Push + 2-Switch (L+S)": (2, 2, "test"),
    "3-Push + 3-Switch (L+O+S)": (3, 3, "test"),
}

DELTA = 0.03  # m, largest effector displacement per step along each axis
STEP_XY, STEP_Z = DELTA / TABLE_HALF, DELTA / BOX_SIZE  # the same in table units and box widths
BOX_TOLERANCE = 0.2  # table units (0.05 m, one box width): a box within this of its goal is placed
TARGET_ANGLE = 0.55  # rad, a switch's goal is this angle on the side opposite to where it starts
ANGLE_TOLERANCE = 0.15  # rad: a switch within this of its goal angle is flipped (resting at its stop counts)
PLACE_LIMIT = 0.7  # objects and box goals lie within |x|, |y| <= this
MIN_GAP = 0.35  # table units between object centres (a switch's lever and head reach 0.18 from its base)
MIN_GOAL_TRAVEL, MAX_GOAL_TRAVEL = 0.3, 0.6  # table units from a box to its goal (Fetch: 0.15 m at most)
EFFECTOR_START_Z = 3.0  # box widths: the effector starts above every box and lever
MAX_DRAWS = 200  # placements tried before giving up
# Exploration policy
P_WANDER = 0.25  # probability that a plan is a random move rather than a push of an object
PUSH_Z = 0.3  # box widths, fingers' bottom height when pushing a box
LEVER_Z = 0.8  # box widths, fingers' bottom height when flicking a lever (halfway up it, under the head)
CLEAR_Z = 2.6  # box widths, height that passes over boxes and levers
LEVER_REACH = 0.45  # table units from a switch base where a flick starts and ends
REACH_LIMIT = 0.97  # table units: waypoints stay inside the effector's range (+-1)
P_CLOSED = 0.75  # probability that a switch flick closes the fingers
ACTION_NOISE = 0.2  # std of the Gaussian noise added to the plan's action
WAYPOINT_STEPS = 12  # steps spent on one waypoint at most
WAYPOINT_REACHED = np.array([0.08, 0.08, 0.3])  # table units (x, y) and box widths (z)


@dataclass(frozen=True)
class Layout:
    """Where the objects start and what the goals are, for ``num_push`` boxes then ``num_switch`` switches."""

    effector: np.ndarray  # (3,) table frame
    boxes: np.ndarray  # (P, 2)
    yaws: np.ndarray  # (P,) rad
    box_goals: np.ndarray  # (P, 2)
    bases: np.ndarray  # (S, 2) switch positions
    start_angles: np.ndarray  # (S,) rad, at a stop
    goal_angles: np.ndarray  # (S,) rad


def sample_layout(rng: np.random.Generator, num_push: int, num_switch: int) -> Layout:
    """Non-overlapping boxes and switches; each box's goal ``MIN_GOAL_TRAVEL`` to ``MAX_GOAL_TRAVEL`` from it, clear
    of the switches and of the other goals; each switch's goal on the side opposite to its start."""
    for _ in range(MAX_DRAWS):
        spots = _scatter(rng, np.zeros((0, 2)), num_push + num_switch)
        goals = None if spots is None else _scatter(rng, spots[num_push:], num_push, around=spots[:num_push])
        if goals is not None:
            break
    else:
        raise RuntimeError(f"no placement of {num_push} boxes and {num_switch} switches in {MAX_DRAWS} draws")
    sides = rng.choice([-1.0, 1.0], num_switch)
    effector = np.array([*rng.uniform(-0.5, 0.5, 2), EFFECTOR_START_Z])
    return Layout(effector, spots[:num_push], rng.uniform(-np.pi, np.pi, num_push), goals, spots[num_push:],
                  sides * ANGLE_LIMIT, -sides * TARGET_ANGLE)


def _scatter(rng: np.random.Generator, taken: np.ndarray, count: int,
             around: np.ndarray | None = None) -> np.ndarray | None:
    """``count`` points (count, 2) within ``PLACE_LIMIT``, one by one, each ``MIN_GAP`` from ``taken`` and the points
    before it (point ``i`` at ``MIN_GOAL_TRAVEL`` to ``MAX_GOAL_TRAVEL`` from ``around[i]``); None if one finds no
    room."""
    points = list(taken)
    for i in range(count):
        for _ in range(MAX_DRAWS):
            if around is None:
                p = rng.uniform(-PLACE_LIMIT, PLACE_LIMIT, 2)
            else:
                heading, reach = rng.uniform(-np.pi, np.pi), rng.uniform(MIN_GOAL_TRAVEL, MAX_GOAL_TRAVEL)
                p = around[i] + reach * np.array([np.cos(heading), np.sin(heading)])
            if np.abs(p).max() <= PLACE_LIMIT and all(np.linalg.norm(p - q) >= MIN_GAP for q in points):
                points.append(p)
                break
        else:
            return None
    return np.array(points[len(taken):]).reshape(count, 2)


def goal_errors(boxes: np.ndarray, box_goals: np.ndarray, angles: np.ndarray, goal_angles: np.ndarray) -> np.ndarray:
    """(P + S,) each object's distance from its goal in tolerances: <= 1 is done."""
    return np.concatenate([np.linalg.norm(boxes - box_goals, axis=-1) / BOX_TOLERANCE,
                           np.abs(angles - goal_angles) / ANGLE_TOLERANCE])


class Explorer:
    """The data-collection policy: a sequence of plans, each a few waypoints for the effector, followed with a
    proportional controller plus noise. A plan pushes a box through its centre in a random direction, flicks a
    switch's lever from one side to the other, or (``P_WANDER``) moves to a random point."""

    def __init__(self) -> None:
        self.waypoints: list[np.ndarray] = []
        self.steps_on_waypoint = 0
        self.grip = 0.0

    def reset(self) -> None:
        self.waypoints, self.steps_on_waypoint = [], 0

    def action(self, rng: np.random.Generator, effector: np.ndarray, boxes: np.ndarray, bases: np.ndarray,
               angles: np.ndarray) -> np.ndarray:
        """The next action (4,) float32 from the effector's (3,) and the objects' current table-frame state."""
        while self.waypoints and (np.abs(self.waypoints[0] - effector) < WAYPOINT_REACHED).all():
            self._next()
        if not self.waypoints or self.steps_on_waypoint >= WAYPOINT_STEPS:
            self._next()
        if not self.waypoints:
            self._plan(rng, effector, boxes, bases, angles)
        self.steps_on_waypoint += 1
        move = toward(effector, self.waypoints[0]) + rng.normal(0.0, ACTION_NOISE, 3)
        return np.clip(np.append(move, self.grip), -1.0, 1.0).astype(np.float32)

    def _next(self) -> None:
        if self.waypoints:
            self.waypoints.pop(0)
        self.steps_on_waypoint = 0

    def _plan(self, rng: np.random.Generator, effector: np.ndarray, boxes: np.ndarray, bases: np.ndarray,
              angles: np.ndarray) -> None:
        self.grip = float(rng.uniform(-1.0, 1.0))
        n = len(boxes) + len(bases)
        if n == 0 or rng.random() < P_WANDER:
            self.waypoints = [np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(0.1, CLEAR_Z)])]
            return
        i = int(rng.integers(n))
        if i < len(boxes):
            heading = rng.uniform(-np.pi, np.pi)
            d = np.array([np.cos(heading), np.sin(heading)])
            start, end, z = boxes[i] - 0.35 * d, boxes[i] + rng.uniform(0.2, 0.8) * d, PUSH_Z
        else:
            j = i - len(boxes)
            side = np.sign(angles[j]) if rng.random() < 0.75 else -np.sign(angles[j])  # mostly towards a flip
            d = np.array([-side, 0.0])
            if rng.random() < P_CLOSED:
                self.grip = -1.0  # open fingers straddle the lever head and pass it by
            start, end, z = bases[j] - LEVER_REACH * d, bases[j] + LEVER_REACH * d, LEVER_Z
        start, end = np.clip(start, -REACH_LIMIT, REACH_LIMIT), np.clip(end, -REACH_LIMIT, REACH_LIMIT)
        self.waypoints = [np.array([*start, CLEAR_Z]), np.array([*start, z]), np.array([*end, z]),
                          np.array([*end, CLEAR_Z])]


def scripted_action(objects: np.ndarray, goals: np.ndarray, num_push: int) -> np.ndarray:
    """A goal-aware reference controller (4,) float32, from ``info["objects"]`` (m, 14) and ``info["goals"]``
    (m, 3) alone: it takes the first box or switch not yet at its goal, comes down behind it (behind the box
    seen from its goal, on the lever head's side of a switch) with closed fingers, and pushes through it."""
    effector, boxes, switches = objects[0, :3], objects[1:1 + num_push], objects[1 + num_push:]
    errors = goal_errors(boxes[:, :2], goals[1:1 + num_push, :2], switches[:, 7], goals[1 + num_push:, 2])
    todo = np.flatnonzero(errors > np.r_[np.full(num_push, 0.5), np.ones(len(switches))])  # boxes: well inside
    if todo.size == 0:
        return np.array([0.0, 0.0, 0.0, -1.0], np.float32)
    i = int(todo[0])
    if i < num_push:
        box, goal = boxes[i, :2], goals[1 + i, :2]
        d = (goal - box) / max(np.linalg.norm(goal - box), 1e-9)
        n = np.array([-d[1], d[0]])
        offset = effector[:2] - box
        side = offset @ n
        # push through the box towards its goal, steering sideways against the effector's offset from the line
        start, through, z = box - 0.3 * d, box + 0.25 * d - side * n, PUSH_Z
        ready = offset @ d < -0.1 and abs(side) < 0.12
    else:
        base, angle = switches[i - num_push, :2], switches[i - num_push, 7]
        side = 1.0 if goals[1 + i, 2] < 0 else -1.0  # the lever head starts on this side of the base
        head_x = base[0] + np.sin(angle) * LEVER_LENGTH / TABLE_HALF
        # push the head past upright towards the far stop (a stiff hinge holds the lever where it is left)
        start, through, z = base + (side * LEVER_REACH, 0.0), base - (side * 0.25, 0.0), LEVER_Z
        start = np.clip(start, -REACH_LIMIT, REACH_LIMIT)
        ready = (effector[0] - head_x) * side > 0.03 and abs(effector[1] - base[1]) < 0.04
    low = effector[2] < z + 0.5
    if low and ready:
        target = np.array([*through, z])
    elif low:
        target = np.array([*effector[:2], CLEAR_Z])  # rise before moving over the objects
    elif np.abs(effector[:2] - start).max() > 0.04:
        target = np.array([*start, CLEAR_Z])
    else:
        target = np.array([*start, z])
    return np.append(toward(effector, target), -1.0).astype(np.float32)


def toward(effector: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The displacement action (3,) that moves the effector straight at ``target`` (table frame), at full speed
    until one step short of it."""
    move = (target - effector) / np.array([STEP_XY, STEP_XY, STEP_Z])
    return move / max(1.0, float(np.abs(move).max()))
