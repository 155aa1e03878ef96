"""Rerun recording of benchmark episodes (``daft-control stacking --rerun PATH``), on a ``step`` timeline.

Per episode: the camera frame with the object masks over it and the goal image; a top view of the table (block
widths) with the blocks in the colours the agent sees (labelled with their height), their goals (squares), the
chosen pick and place (an arrow), the last CEM iteration's elite place points (grey), and where the model expected
the moved block to land (magenta) against where it landed (green); the planner's best cost per CEM iteration; and
the predicted against the real goal distance after each step.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from control.agents import Decision
from control.evaluate import model_key
from control.observers import Observation
from data.datasets.rerun_view import SEGMENTATION_PALETTE
from data.output import close_stream, file_stream

_SCALE = 4.0  # table units -> block widths in the top view, so one grid cell is one block
_FLIP = np.array([_SCALE, -_SCALE])  # the 2D view's y axis points down; the table's y points away from the camera


class EpisodeRecorder:
    """Writes every logged step to one ``.rrd`` file (the command's temporary name of it); ``close`` finishes it."""

    def __init__(self, path: str | os.PathLike, entries: list[tuple[str, int, int, int]]) -> None:
        self.rec = file_stream("daft-rl-control", path, default_blueprint=_blueprint([self.base(*e) for e in entries]))
        self._started: set[str] = set()

    @staticmethod
    def base(model: str, seed: int, blocks: int, index: int) -> str:
        return f"{model_key(model)}/seed{seed}/blocks{blocks}/episode{index}"

    def log_step(self, model: str, seed: int, blocks: int, index: int, step: int, obs: dict[str, Any], ob: Observation,
                 decision: Decision, info: dict[str, Any], landing: np.ndarray | None = None) -> None:
        """Log the state the agent saw before ``step`` and the decision it took, then the outcome at ``step``."""
        base, rec = self.base(model, seed, blocks, index), self.rec
        colours = _colours(ob)
        if base not in self._started:
            self._started.add(base)
            rec.log(f"{base}/goal", rr.Image(obs["goal_image"]), static=True)
            # masks: the background transparent, each object in the colour the agent sees it in
            rec.log(f"{base}/frame", rr.AnnotationContext(
                [(0, "background", (0, 0, 0, 0))]
                + [(k + 1, f"object {k}", tuple(int(c) for c in colours[k])) for k in range(len(colours))]),
                static=True)
            goals = np.flatnonzero(ob.has_goal)
            rec.log(f"{base}/top/goal", rr.Boxes2D(centers=self._top(ob.goal[goals]), sizes=[[1.0, 1.0]],
                                                   colors=colours[goals], labels=[f"goal {k}" for k in goals]),
                    static=True)
        rec.set_time("step", sequence=step - 1)
        self._log_view(base, ob)
        a = decision.action
        rec.log(f"{base}/top/action", rr.Arrows2D(origins=self._top(a[None, :2]),
                                                  vectors=self._top(a[None, 2:]) - self._top(a[None, :2]),
                                                  colors=[(255, 255, 255)]))
        if decision.elite_places is not None:
            rec.log(f"{base}/top/elite_places", rr.Points2D(self._top(decision.elite_places), radii=0.08,
                                                            colors=[(200, 200, 200)]))
        if landing is not None:
            rec.log(f"{base}/top/predicted_landing", rr.Points2D(self._top(landing[None, :2]),
                                                                 radii=0.2, colors=[(255, 0, 255)],
                                                                 labels=["predicted"]))
        if decision.iteration_costs is not None:
            rec.log(f"{base}/cem/best_cost", rr.BarChart(decision.iteration_costs[:, 0]))
        rec.set_time("step", sequence=step)
        if decision.predicted_distance is not None:
            rec.log(f"{base}/cost/predicted_distance", rr.Scalars(decision.predicted_distance))
        rec.log(f"{base}/frame/image", rr.Image(obs["image"]))
        rec.log(f"{base}/cost/goal_distance", rr.Scalars(float(info["goal_distance"])))
        if info["action_target"] >= 0:
            real = info["objects"][info["action_target"], :2]
            rec.log(f"{base}/top/real_landing", rr.Points2D(self._top(real[None]), radii=0.2, colors=[(0, 255, 0)],
                                                            labels=["landed"]))

    def log_final(self, model: str, seed: int, blocks: int, index: int, step: int, ob: Observation) -> None:
        """The scene as the agent sees it after the episode's last action."""
        base = self.base(model, seed, blocks, index)
        self.rec.set_time("step", sequence=step)
        self._log_view(base, ob)

    def _log_view(self, base: str, ob: Observation) -> None:
        """The masks over the frame and the blocks in the top view, at the current time."""
        colours = _colours(ob)
        if ob.masks is not None:
            self.rec.log(f"{base}/frame/masks", rr.SegmentationImage(ob.masks, opacity=0.35, draw_order=1.0))
        k = np.flatnonzero(ob.valid)
        self.rec.log(f"{base}/top/blocks", rr.Points2D(self._top(ob.positions[k]), radii=0.45, colors=colours[k],
                                                       labels=[f"{i}: z {ob.positions[i, 2]:.1f}" for i in k]))

    @staticmethod
    def _top(xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy, dtype=np.float64)[..., :2] * _FLIP

    def close(self) -> None:
        close_stream(self.rec)


def _blueprint(bases: list[str]) -> rrb.Blueprint:
    tabs = []
    for base in bases:
        images = rrb.Vertical(rrb.Spatial2DView(origin=f"{base}/frame", name="frame + masks"),
                              rrb.Spatial2DView(origin=f"{base}/goal", name="goal image"))
        top = rrb.Spatial2DView(origin=f"{base}/top", name="top view (block widths): blocks, goals, plan",
                                visual_bounds=rrb.VisualBounds2D(x_range=[-4.5, 4.5], y_range=[-4.5, 4.5]))
        plots = rrb.Vertical(rrb.BarChartView(origin=f"{base}/cem", name="best cost per CEM iteration"),
                             rrb.TimeSeriesView(origin=f"{base}/cost", name="goal distance (bw): predicted, real"))
        tabs.append(rrb.Horizontal(images, top, plots, column_shares=[1, 2, 1], name=base))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def _colours(ob: Observation) -> np.ndarray:
    """(K, 3) uint8: each object's colour as the agent sees it, else a distinct one per slot."""
    if ob.colours is not None:
        return ob.colours
    return SEGMENTATION_PALETTE[np.arange(len(ob.valid)) % len(SEGMENTATION_PALETTE)]
