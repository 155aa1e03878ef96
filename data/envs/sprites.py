"""``daft/Sprites-v0``: pymunk sprite scenes with the four tasks of Yoon et al. (ICML 2023)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from data.envs.base import ObjectSceneEnv
from data.envs.sprites_physics import SHAPE_NAMES, SpritesWorld
from data.envs.sprites_render import COLOUR_NAMES, MIN_SPRITE_PIXELS, SpriteRenderer
from data.envs.sprites_tasks import (
    AGENT_LOOK,
    COMPARISON_TASKS,
    DEFAULT_TASK,
    MIN_COMPARISON_SPRITES,
    TASKS,
    Placement,
    outcome,
    progress_distance,
    sample_looks,
)

ATTRIBUTE_NAMES = ("x", "y", "vx", "vy", "scale", "colour", "mass", "friction")
ACTION_NAMES = ("up", "left", "down", "right")
ACTION_DIRECTIONS = ((0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0))  # unit vectors, y up
#: Generalisation presets (Yoon et al., appendix): sprite colours, shapes and counts besides the agent.
SPLITS = {
    "train": {"colours": ("green", "red", "yellow"), "shapes": ("circle", "square"), "num_objects": (3, 5, 7)},
    "test": {"colours": COLOUR_NAMES, "shapes": SHAPE_NAMES, "num_objects": (2, 4, 6, 8)},
}
REWARD_TYPES = ("sparse", "dense")
SUCCESS_REWARD = 1.0
MIN_IMAGE_SIDE = 8  # pixels


class SpritesEnv(ObjectSceneEnv):
    """Sprites pushed around a walled unit square by a red circle, seen as an anti-aliased RGB image.

    ## Description
    Object 0 is the agent, a red circle; objects ``1..n`` are ``n = num_objects`` sprites whose shape is in
    ``shapes`` and colour in ``colours``, never a red circle, so the object the action moves is identifiable
    from pixels. All sprites (agent included) have the bounding-box side ``scale``. Every object is a
    non-rotating pymunk body with a latent mass (drawn from ``masses``) and floor friction (from ``frictions``):
    the agent pushes sprites, they collide with each other and with the walls, and a lighter or less rough
    sprite slides further when pushed (see ``data.envs.sprites_physics``). Mass and friction are not visible.

    Tasks (``task``): ``object_goal``: touch the target sprite (look ``target``, a blue square by default, which
    need not be among ``colours`` and ``shapes``; no distractor has it); touching any other sprite fails. ``object_interaction``: push the target (look ``target``) until its
    centre lies in ``goal_region`` (drawn grey); a distractor's centre there fails. ``object_comparison``:
    touch the odd one out; the other sprites are identical and it differs from them in colour or in shape.
    ``property_comparison``: touch the sprite whose colour (or shape) no other sprite has, while the other
    property varies (every other value occurs at least twice); touching another sprite fails. ``free``: no goal
    and no reward, for collecting data. The agent touches a sprite when they collide during the step or their
    centres are closer than ``scale``.

    ## Action Space
    ``Discrete(4)``: the agent is driven at ``AGENT_STEP`` = 0.05 arena units per step, moving exactly that
    far unless something resists it.

    | Num | Action | Direction |
    |-----|--------|-----------|
    | 0   | up     | +y        |
    | 1   | left   | -x        |
    | 2   | down   | -y        |
    | 3   | right  | +x        |

    ## Observation Space
    ``Box(0, 255, (H, W, 3), uint8)``: the RGB frame, image row 0 at the top of the arena (y = 1), black
    background. ``info`` carries the ground truth of ``data.envs.base`` after ``reset`` and every ``step``:
    ``masks`` (H, W) uint8 (0 background, ``i + 1`` object ``i``), ``objects`` (m, 8) float32 with columns
    ``attribute_names`` = x, y (centre, arena units, y up), vx, vy (arena units per step), scale, colour
    (index into ``colour_names``), mass, friction (0 for the agent, which the floor does not brake),
    ``classes`` (m,) int64 (the shape, index into ``class_names``; the agent is a circle), ``action_target``
    (0 after a step, -1 after reset) and ``contacts`` (m, m) bool (object pairs that collided during the
    step). Scene keys: ``target`` (object index of the target, -1 for ``free``), ``is_success``,
    ``reward_success`` and ``reward_shaping``.

    ## Rewards
    ``reward = reward_success + reward_shaping``: ``reward_success`` is ``SUCCESS_REWARD`` = 1 on the step that
    succeeds, else 0. With ``reward="dense"``, ``reward_shaping`` is the decrease during the step of the
    distance from the agent to the target (from the target to the goal centre for ``object_interaction``);
    with ``"sparse"`` (default) it is 0.

    ## Starting State
    The agent starts at ``agent_position`` (default the centre; None: anywhere), the sprites uniformly at
    random with bounding circles at least 0.02 apart, inside the walls and, for ``object_interaction``, off the
    goal region. The number of sprites is drawn from ``num_objects`` on every reset, looks, masses and
    frictions per sprite. All velocities are 0.

    ## Episode End
    Termination: success, or failure (a wrong sprite touched, or a distractor on the goal). Truncation: after
    ``max_steps`` steps (100 by default; the env truncates by itself).

    ## Arguments
    | Parameter | Type | Default | Description |
    |-----------|------|---------|-------------|
    | task | str | "object_goal" | one of ``TASKS`` |
    | split | str | "train" | preset of ``SPLITS``: train uses colours {green, red, yellow}, shapes {circle, square}, 3, 5 or 7 sprites; test all four colours, all three shapes, 2, 4, 6 or 8 sprites (counts below 3 are dropped for the comparison tasks) |
    | num_objects | int or sequence of int | preset | sprites besides the agent, drawn per reset; ``1`` gives single-sprite scenes (agent plus one sprite) for learning class templates |
    | colours | sequence of str | preset | sprite colours, from ``COLOUR_NAMES`` |
    | shapes | sequence of str | preset | sprite shapes, from ``SHAPE_NAMES`` |
    | scale | float | 0.15 | bounding-box side of every sprite, arena units |
    | masses | sequence of float | (4, 6, 8, 10) | per-sprite mass choices |
    | frictions | sequence of float | (0.4, 0.6, 0.8, 1.0) | per-sprite floor friction choices |
    | agent_mass | float | 1.0 | the agent's mass |
    | agent_force | float | 0.7 | the agent's drive force budget, mass * arena units / step^2; it pushes a sprite only while friction * mass * 0.04 is below it (0.7 moves every sprite of mass <= 13 and friction <= 1.3) |
    | target | (str, str) | ("blue", "square") | colour and shape of the target (object_goal, object_interaction) |
    | goal_region | (x0, y0, x1, y1) | (0, 0, 0.3, 0.3) | goal rectangle of object_interaction, arena units |
    | agent_position | (float, float) or None | (0.5, 0.5) | agent's start; None samples it |
    | image_size | int or (H, W) | 64 | frame size in pixels |
    | max_steps | int | 100 | step limit |
    | reward | str | "sparse" | "sparse" or "dense" |
    | render_mode | str or None | None | "rgb_array": ``render()`` returns the frame |

    Explicit ``colours``, ``shapes`` and ``num_objects`` override the ``split`` preset. ``max_objects`` is the
    largest object count including the agent, ``max(num_objects) + 1``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    colour_names = COLOUR_NAMES
    action_names = ACTION_NAMES

    def __init__(
        self,
        task: str = DEFAULT_TASK,
        split: str = "train",
        num_objects: int | Sequence[int] | None = None,
        colours: Sequence[str] | None = None,
        shapes: Sequence[str] | None = None,
        scale: float = 0.15,
        masses: Sequence[float] = (4.0, 6.0, 8.0, 10.0),
        frictions: Sequence[float] = (0.4, 0.6, 0.8, 1.0),
        agent_mass: float = 1.0,
        agent_force: float = 0.7,
        target: Sequence[str] = ("blue", "square"),
        goal_region: Sequence[float] = (0.0, 0.0, 0.3, 0.3),
        agent_position: Sequence[float] | None = (0.5, 0.5),
        image_size: int | Sequence[int] = 64,
        max_steps: int = 100,
        reward: str = "sparse",
        render_mode: str | None = None,
    ) -> None:
        self.task = _choice("task", task, TASKS)
        self.split = _choice("split", split, tuple(SPLITS))
        preset = SPLITS[split]
        self.colours = _names("colour", preset["colours"] if colours is None else colours, COLOUR_NAMES)
        self.shapes = _names("shape", preset["shapes"] if shapes is None else shapes, SHAPE_NAMES)
        self.scale = _positive("scale", scale, upper=0.5)
        self.masses = tuple(_positive("mass", m) for m in _non_empty("masses", masses))
        self.frictions = tuple(_positive("friction", f, allow_zero=True) for f in _non_empty("frictions", frictions))
        self.agent_mass = _positive("agent_mass", agent_mass)
        self.agent_force = _positive("agent_force", agent_force)
        self.target = _target(target)
        self.goal_region = _rectangle(goal_region)
        self.agent_position = _agent_position(agent_position, self.scale)
        self.image_size = _image_size(image_size)
        if self.scale * min(self.image_size) < MIN_SPRITE_PIXELS:
            raise ValueError(
                f"sprites of scale {self.scale} would be {self.scale * min(self.image_size):.1f} pixels wide at "
                f"image_size {list(self.image_size)}; they need at least {MIN_SPRITE_PIXELS} pixels"
            )
        self.max_steps = _count("max_steps", max_steps, low=1)
        self.reward_type = _choice("reward", reward, REWARD_TYPES)
        self.render_mode = _choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        keep_out = self.goal_region if self.task == "object_interaction" else None
        self._placement = Placement(self.scale, self.agent_position, keep_out)
        self.num_objects = self._sprite_counts(num_objects, preset["num_objects"])
        for n in self.num_objects:  # fail now, not at some later reset, if the looks cannot be drawn
            sample_looks(self.task, n, self.colours, self.shapes, self.target, np.random.default_rng(0))

        self.attribute_names = ATTRIBUTE_NAMES
        self.class_names = SHAPE_NAMES
        self.max_objects = max(self.num_objects) + 1
        h, w = self.image_size
        self.observation_space = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(len(ACTION_NAMES))
        self._renderer = SpriteRenderer(self.image_size, self.goal_region if keep_out is not None else None)
        self._world: SpritesWorld | None = None

    def _sprite_counts(self, num_objects: int | Sequence[int] | None, preset: Sequence[int]) -> tuple[int, ...]:
        if num_objects is None:
            counts = tuple(preset)
            if self.task in COMPARISON_TASKS:
                counts = tuple(n for n in counts if n >= MIN_COMPARISON_SPRITES)
        else:
            single = isinstance(num_objects, (int, np.integer))
            values = [num_objects] if single else _non_empty("num_objects", num_objects)
            counts = tuple(_count("num_objects", n, low=1) for n in values)
        if self.task in COMPARISON_TASKS and min(counts) < MIN_COMPARISON_SPRITES:
            raise ValueError(
                f"task {self.task!r} needs num_objects >= {MIN_COMPARISON_SPRITES} to have an odd one out, "
                f"got {list(counts)}"
            )
        most = self._placement.capacity - 1
        if max(counts) > most:
            raise ValueError(
                f"num_objects={max(counts)} sprites plus the agent do not fit in the arena at scale {self.scale}: "
                f"at most {most} sprites fit"
            )
        return counts

    def options(self) -> dict[str, Any]:
        """The resolved constructor options as JSON values: ``gym.make("daft/Sprites-v0", **options)`` rebuilds."""
        return {
            "task": self.task,
            "split": self.split,
            "num_objects": list(self.num_objects),
            "colours": list(self.colours),
            "shapes": list(self.shapes),
            "scale": self.scale,
            "masses": list(self.masses),
            "frictions": list(self.frictions),
            "agent_mass": self.agent_mass,
            "agent_force": self.agent_force,
            "target": list(self.target),
            "goal_region": list(self.goal_region),
            "agent_position": None if self.agent_position is None else list(self.agent_position),
            "image_size": list(self.image_size),
            "max_steps": self.max_steps,
            "reward": self.reward_type,
            "render_mode": self.render_mode,
        }

    def exploration_action(self, rng: np.random.Generator) -> int:
        """A uniformly random action drawn from ``rng``."""
        return int(rng.integers(self.action_space.n))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        n = int(self.num_objects[int(rng.integers(len(self.num_objects)))])
        looks, target = sample_looks(self.task, n, self.colours, self.shapes, self.target, rng)
        looks = [AGENT_LOOK, *looks]
        m = n + 1
        masses = np.concatenate([[self.agent_mass], rng.choice(self.masses, size=n)])
        frictions = np.concatenate([[0.0], rng.choice(self.frictions, size=n)])
        positions = self._placement.sample(m, rng)
        shapes = [shape for _, shape in looks]
        self._world = SpritesWorld(shapes, self.scale, positions, masses, frictions, self.agent_force)
        self._renderer.set_scene(shapes, self.scale, [colour for colour, _ in looks])
        self._classes = np.array([SHAPE_NAMES.index(s) for s in shapes], dtype=np.int64)  # (m,)
        colours = [COLOUR_NAMES.index(c) for c, _ in looks]
        fixed = np.stack([np.full(m, self.scale), colours, masses, frictions], axis=1)  # (m, 4)
        self._fixed = fixed.astype(np.float32)
        self._target = target + 1 if target >= 0 else -1
        self._steps = 0
        state = self._world.state()
        self._distance = progress_distance(self.task, state[:, :2], self._target, self.goal_region)
        return self._observe(state, np.zeros((m, m), dtype=np.bool_), -1, False, 0.0, 0.0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        self._world.step(ACTION_DIRECTIONS[_action_index(action)])
        self._steps += 1
        state = self._world.state()  # (m, 4)
        contacts = self._world.contacts()  # (m, m)
        success, failure = outcome(self.task, state[:, :2], contacts, self._target, self.scale, self.goal_region)
        distance = progress_distance(self.task, state[:, :2], self._target, self.goal_region)
        shaping = self._distance - distance if self.reward_type == "dense" else 0.0
        self._distance = distance
        reward_success = SUCCESS_REWARD if success else 0.0
        terminated = success or failure
        truncated = not terminated and self._steps >= self.max_steps
        obs, info = self._observe(state, contacts, 0, success, reward_success, shaping)
        return obs, reward_success + shaping, terminated, truncated, info

    def _observe(
        self,
        state: np.ndarray,
        contacts: np.ndarray,
        action_target: int,
        success: bool,
        reward_success: float,
        shaping: float,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._renderer.render(state[:, :2])
        objects = np.empty((len(state), len(ATTRIBUTE_NAMES)), dtype=np.float32)  # (m, A)
        objects[:, :4] = state
        objects[:, 4:] = self._fixed
        info = {
            "masks": self._renderer.mask.copy(),
            "objects": objects,
            "classes": self._classes.copy(),
            "action_target": action_target,
            "contacts": contacts,
            "target": self._target,
            "is_success": success,
            "reward_success": reward_success,
            "reward_shaping": shaping,
        }
        return self._renderer.frame.copy(), info

    def render(self) -> np.ndarray | None:
        """The current frame (``render_mode="rgb_array"``), None without a render mode."""
        if self.render_mode != "rgb_array" or self._world is None:
            return None
        return self._renderer.frame.copy()


def _action_index(action: Any) -> int:
    if isinstance(action, np.ndarray) and action.shape == () and np.issubdtype(action.dtype, np.integer):
        action = action.item()
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool) and 0 <= action < len(ACTION_NAMES):
        return int(action)
    raise ValueError(f"action must be an integer in 0..3 ({', '.join(ACTION_NAMES)}), got {action!r}")


def _choice(name: str, value: Any, valid: Sequence[Any]) -> Any:
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(map(repr, valid))}")
    return value


