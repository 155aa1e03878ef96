"""Control: model-predictive control with CEM for the stacking scene, and the ``daft-control`` benchmark.

Public API: the planner (``CEM``, ``CEMConfig``, ``SearchDistribution``), the action parameterisations
(``ObjectPickPlace``, ``BoxPickPlace``), the planning models (``WorldModelPlanner``, ``SimulatorModel``,
``NoChangeModel``), the goal cost and matching (``goal_cost``, ``match_goal``), the agents (``MPCAgent``,
``RandomAgent``, ``ScriptedAgent``) and the benchmark loop (``BenchmarkSettings``, ``Runner``).
"""

from control.actions import BoxPickPlace, ObjectPickPlace
from control.agents import Decision, MPCAgent, RandomAgent, ScriptedAgent
from control.cem import CEM, CEMConfig, PlanResult, SearchDistribution
from control.evaluate import BenchmarkSettings, Runner
from control.goals import goal_cost, goal_distances, match_goal
from control.models import NoChangeModel, PlanningModel, SimulatorModel, WorldModelPlanner
from control.observers import Observation, SymbolicObserver

__all__ = [
    "CEM",
    "BenchmarkSettings",
    "BoxPickPlace",
    "CEMConfig",
    "Decision",
    "MPCAgent",
    "NoChangeModel",
    "ObjectPickPlace",
    "Observation",
    "PlanResult",
    "PlanningModel",
    "RandomAgent",
    "Runner",
    "ScriptedAgent",
    "SearchDistribution",
    "SimulatorModel",
    "SymbolicObserver",
    "WorldModelPlanner",
    "goal_cost",
    "goal_distances",
    "match_goal",
]
