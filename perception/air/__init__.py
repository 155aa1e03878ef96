"""Attend-Infer-Repeat: the model, and its count and position metrics."""

from perception.air.metrics import count_accuracy, position_errors, true_counts
from perception.air.model import AIR

__all__ = ["AIR", "count_accuracy", "position_errors", "true_counts"]
