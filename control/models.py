"""Planning models: what the planner asks about the future, behind one protocol.

``predict(states (K, S), classes (K,), valid (K,), actions (B, H, 4)) -> states (B, H, K, S)``: the state after
each of the ``H`` scene actions of each of the ``B`` candidates, in one call. ``attribute_names`` names the ``S``
columns (they include ``x, y, z``, read by the cost), so the observer knows what to hand over.

- ``WorldModelPlanner``: any ``daft-worldmodel`` checkpoint (DAFT after any step, the GNN and MLP baselines).
- ``SimulatorModel`` (``oracle``): the scene itself. Each candidate is simulated from the saved MuJoCo state
  without rendering, then the state is restored; it sees the true masses, so it is the planner's ceiling.
- ``NoChangeModel``: every state stays as it is (what a planner does with a model that predicts nothing).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np
import torch
from torch import Tensor

from data.envs.stacking import ATTRIBUTE_NAMES, StackingEnv
from data.envs.stacking_gripper import ContactRecorder, bind_block
from data.envs.stacking_scene import from_table_frame, to_table_frame
from worldmodel.api import DAFTWorldModel

POSITION_NAMES = ("x", "y", "z")
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything the next physics step depends on


class PlanningModel(Protocol):
    name: str
    attribute_names: tuple[str, ...]

    def predict(self, states: Tensor, classes: Tensor, valid: Tensor, actions: Tensor) -> Tensor: ...


def position_columns(attribute_names: tuple[str, ...]) -> list[int]:
    """Indices of x, y, z among ``attribute_names``; ValueError naming what is missing."""
    missing = [name for name in POSITION_NAMES if name not in attribute_names]
    if missing:
        raise ValueError(f"the planner reads block positions, but the model's attributes {list(attribute_names)} "
                         f"lack {', '.join(missing)}: train it with x, y and z among --data.attributes")
    return [attribute_names.index(name) for name in POSITION_NAMES]


class WorldModelPlanner:
    """A trained world model in symbolic layout (one number per attribute), on the scene's ``Box(4)`` actions."""

    def __init__(self, model: DAFTWorldModel, name: str) -> None:
        spec = model.spec
        if spec.attribute_dim != 1:
            raise ValueError(f"{name}: a world model of per-slot features (attribute_dim {spec.attribute_dim}) "
                             f"cannot be planned with; train it on the scene's attributes")
        if spec.action_kind != "continuous" or spec.action_size != 4:
            raise ValueError(f"{name}: trained on {spec.action_kind} actions of size {spec.action_size}, not on the "
                             f"stacking scene's (pick_x, pick_y, place_x, place_y)")
        position_columns(spec.attribute_names)
        self.model, self.name, self.attribute_names = model, name, spec.attribute_names

    @classmethod
    def load(cls, path: str | Path) -> WorldModelPlanner:
        if not Path(path).is_file():
            raise ValueError(f"no world-model checkpoint at {path}: give a `daft-worldmodel fit` checkpoint or one of "
                             f"random, scripted, oracle, nochange")
        try:
            model = DAFTWorldModel.load(path)
        except (KeyError, TypeError, EOFError, OSError) as error:
            raise ValueError(f"cannot read world-model checkpoint {path}: {type(error).__name__}: {error}") from None
        return cls(model, str(path))

    @property
    def max_objects(self) -> int | None:
        """The most objects the model takes (the MLP baseline's fixed slots), None when any number."""
        return getattr(self.model.core, "max_objects", None)

    def predict(self, states: Tensor, classes: Tensor, valid: Tensor, actions: Tensor) -> Tensor:
        predicted, _ = self.model.rollout(states, classes, actions.float(), valid)
        return predicted


class NoChangeModel:
    """Predicts that nothing moves."""

    name = "nochange"
    attribute_names = POSITION_NAMES

    def predict(self, states: Tensor, classes: Tensor, valid: Tensor, actions: Tensor) -> Tensor:
        batch, horizon = actions.shape[:2]
        return states.expand(batch, horizon, *states.shape).clone()


class SimulatorModel:
    """The stacking scene's own physics as the model (``oracle``); needs the live scene it plans in."""

    name = "oracle"
    attribute_names = ATTRIBUTE_NAMES

    def __init__(self, env: StackingEnv) -> None:
        self.env = env
        self._state = np.empty(mujoco.mj_stateSize(env.model, _MJ_STATE))

    def predict(self, states: Tensor, classes: Tensor, valid: Tensor, actions: Tensor) -> Tensor:
        model, data = self.env.model, self.env.data
        mujoco.mj_getState(model, data, self._state, _MJ_STATE)
        out = torch.empty((*actions.shape[:2], *states.shape), dtype=states.dtype)
        # float32 as the agent hands actions to the scene: contact outcomes can turn on the last bits
        actions = actions.float().double().numpy()
        try:
            for b, plan in enumerate(actions):
                mujoco.mj_setState(model, data, self._state, _MJ_STATE)
                mujoco.mj_forward(model, data)
                for h, action in enumerate(plan):
                    self._simulate(action)
                    out[b, h] = torch.from_numpy(self._attributes())
        finally:
            mujoco.mj_setState(model, data, self._state, _MJ_STATE)
            mujoco.mj_forward(model, data)
        return out

    def _simulate(self, action: np.ndarray) -> None:
        """``StackingEnv.step`` without rendering or bookkeeping."""
        gripper = self.env.gripper
        pick, place = from_table_frame(np.array([[*action[:2], 0.0], [*action[2:], 0.0]]))[:, :2]
        target = bind_block(pick, gripper.block_pos())
        if target >= 0:
            contacts = ContactRecorder(self.env.ids.geom_block, self.env.num_blocks)
            gripper.pick_and_place(target, place, contacts)
            gripper.settle(contacts)

    def _attributes(self) -> np.ndarray:
        """(m, 12) the scene's attributes, positions only (the cost reads nothing else)."""
        out = np.zeros((self.env.num_blocks, len(ATTRIBUTE_NAMES)))
        out[:, :3] = to_table_frame(self.env.gripper.block_pos())
        return out
