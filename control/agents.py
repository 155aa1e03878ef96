"""Agents for the stacking benchmark: model-predictive control with CEM, and the two reference policies.

``MPCAgent`` replans at every real step: CEM searches ``H``-step action sequences under its planning model,
scored by ``goals.plan_cost`` on the predicted states after each of the ``H`` actions (the last state first), and
the first action of the best sequence is executed; the next step starts from this plan shifted by one (warm
start).

``RandomAgent`` (uniform actions, the floor) and ``ScriptedAgent`` (the goal-aware planner of
``data.envs.stacking_goals`` on the true state, the ceiling with full knowledge) read the simulator directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from control.actions import ObjectPickPlace
from control.cem import CEM, CEMConfig, SearchDistribution
from control.goals import SUCCESS_TOLERANCE, goal_distances, plan_cost
from control.models import PlanningModel, position_columns
from control.observers import Observation
from data.envs.stacking_goals import scripted_action


@dataclass(frozen=True)
class Decision:
    """The action an agent takes and, for a planner, what it expected of it."""

    action: np.ndarray  # (4,) float32 scene action
    picked: int = -1  # the object (slot) the plan picks, -1 when not known
    predicted_positions: np.ndarray | None = None  # (K, 3) every object's predicted position after this step
    predicted_distance: float | None = None  # predicted mean goal distance after this step (block widths)
    planned_cost: float | None = None  # the best candidate's cost over the whole horizon
    elite_places: np.ndarray | None = None  # (E, 2) the last iteration's elite place points of the first step
    iteration_costs: np.ndarray | None = None  # (I, 2) best and mean elite cost per CEM iteration


class MPCAgent:
    """Replanning CEM agent over a planning model."""

    def __init__(self, model: PlanningModel, space=None, config: CEMConfig | None = None, horizon: int = 2) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.model, self.space, self.horizon = model, space or ObjectPickPlace(), horizon
        self.cem = CEM(config)
        self.columns = position_columns(model.attribute_names)
        self._generator = torch.Generator()
        self._previous: SearchDistribution | None = None
        self._best = torch.empty(0)

    def reset(self, seed: int) -> None:
        self._generator.manual_seed(seed)
        self._previous = None

    def act(self, ob: Observation) -> Decision:
        if not ob.valid.any():  # perception found no object: nothing to plan over, so explore
            action = torch.rand(4, generator=self._generator, dtype=torch.float64) * 2 - 1
            return Decision(action.numpy().astype(np.float32))
        states = torch.from_numpy(ob.states)
        classes, valid = torch.from_numpy(ob.classes), torch.from_numpy(ob.valid)
        positions = torch.from_numpy(ob.positions)
        goal, scored = torch.from_numpy(ob.goal), torch.from_numpy(ob.valid & ob.has_goal)
        start = self.space.initial(self.horizon, valid, goal, scored, positions)
        carried = None
        if self._previous is not None:
            start = self._previous.shifted(start)
            # the last plan's remaining steps, completed by a draw for the new last step
            carried = torch.cat([self._best[None, 1:], start.sample(1, self._generator)[:, -1:]], dim=1)

        def predict(candidates: torch.Tensor) -> torch.Tensor:  # (B, H, P) -> (B, H, K, 3)
            actions = self.space.to_env(candidates, positions).clamp(-1.0, 1.0)
            return self.model.predict(states, classes, valid, actions)[..., self.columns].double()

        result = self.cem.plan(lambda c: plan_cost(predict(c), goal, scored), start, self._generator,
                               carried)
        self._previous, self._best = result.distribution, result.best
        best = result.best[None]  # (1, H, P)
        first = predict(best)[0, 0]  # (K, 3) after the first action
        picked = int(self.space.picked(result.best, len(positions))[0])
        action = self.space.to_env(best, positions)[0, 0].clamp(-1.0, 1.0)
        distance = goal_distances(first, goal)[scored].mean() if scored.any() else torch.tensor(float("nan"))
        places = result.elites[:, 0, -2:]  # (E, 2): the place point ends every parameterisation
        return Decision(action.numpy().astype(np.float32), picked, first.numpy(), float(distance), result.best_cost,
                        places.numpy(), result.iteration_costs.numpy())

    def landing(self, decision: Decision, ob: Observation, moved: int) -> np.ndarray | None:
        """Where the plan expected the block that moved (``moved``, a block index) to land, (3,): that block's own
        prediction when the objects are the blocks, else the picked slot's."""
        if decision.predicted_positions is None or moved < 0:
            return None
        index = moved if ob.slots_are_blocks else decision.picked
        return None if index < 0 else decision.predicted_positions[index]


class RandomAgent:
    """Uniform random actions (the floor)."""

    def __init__(self) -> None:
        self._rng = np.random.default_rng()

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, ob: Observation) -> Decision:
        return Decision(self._rng.uniform(-1.0, 1.0, 4).astype(np.float32))


class ScriptedAgent:
    """``stacking_goals.scripted_action`` on the observed positions and goals."""

    def reset(self, seed: int) -> None:
        """Deterministic: nothing to seed."""

    def act(self, ob: Observation) -> Decision:
        action = scripted_action(ob.positions, ob.goal, SUCCESS_TOLERANCE)
        if action is None:  # every block in place: a pick of nothing changes nothing
            action = np.array([1.0, 1.0, 1.0, 1.0])
        return Decision(np.asarray(action, dtype=np.float32))
