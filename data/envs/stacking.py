"""``daft/Stacking-v0``: pick-and-place block stacking in MuJoCo, from images, towards a goal image."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import data.envs.stacking_gl  # noqa: F401  (must precede mujoco: picks the headless GL backend)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np

from data.envs.mujoco_views import MujocoSceneEnv, SceneCamera
from data.envs.stacking_goals import BW, MIN_BLOCK_GAP, goal_errors, sample_goal, sample_spots
from data.envs.stacking_gripper import ContactRecorder, Gripper, bind_block
from data.envs.stacking_scene import (
    CLASS_NAMES,
    COLOUR_NAMES,
    build_model,
    configure_blocks,
    from_table_frame,
    scene_ids,
    to_table_frame,
)

MAX_BLOCKS = 8
TRAIN_MASSES = (1.0, 1.5, 2.0, 2.5)  # kg, the paper's training set
TEST_MASSES = (0.5, 1.25, 2.25, 3.0)  # kg, the paper's test set
SPLITS = {"train": TRAIN_MASSES, "test": TEST_MASSES}
ATTRIBUTE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "colour", "mass")
MAX_PLACEMENT_DRAWS = 100  # initial placements tried before giving up
# Exploration policy (table frame)
P_RANDOM_PICK = 0.1  # probability of a pick at a random point instead of at a block
P_ONTO_BLOCK = 0.5  # probability of placing onto another block instead of at a random point on the table
PICK_JITTER = 0.15 * BW  # std of the pick point around the block centre
PLACE_JITTER = 0.25 * BW  # std of the place point around the centre of the block placed onto
PLACE_LIMIT = 0.9  # random place points stay within |x|, |y| <= this


class StackingEnv(MujocoSceneEnv):
    """Blocks on a table, moved by pick-and-place actions towards a goal arrangement shown as an image.

    ## Description
    A table seen by a fixed camera with ``num_blocks`` (1 to 8) free blocks, each a cube or a cylinder of one
    block width, with a palette colour and a latent mass. Every episode samples a goal: the blocks shuffled into
    towers at target places (``stacking_goals.sample_goal``), rendered with the same camera as ``goal_image``.

    ## Frames
    The *table frame*: x, y in [-1, 1] over the table top (1 unit = ``TABLE_HALF`` = 0.2 m = 4 block widths), z the
    height of a block's centre above the table in block widths (a block on the table has z = 0.5). Actions,
    ``info["objects"]`` and ``info["goal_positions"]`` all use it.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: ``(pick_x, pick_y, place_x, place_y)`` in the table frame. The pick binds the
    topmost block under the pick point (within half a block width), else the nearest within one block width, else
    nothing (the step then changes nothing). The bound block is lifted, carried to the place point, lowered onto
    whatever is there and released, and the physics runs until the scene is at rest. The gripper is force limited
    with a fixed time budget (``stacking_gripper``): a heavy block carried far lands short of the place point.

    ## Observation Space
    ``Dict(image=Box(0, 255, (H, W, 3), uint8), goal_image=Box(0, 255, (H, W, 3), uint8))``.

    ## Rewards
    ``-goal_distance``: minus the mean distance, in block widths, of the blocks from their goal positions (x, y
    converted from table units to block widths). ``info["goal_distance"]`` holds the term.

    ## Episode End
    Terminated on success (every block within ``success_tolerance`` block widths of its goal position); truncated
    after ``max_steps`` steps (default ``2 * num_blocks``).

    ## Ground truth (``info``, see ``data.envs.base``)
    ``masks`` (H, W) uint8 from MuJoCo's segmentation rendering (geoms mapped to blocks, 0 background, i + 1 block
    i); ``objects`` (m, 12) float32 with columns ``attribute_names`` (velocities in table units and block widths
    per second, ``colour`` an index into ``colour_names``, ``mass`` in kg); ``classes`` (m,) int64 into
    ``class_names``; ``action_target`` the picked block or -1; ``contacts`` (m, m) bool, blocks that touched in
    MuJoCo's contact list during the step; ``goal_positions`` (m, 3) float32; ``is_success`` bool; plus
    ``goal_distance``, ``settled`` (the physics came to rest before its cap) and ``physics_steps``.

    ## Arguments
    ``num_blocks`` (int, 4), ``split`` ("train" | "test": mass set), ``masses`` (sequence of kg overriding the
    split), ``classes`` and ``colours`` (names each block's class and colour are drawn from, colours without
    repetition while there are enough), ``image_size`` (int or (H, W), 64), ``max_steps`` (int, 2 * num_blocks),
    ``success_tolerance`` (block widths, 0.5), ``render_mode`` (None | "rgb_array").
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    extra_info_keys = ("goal_positions",)
    colour_names = COLOUR_NAMES

    def __init__(self, num_blocks: int = 4, split: str = "train", masses: Sequence[float] | None = None,
                 classes: Sequence[str] = CLASS_NAMES, colours: Sequence[str] = COLOUR_NAMES,
                 image_size: int | Sequence[int] = 64, max_steps: int | None = None, success_tolerance: float = 0.5,
                 render_mode: str | None = None) -> None:
        if isinstance(num_blocks, bool) or not isinstance(num_blocks, (int, np.integer)) \
                or not 1 <= num_blocks <= MAX_BLOCKS:
            raise ValueError(f"num_blocks must be an int in 1..{MAX_BLOCKS}, got {num_blocks!r}")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLITS)}")
        self._masses = np.asarray(SPLITS[split] if masses is None else masses, dtype=float)
        if self._masses.ndim != 1 or self._masses.size == 0 or not (np.isfinite(self._masses)
                                                                    & (self._masses > 0)).all():
            raise ValueError(f"masses must be a non-empty sequence of positive kg values, got {masses!r}")
        self._class_ids = _indices("class", classes, CLASS_NAMES)
        self._colour_ids = _indices("colour", colours, COLOUR_NAMES)
        size = (image_size, image_size) if isinstance(image_size, (int, np.integer)) else tuple(image_size)
        if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size):
            raise ValueError(f"image_size must be a positive int or (height, width), got {image_size!r}")
        max_steps = 2 * num_blocks if max_steps is None else max_steps
        if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if not isinstance(success_tolerance, (int, float)) or not success_tolerance > 0:
            raise ValueError(f"success_tolerance must be positive (block widths), got {success_tolerance!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}")

        self.num_blocks, self.split, self.height, self.width = int(num_blocks), split, int(size[0]), int(size[1])
        self.max_steps, self.success_tolerance, self.render_mode = int(max_steps), float(success_tolerance), render_mode
        self._options = {"num_blocks": self.num_blocks, "split": split,
                         "masses": None if masses is None else self._masses.tolist(),
                         "classes": [CLASS_NAMES[i] for i in self._class_ids],
                         "colours": [COLOUR_NAMES[i] for i in self._colour_ids],
                         "image_size": [self.height, self.width], "max_steps": self.max_steps,
                         "success_tolerance": self.success_tolerance}
        self.attribute_names, self.class_names, self.max_objects = ATTRIBUTE_NAMES, CLASS_NAMES, self.num_blocks

        image = gym.spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        self.observation_space = gym.spaces.Dict({"image": image, "goal_image": image})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

        self.model = build_model(self.num_blocks, self.height, self.width)
        self.data = mujoco.MjData(self.model)
        self.ids = scene_ids(self.model, self.num_blocks)
        self.gripper = Gripper(self.model, self.data, self.ids)
        self.camera = SceneCamera(self.model, self.ids.camera, self.ids.geom_block, self.height, self.width)
        self._classes = np.zeros(self.num_blocks, dtype=np.int64)  # (m,)
        self._colours = np.zeros(self.num_blocks, dtype=np.int64)  # (m,)
        self._block_masses = np.zeros(self.num_blocks)  # (m,) kg
        self._goal = np.zeros((self.num_blocks, 3))  # (m, 3) table frame
        self._goal_image = np.zeros((self.height, self.width, 3), np.uint8)
        self._image = self._goal_image.copy()
        self._steps = 0

    # --- Gymnasium API ---

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self._classes = self._class_ids[rng.integers(len(self._class_ids), size=self.num_blocks)]
        self._colours = self._colour_ids[rng.choice(len(self._colour_ids), self.num_blocks,
                                                    replace=len(self._colour_ids) < self.num_blocks)]
        self._block_masses = self._masses[rng.integers(len(self._masses), size=self.num_blocks)]
        mujoco.mj_resetData(self.model, self.data)
        configure_blocks(self.model, self.data, self.ids, self._classes, self._colours, self._block_masses)

        self._goal = sample_goal(rng, self.num_blocks)
        self._set_blocks(self._goal, np.zeros(self.num_blocks))
        self._goal_image = self.render_views()[0]
        for _ in range(MAX_PLACEMENT_DRAWS):
            spots = sample_spots(rng, self.num_blocks, MIN_BLOCK_GAP)
            self._set_blocks(np.column_stack([spots, np.full(self.num_blocks, 0.5)]),
                             rng.uniform(-np.pi, np.pi, self.num_blocks))
            contacts = ContactRecorder(self.ids.geom_block, self.num_blocks)
            contacts.record(self.data)
            if not contacts.touched.any():
                break
        else:
            raise RuntimeError(f"no contact-free placement of {self.num_blocks} blocks in {MAX_PLACEMENT_DRAWS} draws")
        self._steps = 0
        return self._observe(action_target=-1, contacts=contacts.touched, physics_steps=0, settled=True)[:2]

    def step(self, action: Any):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,) (pick_x, pick_y, place_x, place_y), got {action.shape}")
        if not np.isfinite(action).all() or np.abs(action).max() > 1.0 + 1e-6:
            raise ValueError(f"action values must be finite and within [-1, 1], got {action.tolist()}")
        pick, place = from_table_frame(np.array([[*action[:2], 0.0], [*action[2:], 0.0]]))[:, :2]  # (2,) m each
        contacts = ContactRecorder(self.ids.geom_block, self.num_blocks)
        before = self.gripper.physics_steps
        target = bind_block(pick, self.gripper.block_pos())
        settled = True
        if target < 0:
            contacts.record(self.data)  # nothing moves: the contacts are the resting ones
        else:
            self.gripper.pick_and_place(target, place, contacts)
            settled = self.gripper.settle(contacts)
        self._steps += 1
        obs, info, reward = self._observe(target, contacts.touched, self.gripper.physics_steps - before, settled)
        return obs, reward, bool(info["is_success"]), self._steps >= self.max_steps, info

    # --- ObjectSceneEnv API ---

    def exploration_action(self, rng: np.random.Generator) -> np.ndarray:
        """Mostly pick a block (near its centre) and place it on the table or onto another block (off centre, so
        that stacks sometimes topple); sometimes pick a random point, which may bind nothing."""
        pos = self.block_positions()  # (m, 3)
        on_table = np.flatnonzero((np.abs(pos[:, :2]).max(axis=1) <= 1.0) & (pos[:, 2] > 0.0))
        random_pick, onto_block = rng.random(2) < (P_RANDOM_PICK, P_ONTO_BLOCK)
        picked = -1
        if random_pick or on_table.size == 0:
            pick = rng.uniform(-1.0, 1.0, 2)
        else:
            picked = rng.choice(on_table)
            pick = pos[picked, :2] + rng.normal(0.0, PICK_JITTER, 2)
        others = on_table[on_table != picked]
        if onto_block and others.size:
            place = pos[rng.choice(others), :2] + rng.normal(0.0, PLACE_JITTER, 2)
        else:
            place = rng.uniform(-PLACE_LIMIT, PLACE_LIMIT, 2)
        return np.clip(np.concatenate([pick, place]), -1.0, 1.0).astype(np.float32)

    # --- scene state ---

    def block_positions(self) -> np.ndarray:
        """Current block centres (m, 3) in the table frame."""
        return to_table_frame(self.gripper.block_pos())

    @property
    def goal_positions(self) -> np.ndarray:
        """This episode's goal block centres (m, 3) in the table frame."""
        return self._goal.copy()

    @property
    def block_masses(self) -> np.ndarray:
        """This episode's block masses (m,) in kg."""
        return self._block_masses.copy()

    def _set_blocks(self, positions: np.ndarray, yaws: np.ndarray) -> None:
        """Place the blocks upright at table-frame ``positions`` (m, 3) with headings ``yaws`` (m,) rad, at rest."""
        world = from_table_frame(positions)
        for i, adr in enumerate(self.ids.qpos):
            self.data.qpos[adr:adr + 3] = world[i]
            self.data.qpos[adr + 3:adr + 7] = (np.cos(yaws[i] / 2), 0.0, 0.0, np.sin(yaws[i] / 2))
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def renderer(self) -> mujoco.Renderer:
        """The scene's lean renderer (``mujoco_views.SceneCamera``), created on first use and freed by ``close``."""
        return self.camera.renderer

    def render_views(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera image (H, W, 3) uint8 and block masks (H, W) uint8 of the current state."""
        return self.camera.views(self.data)

    def _observe(self, action_target: int, contacts: np.ndarray, physics_steps: int, settled: bool):
        """(observation, info, reward) of the current state."""
        self._image, masks = self.render_views()
        pos = self.block_positions()
        vel = self.data.qvel[self.ids.qvel[:, None] + np.arange(3)]  # (m, 3) m/s, world frame
        quat = self.data.xquat[self.ids.body]  # (m, 4)
        objects = np.column_stack([pos, quat, to_table_frame(vel), self._colours, self._block_masses])
        errors = goal_errors(pos, self._goal)
        distance = float(errors.mean())
        info = {"masks": masks, "objects": objects.astype(np.float32), "classes": self._classes.copy(),
                "action_target": int(action_target), "contacts": contacts.copy(),
                "goal_positions": self._goal.astype(np.float32),
                "is_success": bool((errors <= self.success_tolerance).all()), "goal_distance": distance,
                "settled": settled, "physics_steps": int(physics_steps)}
        obs = {"image": self._image.copy(), "goal_image": self._goal_image.copy()}
        return obs, info, -distance


def _indices(kind: str, names: Sequence[str], valid: tuple[str, ...]) -> np.ndarray:
    """Indices of ``names`` in ``valid``; ValueError naming the valid choices for an unknown or empty selection."""
    if isinstance(names, str) or len(names) == 0:
        raise ValueError(f"{kind}s must be a non-empty sequence of names from {list(valid)}, got {names!r}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise ValueError(f"unknown {kind} {unknown[0]!r}; choose from {list(valid)}")
    return np.array([valid.index(n) for n in names], dtype=np.int64)
