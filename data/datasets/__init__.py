"""Trajectory datasets: generation (resumable, parallel), checked reading, summaries, and perception feature files."""

from data.datasets.features import FeatureLayout, FeatureWriter, feature_layout, open_features, read_layout
from data.datasets.generate import GenerationSettings, generate_dataset
from data.datasets.schema import ROW_KEYS, SCHEMA_VERSION
from data.datasets.store import DatasetError, open_checked, read_attrs, write_dataset

__all__ = [
    "DatasetError",
    "FeatureLayout",
    "FeatureWriter",
    "GenerationSettings",
    "ROW_KEYS",
    "SCHEMA_VERSION",
    "TrajectoryDataset",
    "feature_layout",
    "generate_dataset",
    "holdout_episodes",
    "open_checked",
    "open_features",
    "read_attrs",
    "read_layout",
    "write_dataset",
]


def __getattr__(name: str):
    # Imported on first use: it pulls in torch, which generation workers and `daft-data info` do not need.
    if name in ("TrajectoryDataset", "holdout_episodes"):
        from data.datasets import trajectory

        return getattr(trajectory, name)
    raise AttributeError(f"module 'data.datasets' has no attribute {name!r}")
