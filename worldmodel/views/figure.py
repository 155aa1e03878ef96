"""Pictures (OpenCV drawing): class template graphs, learned edges against the truth, side by side; inferred
interaction edges of an episode over time against the true contacts."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs

PANEL = (360, 300)  # width, height of one class panel, pixels
COLOURS = {"hit": (60, 160, 60), "extra": (40, 40, 220), "missed": (170, 170, 170)}  # BGR


def _node_positions(graph: ClassTemplateGraph) -> dict[str, tuple[int, int]]:
    n = len(graph.attribute_names)
    w, h = PANEL
    gap = (h - 110) / max(n - 1, 1)
    positions = {}
    for a, name in enumerate(graph.attribute_names):
        y = int(60 + a * gap)
        positions[f"{name}@t"], positions[f"{name}@t+1"] = (90, y), (w - 90, y)
    positions["action"], positions["reward"], positions["theta"] = (w // 2, 35), (w // 2, h - 25), (w // 2, h - 60)
    return positions


def draw_template(graph: ClassTemplateGraph, truth: ClassTemplateGraph | None = None) -> np.ndarray:
    """One panel (H, W, 3) uint8 BGR: green edges in both graphs, red learned only, grey true only."""
    w, h = PANEL
    image = np.full((h, w, 3), 255, np.uint8)
    positions = _node_positions(graph)
    learned = set(graph.edges())
    true = set(truth.edges()) if truth is not None else learned
    for kind, edges in (("missed", true - learned), ("hit", learned & true), ("extra", learned - true)):
        for source, target in sorted(edges):
            cv2.arrowedLine(image, positions[source], positions[target], COLOURS[kind], 2, cv2.LINE_AA, tipLength=0.04)
    for name, (x, y) in positions.items():
        cv2.circle(image, (x, y), 6, (0, 0, 0), -1, cv2.LINE_AA)
        label = name.replace("@t+1", "'").replace("@t", "")
        dx = -8 - 9 * len(label) if name.endswith("@t") else 10
        cv2.putText(image, label, (x + dx, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(image, graph.class_name, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return image


def framed(image: np.ndarray, title: str, legend: tuple[tuple[str, tuple[int, int, int]], ...], gap: int = 230) -> np.ndarray:
    """``image`` (H, W, 3) with a title band above and a legend band of coloured labels below."""
    top = np.full((30, image.shape[1], 3), 255, np.uint8)
    cv2.putText(top, title, (8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    bottom = np.full((28, image.shape[1], 3), 255, np.uint8)
    for i, (label, colour) in enumerate(legend):
        cv2.putText(bottom, label, (10 + gap * i, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 2, cv2.LINE_AA)
    return np.concatenate([top, image, bottom], axis=0)


def write_png(image: np.ndarray, path: str | Path) -> None:
    if not cv2.imwrite(str(path), image):
        raise ValueError(f"cannot write the figure to {path}")


def save_figure(learned: DAFTGraphs, path: str | Path, truth: DAFTGraphs | None = None,
                title: str = "learned class template graphs: parents at t (left) -> attributes at t+1 (right)") -> None:
    """Write all class panels in one row as a PNG under ``title`` (legend: green = recovered, red = extra, grey =
    missed)."""
    truths = truth.class_templates if truth is not None else (None,) * len(learned.class_templates)
    panels = [draw_template(g, t) for g, t in zip(learned.class_templates, truths)]
    names = {"hit": "recovered", "extra": "extra", "missed": "missed"}
    write_png(framed(np.concatenate(panels, axis=1), title, tuple((names[k], c) for k, c in COLOURS.items()), gap=130), path)


def draw_edges_over_time(
    positions: np.ndarray, inferred: np.ndarray, contacts: np.ndarray, valid: np.ndarray, size: int = 160,
    first_step: int = 0,
) -> np.ndarray:
    """One panel per transition of an episode, in a row (H, W, 3) uint8 BGR: the objects at their positions
    (``positions`` (T, K, 2), one colour per slot) and, per pair, green where an inferred edge (either direction,
    ``inferred`` (T, K, K) bool) matches a true contact, red where it has none, grey for a missed contact."""
    T, K = valid.shape
    present = positions[valid]
    low, high = present.min(0), present.max(0)
    scale = (size - 24) / max(float((high - low).max()), 1e-6)
    pixels = ((positions - low) * scale + 12).astype(int)  # (T, K, 2)
    palette = [tuple(int(c) for c in cv2.applyColorMap(np.uint8([[40 + 215 * k // max(K - 1, 1)]]), cv2.COLORMAP_JET)[0, 0]) for k in range(K)]
    panels = []
    for t in range(T):
        panel = np.full((size, size, 3), 255, np.uint8)
        for k in np.flatnonzero(valid[t]):
            cv2.circle(panel, tuple(pixels[t, k]), 4, palette[k], -1, cv2.LINE_AA)
        for i in range(K):  # over the objects: objects in contact nearly overlap
            for j in range(i + 1, K):
                on, touch = inferred[t, i, j] or inferred[t, j, i], contacts[t, i, j] or contacts[t, j, i]
                kind = "hit" if on and touch else "extra" if on else "missed" if touch else None
                if kind and valid[t, i] and valid[t, j]:
                    cv2.line(panel, tuple(pixels[t, i]), tuple(pixels[t, j]), COLOURS[kind], 3, cv2.LINE_AA)
        cv2.putText(panel, f"t={first_step + t}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.rectangle(panel, (0, 0), (size - 1, size - 1), (200, 200, 200), 1)
        panels.append(panel)
    return np.concatenate(panels, axis=1)


def save_edges_over_time(
    positions: np.ndarray, inferred: np.ndarray, contacts: np.ndarray, valid: np.ndarray, path: str | Path,
    per_row: int = 10, title: str = "inferred interaction edges over an episode against the true contacts",
) -> None:
    """Write ``draw_edges_over_time`` as a PNG, ``per_row`` steps to a row, under ``title``, with a legend."""
    rows = []
    for start in range(0, len(valid), per_row):
        stop = start + per_row
        row = draw_edges_over_time(positions[start:stop], inferred[start:stop], contacts[start:stop], valid[start:stop],
                                   first_step=start)
        rows.append(np.pad(row, ((0, 0), (0, per_row * row.shape[0] - row.shape[1]), (0, 0)), constant_values=255))
    labels = (("hit", "inferred, in contact"), ("extra", "inferred, no contact"), ("missed", "missed contact"))
    write_png(framed(np.concatenate(rows, axis=0), title, tuple((label, COLOURS[kind]) for kind, label in labels)), path)
