"""Rerun recordings of trajectory files (``daft-data show``): frames, masks, attributes and contact graphs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from data.datasets.schema import EPISODE_ENDS
from data.datasets.store import DatasetError, open_checked

#: Distinct segmentation colours (background black), so masks read clearly over the frames.
SEGMENTATION_PALETTE = np.array([(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212)], np.uint8)


def _episode_rows(ends: np.ndarray, episodes: slice) -> list[tuple[int, int, int]]:
    starts = np.concatenate([[0], ends[:-1]])
    chosen = range(len(ends))[episodes]
    if len(chosen) == 0:
        raise DatasetError(f"episodes {episodes.start}:{episodes.stop} select nothing; the file has {len(ends)} episodes")
    return [(e, int(starts[e]), int(ends[e])) for e in chosen]


def _blueprint(bases: list[str], has_goal: bool) -> rrb.Blueprint:
    tabs = []
    for base in bases:
        images = [rrb.Spatial2DView(origin=f"{base}/scene", name="frame + masks")]
        if has_goal:
            images.append(rrb.Spatial2DView(origin=f"{base}/goal", name="goal"))
        plots = rrb.Vertical(rrb.TimeSeriesView(origin=f"{base}/objects", name="attributes"), rrb.TimeSeriesView(origin=f"{base}/step", name="action, reward, target"))
        tabs.append(rrb.Horizontal(rrb.Vertical(*images), rrb.GraphView(origin=f"{base}/contacts", name="contacts"), plots, name=base))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def log_dataset(path: str | os.PathLike, episodes: slice, out: str | os.PathLike) -> Path:
    """Write the episodes ``episodes`` of the file at ``path`` to the Rerun recording ``out`` on a ``step`` timeline."""
    out = Path(out)
    with open_checked(path) as f:
        rows = _episode_rows(f[EPISODE_ENDS][()], episodes)
        attribute_names = json.loads(f.attrs["attribute_names"])
        class_names = json.loads(f.attrs["class_names"])
        colour_names = json.loads(f.attrs.get("colour_names", "[]"))
        has_goal = "goal_images" in f
        rec = rr.RecordingStream("daft-rl")
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.save(out, default_blueprint=_blueprint([f"episode_{e}" for e, _, _ in rows], has_goal))
        for e, start, stop in rows:
            episode = {k: f[k][start:stop] for k in f if k != EPISODE_ENDS}
            labels = _object_labels(episode, attribute_names, class_names, colour_names)
            _log_episode(rec, f"episode_{e}", episode, attribute_names, labels)
        rec.flush()
    return out


def _object_labels(ep: dict[str, np.ndarray], attribute_names: list[str], class_names: list[str], colour_names: list[str]) -> dict[int, str]:
    """``{k: "k: green square"}`` for the objects present in the episode (colour where the scene names it)."""
    present = np.flatnonzero(ep["valid"].any(axis=0))
    first = ep["valid"].argmax(axis=0)  # the first frame each object appears in
    labels = {}
    for k in present:
        words = [class_names[ep["classes"][first[k], k]]]
        if colour_names and "colour" in attribute_names:
            words.insert(0, colour_names[int(ep["objects"][first[k], k, attribute_names.index("colour")])])
        labels[int(k)] = f"{k}: {' '.join(words)}"
    return labels


def _log_episode(rec: rr.RecordingStream, base: str, ep: dict[str, np.ndarray], attribute_names: list[str], labels: dict[int, str]) -> None:
    n = len(ep["images"])
    rec.log(f"{base}/scene", rr.AnnotationContext([(0, "background", (0, 0, 0))] + [(k + 1, label, tuple(int(v) for v in SEGMENTATION_PALETTE[k % len(SEGMENTATION_PALETTE)])) for k, label in labels.items()]), static=True)
    has_xy = {"x", "y"} <= set(attribute_names)
    ix, iy = (attribute_names.index("x"), attribute_names.index("y")) if has_xy else (0, 0)
    for t in range(n):
        rec.set_time("step", sequence=t)
        rec.log(f"{base}/scene/frame", rr.Image(ep["images"][t]))
        if "masks" in ep:
            rec.log(f"{base}/scene/masks", rr.SegmentationImage(ep["masks"][t], opacity=0.5, draw_order=1.0))
        if "goal_images" in ep:
            rec.log(f"{base}/goal", rr.Image(ep["goal_images"][t]))
        present = np.flatnonzero(ep["valid"][t])
        # Graph positions from the objects' own x, y (y up in the scenes, down on screen), so frames line up.
        positions = np.stack([ep["objects"][t, present, ix], -ep["objects"][t, present, iy]], axis=-1) * 100 if has_xy else None
        rec.log(f"{base}/contacts", rr.GraphNodes([str(k) for k in present], labels=[labels[k] for k in present], positions=positions))
        i, j = np.nonzero(np.triu(ep["contacts"][t], 1))
        rec.log(f"{base}/contacts", rr.GraphEdges([(str(a), str(b)) for a, b in zip(i, j)], graph_type="undirected"))
    steps = rr.TimeColumn("step", sequence=np.arange(n))
    for k in labels:
        for a, name in enumerate(attribute_names):
            rec.send_columns(f"{base}/objects/{k}/{name}", indexes=[steps], columns=rr.Scalars.columns(scalars=ep["objects"][:, k, a]))
    last_step = rr.TimeColumn("step", sequence=np.arange(n - 1))  # the final frame has no step
    actions = ep["actions"].reshape(n, -1)[:-1].astype(np.float64)
    for d in range(actions.shape[1]):
        rec.send_columns(f"{base}/step/action/{d}", indexes=[last_step], columns=rr.Scalars.columns(scalars=actions[:, d]))
    rec.send_columns(f"{base}/step/reward", indexes=[last_step], columns=rr.Scalars.columns(scalars=ep["rewards"][:-1].astype(np.float64)))
    rec.send_columns(f"{base}/step/action_target", indexes=[last_step], columns=rr.Scalars.columns(scalars=ep["action_targets"][:-1].astype(np.float64)))
