"""Control: model-predictive control with CEM for the stacking scene, PPO in imagination for the sprite tasks, and
the ``daft-control`` benchmarks.

Public API, stacking: the planner (``CEM``, ``CEMConfig``, ``SearchDistribution``), the action parameterisations
(``ObjectPickPlace``, ``BoxPickPlace``), the planning models (``WorldModelPlanner``, ``SimulatorModel``,
``NoChangeModel``), the goal cost and matching (``goal_cost``, ``match_goal``), the agents (``MPCAgent``,
``RandomAgent``, ``ScriptedAgent``) and the benchmark loop (``BenchmarkSettings``, ``Runner``). Sprites: PPO
(``PPOConfig``, ``train_ppo``), the set policy (``SetActorCritic``, ``SetEncoder``), the environments
(``RealSprites``, ``ImaginedSprites``, ``SetObservation``), the task rule (``SpriteTask``) and the learned outcome
head (``OutcomeHead``). Push & Switch: the continuous set policy (``SetGaussianActorCritic``), the environments
(``RealPushSwitch``, ``ImaginedPushSwitch``, ``PushSwitchObservation``) and training (``PushSwitchSettings``,
``train_push_switch``).
"""

from control.actions import BoxPickPlace, ObjectPickPlace
from control.agents import Decision, MPCAgent, RandomAgent, ScriptedAgent
from control.cem import CEM, CEMConfig, PlanResult, SearchDistribution
from control.evaluate import BenchmarkSettings, Runner
from control.goals import goal_cost, goal_distances, match_goal
from control.models import NoChangeModel, PlanningModel, SimulatorModel, WorldModelPlanner
from control.observers import Observation, SymbolicObserver
from control.ppo import PPOConfig, train_ppo
from control.push_switch import PushSwitchSettings
from control.push_switch import train as train_push_switch
from control.push_switch_envs import ImaginedPushSwitch, PushSwitchObservation, RealPushSwitch
from control.set_policy import SetActorCritic, SetEncoder, SetGaussianActorCritic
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
    "ImaginedPushSwitch",
    "ImaginedSprites",
    "Observation",
    "OutcomeHead",
    "PPOConfig",
    "PlanResult",
    "PlanningModel",
    "PushSwitchObservation",
    "PushSwitchSettings",
    "RandomAgent",
    "RealPushSwitch",
    "RealSprites",
    "Runner",
    "ScriptedAgent",
    "SearchDistribution",
    "SetActorCritic",
    "SetEncoder",
    "SetGaussianActorCritic",
    "SetObservation",
    "SimulatorModel",
    "SpriteTask",
    "SymbolicObserver",
    "WorldModelPlanner",
    "goal_cost",
    "goal_distances",
    "match_goal",
    "train_ppo",
    "train_push_switch",
]
