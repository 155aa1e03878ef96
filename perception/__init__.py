"""Object-centric perception: Slot Attention and AIR, the slot classifier, metrics and the ``daft-perception`` CLI."""

from perception.air import AIR
from perception.checkpoint import load_model
from perception.classifier import ObjectClassifier
from perception.datamodule import TrajectoryFramesDataModule
from perception.metrics import fg_ari, match_slots, object_accuracy, slot_labels, tracking_consistency
from perception.object_centric import ObjectCentricModule
from perception.outputs import ObjectsOutput
from perception.rerun_views import RerunCallback
from perception.slot_attention import SlotAttention, SlotAttentionAutoEncoder, SlotAttentionOutput

__all__ = [
    "AIR",
    "ObjectCentricModule",
    "ObjectClassifier",
    "ObjectsOutput",
    "RerunCallback",
    "SlotAttention",
    "SlotAttentionAutoEncoder",
    "SlotAttentionOutput",
    "TrajectoryFramesDataModule",
    "fg_ari",
    "load_model",
    "match_slots",
    "object_accuracy",
    "slot_labels",
    "tracking_consistency",
]
