"""DAFT world model: class template graphs, factored dynamics and reward, action binding.

Public API: ``DAFTWorldModel`` (load, graphs, rollout), the graph structures (``DAFTGraphs`` and friends), the
training steps (``ClassLearning``, ``ActionBindingLearning``, ``InteractionLearning``) with their data (``SymbolicTrajectoryData``),
the baselines (``GNNWorldModel``, ``MLPWorldModel``, trained by ``BaselineLearning``),
the synthetic ground truth (``SyntheticWorld``) and the recovery metrics.
"""

from worldmodel.api import DAFTWorldModel, SceneInference
from worldmodel.baselines import BaselineLearning, GNNWorldModel, MLPWorldModel
from worldmodel.datamodule import SymbolicTrajectoryData, TrajectoryBatch
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs, DynamicInteractionGraph, InteractionPatternGraph
from worldmodel.interaction_model import InteractionWorldModel
from worldmodel.interactions import DynamicGraphEncoder
from worldmodel.metrics import binding_accuracy, edge_f1, graphs_recovery, open_loop_error, structural_hamming_distance, theta_correlation
from worldmodel.spec import DataSpec
from worldmodel.synthetic import SyntheticWorld
from worldmodel.training import ActionBindingLearning, ClassLearning, WorldModelModule
from worldmodel.training_interactions import InteractionLearning

__all__ = [
    "ActionBindingLearning",
    "BaselineLearning",
    "ClassLearning",
    "ClassTemplateGraph",
    "DAFTGraphs",
    "DAFTWorldModel",
    "DataSpec",
    "DynamicGraphEncoder",
    "DynamicInteractionGraph",
    "GNNWorldModel",
    "InteractionLearning",
    "InteractionPatternGraph",
    "InteractionWorldModel",
    "MLPWorldModel",
    "SceneInference",
    "SymbolicTrajectoryData",
    "SyntheticWorld",
    "TrajectoryBatch",
    "WorldModelModule",
    "binding_accuracy",
    "edge_f1",
    "graphs_recovery",
    "open_loop_error",
    "structural_hamming_distance",
    "theta_correlation",
]
