"""``daft/PushSwitch-v0``: an end effector pushes boxes to goal positions and flips switches, in MuJoCo."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import data.envs.stacking_gl  # noqa: F401  (must precede mujoco: picks the headless GL backend)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np

from data.envs.mujoco_views import MujocoSceneEnv, SceneCamera
from data.envs.push_switch_scene import (
    CLASS_NAMES,
    COLOUR_NAMES,
    GAP_MAX,
    SHAPE_NAMES,
    build_model,
    configure_objects,
    from_table_frame,
    scene_ids,
    to_table_frame,
)
from data.envs.push_switch_tasks import DELTA, MAX_PER_CLASS, SPLITS, Explorer, goal_errors, sample_layout
from data.envs.stacking_gripper import ContactRecorder

ATTRIBUTE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "yaw", "angle", "vangle", "gap", "colour", "shape", "mass",
                   "friction")
#: The attributes each class has (the other columns of ``info["objects"]`` are 0 for it).
CLASS_ATTRIBUTES = {
    "effector": ("x", "y", "z", "vx", "vy", "vz", "gap"),
    "box": ("x", "y", "z", "vx", "vy", "vz", "yaw", "colour", "shape", "mass", "friction"),
    "switch": ("x", "y", "angle", "vangle", "colour", "shape", "mass", "friction"),
}
GOAL_NAMES = ("goal_x", "goal_y", "goal_angle")
SUBSTEPS = 25  # physics steps per action (0.1 s)
STEPS_PER_OBJECT = 30  # default step limit per box and switch
#: Columns of the observation's ``state`` rows: class one-hot, kinematics, colour and shape one-hots, goal.
FEATURE_NAMES = (*(f"is_{c}" for c in CLASS_NAMES), "x", "y", "z", "vx", "vy", "vz", "cos_yaw", "sin_yaw", "angle",
                 "vangle", "gap", *(f"colour_{c}" for c in COLOUR_NAMES), *(f"shape_{s}" for s in SHAPE_NAMES),
                 *GOAL_NAMES)


class PushSwitchEnv(MujocoSceneEnv):
    """Boxes pushed to goal positions and switches flipped by an end effector on a table (Fetch Push & Switch).

    ## Description
    Object 0 is the end effector (two fingers under a palm), then ``num_push`` boxes (cubes or cylinders), then
    ``num_switch`` switches (a lever on a hinge; its angle is the state that matters). Each box and switch has a
    palette colour, a shape, and latent mass and friction drawn from the ``split``'s sets (the paper's: train
    masses {4, 6, 8, 10}, frictions {0.4, 0.6, 0.8, 1.0}; test from {1, 2, 3, 11, 13} and {3, 5, 7, 9}, and
    {0.1, 0.2, 1.1, 1.3} and {0.5, 0.7, 0.9}). A heavy or rough box moves less under the same push and slides
    less far after it; a heavy lever is harder to lift past upright, a rough hinge turns less
    (``push_switch_scene``). Past upright, a lever falls on to its stop at +-0.6 rad when its weight beats its
    hinge's friction; a rough hinge holds it where the push left it.

    ## Frames
    The table frame: x, y in [-1, 1] over the table top (1 unit = 0.25 m = 5 box widths), z in box widths above
    the table (a box's centre is at 0.5). Velocities in those units per second, angles in rad.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: the effector's displacement along x, y, z (1 = ``DELTA`` = 0.03 m), through
    force-limited position servos, and the finger opening (-1 closed, 1 open). A step runs ``SUBSTEPS`` physics
    steps (0.1 s).

    ## Observation Space
    ``Dict(image=Box(0, 255, (H, W, 3), uint8), state=Box(-inf, inf, (m, F), float32))``: ``state`` has one row
    per object with columns ``FEATURE_NAMES`` (class, colour and shape one-hots, pose, velocity, switch angle,
    finger gap, and the object's goal), m = 1 + num_push + num_switch. With ``images=False`` the scene is
    symbolic: no ``image``, no ``masks`` in ``info``, and no rendering cost (about 3x the steps per second).

    ## Rewards
    ``-goal_distance``: minus the mean over boxes and switches of each one's distance from its goal in
    tolerances (a box's distance from its goal position over ``BOX_TOLERANCE`` = 0.2 table units, a switch's
    angle error over ``ANGLE_TOLERANCE`` = 0.15 rad).

    ## Episode End
    Terminated on success (every box and switch within its tolerance); truncated after ``max_steps`` steps
    (default ``STEPS_PER_OBJECT`` = 30 per box and switch).

    ## Ground truth (``info``, see ``data.envs.base``)
    ``masks`` (with images); ``objects`` (m, 14) float32 with columns ``attribute_names`` (``CLASS_ATTRIBUTES`` says which a
    class has; the others are 0); ``classes`` (effector, box, switch); ``action_target`` the box or switch the
    effector touched for the most physics steps of the step, -1 if none; ``contacts`` (m, m) objects that touched
    (the effector included); ``goals`` (m, 3) float32 ``GOAL_NAMES`` (0 where a class has none); ``is_success``;
    ``goal_distance``; ``errors`` (m - 1,) each box's and switch's distance from its goal in tolerances.

    ## Arguments
    ``num_push`` (0-3, 1), ``num_switch`` (0-3, 1), at least one object; ``split`` ("train" | "test");
    ``masses``, ``frictions`` (sequences overriding the split); ``image_size`` (int or (H, W), 64); ``images``
    (bool, True); ``max_steps``; ``render_mode`` (None | "rgb_array").
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    extra_info_keys = ("goals",)
    colour_names = COLOUR_NAMES
    class_attributes = CLASS_ATTRIBUTES

    def __init__(self, num_push: int = 1, num_switch: int = 1, split: str = "train",
                 masses: Sequence[float] | None = None, frictions: Sequence[float] | None = None,
                 image_size: int | Sequence[int] = 64, images: bool = True, max_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        for name, value in (("num_push", num_push), ("num_switch", num_switch)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= MAX_PER_CLASS:
                raise ValueError(f"{name} must be an int in 0..{MAX_PER_CLASS}, got {value!r}")
        if num_push + num_switch == 0:
            raise ValueError("a scene needs at least one box or switch: num_push + num_switch must be >= 1")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLITS)}")
        self._masses = _positive("masses", SPLITS[split][0] if masses is None else masses)
        self._frictions = _positive("frictions", SPLITS[split][1] if frictions is None else frictions)
        size = (image_size, image_size) if isinstance(image_size, (int, np.integer)) else tuple(image_size)
        if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size):
            raise ValueError(f"image_size must be a positive int or (height, width), got {image_size!r}")
        max_steps = STEPS_PER_OBJECT * (num_push + num_switch) if max_steps is None else max_steps
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if not isinstance(images, bool):
            raise ValueError(f"images must be True or False, got {images!r}")
        if render_mode is not None and not images:
            raise ValueError("render_mode needs images=True")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}")
        self.num_push, self.num_switch, self.split, self.images = int(num_push), int(num_switch), split, images
        self.height, self.width, self.max_steps, self.render_mode = int(size[0]), int(size[1]), int(max_steps), render_mode
        self._options = {"num_push": self.num_push, "num_switch": self.num_switch, "split": split,
                         "masses": None if masses is None else self._masses.tolist(),
                         "frictions": None if frictions is None else self._frictions.tolist(),
                         "image_size": [self.height, self.width], "images": images, "max_steps": self.max_steps}
        self.attribute_names, self.class_names = ATTRIBUTE_NAMES, CLASS_NAMES
        self.max_objects = m = 1 + self.num_push + self.num_switch
        spaces = {"state": gym.spaces.Box(-np.inf, np.inf, (m, len(FEATURE_NAMES)), np.float32)}
        if images:
            spaces["image"] = gym.spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

        self.model = build_model(self.num_push, self.num_switch, self.height, self.width)
        self.data = mujoco.MjData(self.model)
        self.ids = scene_ids(self.model, self.num_push, self.num_switch)
        self.camera = SceneCamera(self.model, self.ids.camera, self.ids.geom_object, self.height, self.width)
        self._classes = np.array([0] + [1] * self.num_push + [2] * self.num_switch, np.int64)
        self._looks = np.zeros((m - 1, 2), np.int64)  # (m - 1, 2) colour, shape of each box and switch
        self._physics = np.zeros((m - 1, 2))  # (m - 1, 2) mass, friction
        self._layout = sample_layout(np.random.default_rng(0), self.num_push, self.num_switch)
        self._explorer = Explorer()
        self._image = np.zeros((self.height, self.width, 3), np.uint8)
        self._steps = 0

    # --- Gymnasium API ---

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng, n = self.np_random, self.max_objects - 1
        colours = rng.choice(len(COLOUR_NAMES), n, replace=n > len(COLOUR_NAMES))
        self._looks = np.column_stack([colours, rng.integers(len(SHAPE_NAMES), size=n)])
        self._physics = np.column_stack([rng.choice(self._masses, n), rng.choice(self._frictions, n)])
        self._layout = layout = sample_layout(rng, self.num_push, self.num_switch)
        mujoco.mj_resetData(self.model, self.data)
        bases = from_table_frame(np.column_stack([layout.bases, np.zeros(self.num_switch)]))[:, :2]
        configure_objects(self.model, self.data, self.ids, self._looks[:, 1], self._looks[:, 0], self._physics[:, 0],
                          self._physics[:, 1], bases)
        qpos = self.data.qpos
        qpos[self.ids.effector_qpos] = from_table_frame(layout.effector)
        boxes = from_table_frame(np.column_stack([layout.boxes, np.full(self.num_push, 0.5)]))
        for i, adr in enumerate(self.ids.box_qpos):
            qpos[adr:adr + 4] = (boxes[i, 0], boxes[i, 1], 0.0, layout.yaws[i])  # z slide: 0 = resting height
        qpos[self.ids.hinge_qpos] = layout.start_angles
        self._hold()
        mujoco.mj_forward(self.model, self.data)
        self._explorer.reset()
        self._steps = 0
        contacts = ContactRecorder(self.ids.geom_object, self.max_objects)
        contacts.record(self.data)
        return self._observe(-1, contacts.touched)[:2]

    def step(self, action: Any):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,) (dx, dy, dz, grip), got {action.shape}")
        if not np.isfinite(action).all() or np.abs(action).max() > 1.0 + 1e-6:
            raise ValueError(f"action values must be finite and within [-1, 1], got {action.tolist()}")
        position = self.data.qpos[self.ids.effector_qpos]
        self.data.ctrl[:3] = position + DELTA * action[:3]  # the servos clip to the ctrl range
        self.data.ctrl[3:5] = (action[3] + 1.0) / 4.0 * GAP_MAX  # each finger opens half the gap
        contacts = ContactRecorder(self.ids.geom_object, self.max_objects)
        touched = np.zeros(self.max_objects, int)  # physics steps in contact with the effector, per object
        for _ in range(SUBSTEPS):
            mujoco.mj_step(self.model, self.data)
            contacts.record(self.data)
            touched += self._touching_effector()
        target = int(np.argmax(touched)) if touched.any() else -1
        self._steps += 1
        obs, info, reward = self._observe(target, contacts.touched)
        return obs, reward, bool(info["is_success"]), self._steps >= self.max_steps, info

    # --- ObjectSceneEnv API ---

    def exploration_action(self, rng: np.random.Generator) -> np.ndarray:
        """Push a random box through its centre, flick a random switch, or move to a random point (``Explorer``)."""
        objects = self._objects()
        boxes, switches = objects[1:1 + self.num_push], objects[1 + self.num_push:]
        return self._explorer.action(rng, objects[0, :3], boxes[:, :2], switches[:, :2], switches[:, 7])

    # --- scene state ---

    def _hold(self) -> None:
        """Servo targets at the current effector position and finger opening: no motion without an action."""
        self.data.ctrl[:3] = self.data.qpos[self.ids.effector_qpos]
        self.data.ctrl[3:5] = self.data.qpos[self.ids.finger_qpos]

    def _touching_effector(self) -> np.ndarray:
        """(m,) bool: the objects in contact with the effector now (never the effector itself)."""
        out = np.zeros(self.max_objects, bool)
        if self.data.ncon:
            pairs = self.ids.geom_object[self.data.contact.geom]  # (ncon, 2)
            out[pairs[pairs[:, 0] == 0, 1]] = True
            out[pairs[pairs[:, 1] == 0, 0]] = True
        out[0] = False
        return out

    def _objects(self) -> np.ndarray:
        """(m, 14) float64 attributes ``ATTRIBUTE_NAMES`` of the current state, table frame."""
        qpos, qvel, ids = self.data.qpos, self.data.qvel, self.ids
        out = np.zeros((self.max_objects, len(ATTRIBUTE_NAMES)))
        out[0, :3] = to_table_frame(qpos[ids.effector_qpos])
        out[0, 3:6] = to_table_frame(qvel[ids.effector_qvel])
        out[0, 9] = qpos[ids.finger_qpos].sum() / GAP_MAX
        p = self.num_push
        for i, (adr, dof) in enumerate(zip(ids.box_qpos, ids.box_qvel, strict=True)):
            x, y, z, yaw = qpos[adr:adr + 4]
            out[1 + i, :3] = to_table_frame(np.array([x, y, z])) + (0.0, 0.0, 0.5)
            out[1 + i, 3:6] = to_table_frame(qvel[dof:dof + 3])
            out[1 + i, 6] = np.angle(np.exp(1j * yaw))
        bases = to_table_frame(self.model.body_pos[ids.base_body])
        rows = slice(1 + p, self.max_objects)
        out[rows, :2] = bases[:, :2]
        out[rows, 7], out[rows, 8] = qpos[ids.hinge_qpos], qvel[ids.hinge_qvel]
        out[1:, 10:12], out[1:, 12:14] = self._looks, self._physics
        return out

    def _goals(self) -> np.ndarray:
        goals = np.zeros((self.max_objects, len(GOAL_NAMES)), np.float32)
        goals[1:1 + self.num_push, :2] = self._layout.box_goals
        goals[1 + self.num_push:, 2] = self._layout.goal_angles
        return goals

    def _observe(self, action_target: int, contacts: np.ndarray):
        """(observation, info, reward) of the current state."""
        objects, goals = self._objects(), self._goals()
        p = self.num_push
        errors = goal_errors(objects[1:1 + p, :2], goals[1:1 + p, :2], objects[1 + p:, 7], goals[1 + p:, 2])
        distance = float(errors.mean())
        info = {"objects": objects.astype(np.float32), "classes": self._classes.copy(),
                "action_target": int(action_target), "contacts": contacts.copy(), "goals": goals,
                "is_success": bool((errors <= 1.0).all()), "goal_distance": distance, "errors": errors}
        obs = {"state": observation_rows(objects, self._classes, goals)}
        if self.images:
            self._image, info["masks"] = self.camera.views(self.data)
            obs["image"] = self._image.copy()
        return obs, info, -distance


def observation_rows(objects: np.ndarray, classes: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The observation's ``state`` (m, F) float32, columns ``FEATURE_NAMES``, from attributes (m, 14), classes (m,)
    and goals (m, 3)."""
    col = {name: i for i, name in enumerate(ATTRIBUTE_NAMES)}
    is_object = classes > 0  # the effector has no colour or shape
    colour = np.eye(len(COLOUR_NAMES))[objects[:, col["colour"]].astype(int)] * is_object[:, None]
    shape = np.eye(len(SHAPE_NAMES))[objects[:, col["shape"]].astype(int)] * is_object[:, None]
    yaw = objects[:, col["yaw"]]
    rows = [np.eye(len(CLASS_NAMES))[classes], objects[:, :6], np.column_stack([np.cos(yaw), np.sin(yaw)]),
            objects[:, col["angle"]:col["gap"] + 1], colour, shape, goals]
    return np.concatenate(rows, axis=1).astype(np.float32)


def _positive(name: str, values: Sequence[float]) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0 or not (np.isfinite(array) & (array > 0)).all():
        raise ValueError(f"{name} must be a non-empty sequence of positive values, got {values!r}")
    return array
