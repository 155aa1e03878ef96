"""A human-readable summary of a trajectory file (``daft-data info``)."""

from __future__ import annotations

import json
import os

import numpy as np

from data.datasets.schema import EPISODE_ENDS
from data.datasets.store import open_checked


def summarise(path: str | os.PathLike) -> str:
    """Episodes, steps, shapes, scene, options and seed of the file at ``path``, as printable text."""
    with open_checked(path) as f:
        ends = f[EPISODE_ENDS][()]
        lengths = np.diff(np.concatenate([[0], ends])) - 1  # steps per episode (rows minus the final frame)
        attrs = dict(f.attrs)
        terminated = int(f["terminated"][()].sum())
        rewards = f["rewards"][()][_step_rows(ends)]
        shapes = {k: (f[k].dtype, f[k].shape) for k in f}
    choices = json.loads(attrs.get("generator", "{}")).get("settings", {}).get("option_choices")
    lines = [
        f"file        {path}",
        f"scene       {attrs['env_id']}  options {attrs['env_options']}",
        *([f"per episode {choices}"] if choices else []),
        f"seed        {attrs['seed']}   schema v{attrs['schema_version']}   daft-rl {attrs['package_version']}",
        f"episodes    {len(ends)}   steps {int(lengths.sum())} (per episode min {lengths.min()}, mean {lengths.mean():.1f}, max {lengths.max()})",
        f"endings     {terminated} terminated, {len(ends) - terminated} truncated or cut at --steps",
        f"rewards     mean {rewards.mean():.4g}, min {rewards.min():.4g}, max {rewards.max():.4g}; {int((rewards > 0).sum())} positive",
        f"attributes  {', '.join(json.loads(attrs['attribute_names']))}",
        f"classes     {', '.join(json.loads(attrs['class_names']))}",
        "datasets",
    ]
    lines += [f"  {k:<15} {str(dtype):<8} {list(shape)}" for k, (dtype, shape) in shapes.items()]
    return "\n".join(lines)


def _step_rows(ends: np.ndarray) -> np.ndarray:
    """Mask of the rows that hold a step (all but each episode's final frame)."""
    rows = np.ones(ends[-1], bool)
    rows[ends - 1] = False
    return rows
