"""Lightning training of the world models: the step modules, the trajectory data and the step 1 -> 2.1 -> 2.2
pipeline."""

from worldmodel.training.datamodule import SymbolicTrajectoryData, TrajectoryBatch
from worldmodel.training.interactions import InteractionLearning
from worldmodel.training.modules import ActionBindingLearning, BaselineLearning, ClassLearning, WorldModelModule

__all__ = [
    "ActionBindingLearning",
    "BaselineLearning",
    "ClassLearning",
    "InteractionLearning",
    "SymbolicTrajectoryData",
    "TrajectoryBatch",
    "WorldModelModule",
]
