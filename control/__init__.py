"""Control: model-predictive control with CEM for the stacking scene, PPO in imagination for the sprite tasks, and
the ``daft-control`` benchmarks.

Public API, stacking: the planner (``CEM``, ``CEMConfig``, ``SearchDistribution``), the action parameterisations
(``ObjectPickPlace``, ``BoxPickPlace``), the planning models (``WorldModelPlanner``, ``SimulatorModel``,
``NoChangeModel``), the goal cost and matching (``goal_cost``, ``match_goal``), the agents (``MPCAgent``,
``RandomAgent``, ``ScriptedAgent``) and the benchmark loop (``BenchmarkSettings``, ``Runner``). Sprites: PPO
(``PPOConfig``, ``train_ppo``), the set policy (``SetActorCritic``, ``SetEncoder``), the environments
(``RealSprites``, ``ImaginedSprites``, ``SetObservation``), the task rule (``SpriteTask``) and the learned outcome
head (``OutcomeHead``).
"""

from control.actions import BoxPickPlace, ObjectPickPlace
from control.agents import Decision, MPCAgent, RandomAgent, ScriptedAgent
from control.cem import CEM, CEMConfig, PlanResult, SearchDistribution
from control.evaluate import BenchmarkSettings, Runner
from control.goals import goal_cost, goal_distances, match_goal
from control.models import NoChangeModel, PlanningModel, SimulatorModel, WorldModelPlanner
from control.observers import Observation, SymbolicObserver
from control.ppo import PPOConfig, train_ppo
from control.set_policy import SetActorCritic, SetEncoder
from control.sprite_envs import ImaginedSprites, RealSprites, SetObservation
from control.sprite_rewards import OutcomeHead
from control.sprite_tasks import SpriteTask

__all__ = [
    "CEM",
    "BenchmarkSettings",
    "BoxPickPlace",
    "CEMConfig",
    "Decision",
    "MPCAgent",
    "NoChangeModel",
    "ObjectPickPlace",
    "ImaginedSprites",
    "Observation",
    "OutcomeHead",
    "PPOConfig",
    "PlanResult",
    "PlanningModel",
    "RandomAgent",
    "RealSprites",
    "Runner",
    "ScriptedAgent",
    "SearchDistribution",
    "SetActorCritic",
    "SetEncoder",
    "SetObservation",
    "SimulatorModel",
    "SpriteTask",
    "SymbolicObserver",
    "WorldModelPlanner",
    "goal_cost",
    "goal_distances",
    "match_goal",
    "train_ppo",
]
