"""DAFT world model: class template graphs, factored dynamics and reward, action binding, interactions and
latent parameters.

Public API: ``DAFTWorldModel`` (load a checkpoint, graphs, rollout, infer) with ``SceneInference``, the graph
structures (``DAFTGraphs`` and its parts), ``DataSpec`` and the synthetic ground truth ``SyntheticWorld``. Training
lives in ``worldmodel.training`` (Lightning), the networks in ``worldmodel.nn``, the views in ``worldmodel.views``.
"""

from worldmodel.api import DAFTWorldModel, SceneInference
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs, DynamicInteractionGraph, InteractionPatternGraph
from worldmodel.spec import DataSpec
from worldmodel.synthetic import SyntheticWorld

__all__ = [
    "ClassTemplateGraph",
    "DAFTGraphs",
    "DAFTWorldModel",
    "DataSpec",
    "DynamicInteractionGraph",
    "InteractionPatternGraph",
    "SceneInference",
    "SyntheticWorld",
]
