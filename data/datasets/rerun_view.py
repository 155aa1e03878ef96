"""Rerun recordings of trajectory files (``daft-data show``): frames, masks, contact graphs and attribute plots.

Each episode is a tab. The frame view overlays the segmentation and the contact graph: a numbered node at each object
(the centre of its mask, or its ``x``, ``y`` scaled to a frame where the file has no masks), an edge for each
pair in contact during the step into the frame, and a ring on the object that step moved. Every attribute that changes
gets its own plot, one line per object in the object's mask colour; the attributes that stay constant through
the episode (colour, mass, ...) are listed in a table instead.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from data.datasets.schema import EPISODE_ENDS
from data.output import close_stream, file_stream
from data.datasets.store import DatasetError, open_checked
from data.ranges import chosen_episodes

#: Distinct segmentation colours (background black), so masks read clearly over the frames.
SEGMENTATION_PALETTE = np.array([(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212)], np.uint8)
#: Frame size (pixels) that ``x``, ``y`` are scaled to in a file without masks.
SYMBOLIC_FRAME = 64


def _episode_rows(ends: np.ndarray, episodes: slice) -> list[tuple[int, int, int]]:
    starts = np.concatenate([[0], ends[:-1]])
    try:
        chosen = chosen_episodes(episodes, len(ends))
    except ValueError as error:
        raise DatasetError(str(error)) from None
    return [(e, int(starts[e]), int(ends[e])) for e in chosen]


def _colour(k: int) -> tuple[int, int, int]:
    return tuple(int(v) for v in SEGMENTATION_PALETTE[k % len(SEGMENTATION_PALETTE)])


def varying_attributes(ep: dict[str, np.ndarray], attribute_names: list[str]) -> list[str]:
    """The attributes that change during the episode for at least one present object."""
    objects, valid = ep["objects"], ep["valid"]  # (T, K, A), (T, K)
    spread = [np.ptp(objects[:, k][valid[:, k]], axis=0) for k in range(valid.shape[1]) if valid[:, k].any()]
    changes = np.max(spread, axis=0) > 1e-6 if spread else np.zeros(len(attribute_names), bool)
    return [name for name, moves in zip(attribute_names, changes) if moves]


def _blueprint(episodes: list[tuple[str, list[str]]], has_goal: bool) -> rrb.Blueprint:
    tabs = []
    for base, plotted in episodes:
        scene = [rrb.Spatial2DView(origin=f"{base}/scene", name="frame, masks and contacts")]
        if has_goal:
            scene.append(rrb.Spatial2DView(origin=f"{base}/goal", name="goal"))
        # One legend (the lines take the mask colours, and the frame numbers its objects): small plots stay clear.
        plots = [rrb.TimeSeriesView(origin=f"{base}/attributes/{name}", name=name, plot_legend=rrb.PlotLegend(visible=i == 0))
                 for i, name in enumerate(plotted)]
        side = rrb.Vertical(rrb.TextDocumentView(origin=f"{base}/objects", name="objects"),
                            rrb.TimeSeriesView(origin=f"{base}/step/action", name="action"),
                            rrb.TimeSeriesView(origin=f"{base}/step/reward", name="reward"), row_shares=[2, 2, 1])
        columns = [rrb.Vertical(*scene), *([rrb.Grid(*plots, grid_columns=2 if len(plots) <= 6 else 3)] if plots else []), side]
        tabs.append(rrb.Horizontal(*columns, column_shares=[3, 4, 2][-len(columns):] if plots else [3, 2], name=base))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def log_dataset(path: str | os.PathLike, episodes: slice, out: str | os.PathLike) -> None:
    """Write the episodes ``episodes`` of the file at ``path`` to the Rerun recording ``out`` on a ``step`` timeline
    (the caller chooses ``out``: through :func:`data.output.writing` in the command)."""
    with open_checked(path) as f:
        rows = _episode_rows(f[EPISODE_ENDS][()], episodes)
        attribute_names = json.loads(f.attrs["attribute_names"])
        class_names = json.loads(f.attrs["class_names"])
        colour_names = json.loads(f.attrs.get("colour_names", "[]"))
        class_attributes = json.loads(f.attrs.get("class_attributes", "{}"))
        loaded = [(f"episode_{e}", {k: f[k][start:stop] for k in f if k != EPISODE_ENDS}) for e, start, stop in rows]
        has_goal = "goal_images" in f
    rec = file_stream("daft-rl", out, default_blueprint=_blueprint(
        [(base, varying_attributes(ep, attribute_names)) for base, ep in loaded], has_goal))
    for base, ep in loaded:
        labels = _object_labels(ep, attribute_names, class_names, colour_names, class_attributes)
        _log_episode(rec, base, ep, attribute_names, labels)
    close_stream(rec)


def _object_labels(ep: dict[str, np.ndarray], attribute_names: list[str], class_names: list[str], colour_names: list[str],
                   class_attributes: dict[str, list[str]]) -> dict[int, str]:
    """``{k: "k: green square"}`` for the objects present in the episode (colour where the scene names it and the
    object's class has one)."""
    present = np.flatnonzero(ep["valid"].any(axis=0))
    first = ep["valid"].argmax(axis=0)  # the first frame each object appears in
    labels = {}
    for k in present:
        name = class_names[ep["classes"][first[k], k]]
        words = [name]
        if colour_names and "colour" in class_attributes.get(name, attribute_names):
            words.insert(0, colour_names[int(ep["objects"][first[k], k, attribute_names.index("colour")])])
        labels[int(k)] = f"{k}: {' '.join(words)}"
    return labels


def node_positions(ep: dict[str, np.ndarray], attribute_names: list[str]) -> np.ndarray:
    """(T, K, 2) each object's place in the frame in pixels (column, row); NaN where it cannot be placed.

    The centre of the object's mask; an object hidden in a frame keeps its last place. Without masks, its
    ``x``, ``y`` scaled into a ``SYMBOLIC_FRAME`` square (y up, as the scenes have it).
    """
    T, K = ep["valid"].shape
    places = np.full((T, K, 2), np.nan)
    if "masks" in ep:
        masks = ep["masks"]  # (T, H, W), k + 1 is object k
        rows, cols = np.indices(masks.shape[1:])
        for t in range(T):
            counts = np.bincount(masks[t].ravel(), minlength=K + 1)[1 : K + 1]
            seen = counts > 0
            for axis, grid in enumerate((cols, rows)):
                sums = np.bincount(masks[t].ravel(), weights=grid.ravel() + 0.5, minlength=K + 1)[1 : K + 1]
                places[t, seen, axis] = sums[seen] / counts[seen]
            if t:
                places[t, ~seen] = places[t - 1, ~seen]
    elif {"x", "y"} <= set(attribute_names):
        xy = ep["objects"][..., [attribute_names.index("x"), attribute_names.index("y")]].astype(np.float64)
        lo, hi = xy[ep["valid"]].min(0), xy[ep["valid"]].max(0)
        scaled = (xy - lo) / np.maximum(hi - lo, 1e-9).max() * (SYMBOLIC_FRAME - 8) + 4
        places = np.stack([scaled[..., 0], SYMBOLIC_FRAME - scaled[..., 1]], -1)
    places[~ep["valid"]] = np.nan
    return places


def _log_frame_graph(rec: rr.RecordingStream, base: str, ep: dict[str, np.ndarray], t: int, places: np.ndarray) -> None:
    """The contact graph over frame ``t``: numbered nodes, and for the step into it (row ``t - 1``) its contacts and
    a ring on the object it moved, so that edges join objects that touch in the frame shown."""
    shown = [k for k in np.flatnonzero(ep["valid"][t]) if np.isfinite(places[t, k]).all()]
    rec.log(f"{base}/scene/objects", rr.Points2D(places[t, shown], labels=[str(k) for k in shown], colors=[_colour(k) for k in shown],
                                                 radii=1.2, show_labels=True, draw_order=3.0))
    i, j = np.nonzero(np.triu(ep["contacts"][t - 1], 1)) if t else ((), ())
    edges = [places[t, [a, b]] for a, b in zip(i, j) if a in shown and b in shown]
    rec.log(f"{base}/scene/contacts", rr.LineStrips2D(edges, colors=(255, 255, 255), radii=0.4, draw_order=2.0))
    target = int(ep["action_targets"][t - 1]) if t else -1
    ring = [places[t, target]] if target in shown else np.zeros((0, 2))
    rec.log(f"{base}/scene/moved", rr.Points2D(ring, radii=3.0, colors=(255, 255, 255, 90), draw_order=2.5))


def _objects_table(ep: dict[str, np.ndarray], attribute_names: list[str], labels: dict[int, str], constant: list[str]) -> str:
    first = ep["valid"].argmax(axis=0)
    header = "| object | " + " | ".join(constant) + " |\n|---|" + "---|" * len(constant)
    rows = ["| " + " | ".join([labels[k], *(f"{ep['objects'][first[k], k, attribute_names.index(n)]:.3g}" for n in constant)]) + " |" for k in labels]
    return "Constant through the episode:\n\n" + "\n".join([header, *rows]) if constant else "No attribute stays constant."


def _log_episode(rec: rr.RecordingStream, base: str, ep: dict[str, np.ndarray], attribute_names: list[str], labels: dict[int, str]) -> None:
    n = len(ep["valid"])
    rec.log(f"{base}/scene", rr.AnnotationContext([(0, "background", (0, 0, 0))] + [(k + 1, label, _colour(k)) for k, label in labels.items()]), static=True)
    plotted = varying_attributes(ep, attribute_names)
    constant = [name for name in attribute_names if name not in plotted]
    rec.log(f"{base}/objects", rr.TextDocument(_objects_table(ep, attribute_names, labels, constant), media_type=rr.MediaType.MARKDOWN), static=True)
    places = node_positions(ep, attribute_names)
    for t in range(n):
        rec.set_time("step", sequence=t)
        if "images" in ep:
            rec.log(f"{base}/scene/frame", rr.Image(ep["images"][t]))
        if "masks" in ep:
            rec.log(f"{base}/scene/masks", rr.SegmentationImage(ep["masks"][t], opacity=0.35, draw_order=1.0))
        if "goal_images" in ep:
            rec.log(f"{base}/goal", rr.Image(ep["goal_images"][t]))
        _log_frame_graph(rec, base, ep, t, places)
    steps = rr.TimeColumn("step", sequence=np.arange(n))
    for name in plotted:
        a = attribute_names.index(name)
        for k, label in labels.items():
            entity = f"{base}/attributes/{name}/{k}"
            rec.log(entity, rr.SeriesLines(colors=_colour(k), names=label), static=True)
            values = np.where(ep["valid"][:, k], ep["objects"][:, k, a], np.nan).astype(np.float64)  # gaps where absent
            rec.send_columns(entity, indexes=[steps], columns=rr.Scalars.columns(scalars=values))
    last_step = rr.TimeColumn("step", sequence=np.arange(n - 1))  # the final frame has no step
    actions = ep["actions"].reshape(n, -1)[:-1].astype(np.float64)
    for d in range(actions.shape[1]):
        rec.log(f"{base}/step/action/{d}", rr.SeriesLines(names="action" if actions.shape[1] == 1 else f"action[{d}]"), static=True)
        rec.send_columns(f"{base}/step/action/{d}", indexes=[last_step], columns=rr.Scalars.columns(scalars=actions[:, d]))
    rec.send_columns(f"{base}/step/reward", indexes=[last_step], columns=rr.Scalars.columns(scalars=ep["rewards"][:-1].astype(np.float64)))