def _non_empty(name: str, values: Sequence[Any]) -> list[Any]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
        raise ValueError(f"{name} must be a non-empty sequence, got {values!r}")
    return list(values)


def _names(kind: str, values: Sequence[str], valid: Sequence[str]) -> tuple[str, ...]:
    names = _non_empty(f"{kind}s", values)
    for name in names:
        _choice(kind, name, valid)
    if len(set(names)) != len(names):
        raise ValueError(f"{kind}s {names} repeat a name")
    return tuple(names)


def _positive(name: str, value: Any, upper: float = float("inf"), allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or not (0 <= value if allow_zero else 0 < value) or value > upper:
        low = "0 <=" if allow_zero else "0 <"
        raise ValueError(f"{name} must be a finite number with {low} {name} <= {upper}, got {value!r}")
    return float(value)


def _count(name: str, value: Any, low: int) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _target(target: Sequence[str]) -> tuple[str, str]:
    if isinstance(target, str) or len(target) != 2:
        raise ValueError(f"target must be a (colour, shape) pair, got {target!r}")
    look = (_choice("target colour", target[0], COLOUR_NAMES), _choice("target shape", target[1], SHAPE_NAMES))
    if look == AGENT_LOOK:
        raise ValueError(f"target {look} looks like the agent; choose another colour or shape")
    return look


def _rectangle(region: Sequence[float]) -> tuple[float, float, float, float]:
    values = _non_empty("goal_region", region)
    if len(values) != 4 or not all(isinstance(v, (int, float, np.number)) for v in values):
        raise ValueError(f"goal_region must be (x0, y0, x1, y1), got {region!r}")
    x0, y0, x1, y1 = map(float, values)
    if not (0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0):
        raise ValueError(f"goal_region {list(values)} must satisfy 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1")
    return x0, y0, x1, y1


def _agent_position(position: Sequence[float] | None, scale: float) -> tuple[float, float] | None:
    if position is None:
        return None
    values = _non_empty("agent_position", position)
    low, high = scale / 2, 1.0 - scale / 2
    if len(values) != 2 or not all(isinstance(v, (int, float, np.number)) and low <= v <= high for v in values):
        raise ValueError(f"agent_position must be None or (x, y) with coordinates in [{low}, {high}], got {position!r}")
    return float(values[0]), float(values[1])


def _image_size(size: int | Sequence[int]) -> tuple[int, int]:
    values = [size, size] if isinstance(size, (int, np.integer)) else _non_empty("image_size", size)
    if len(values) != 2 or not all(isinstance(v, (int, np.integer)) and v >= MIN_IMAGE_SIDE for v in values):
        raise ValueError(f"image_size must be an int or (H, W) of ints >= {MIN_IMAGE_SIDE}, got {size!r}")
    return int(values[0]), int(values[1])
