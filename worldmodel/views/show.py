"""``daft-worldmodel show``: class template graphs and the action binding of episodes, as a Rerun recording; for a
step-2.2 model also the interaction pattern graphs and, per episode, the inferred interaction graph at every step
and each object's inferred latent parameters. In pixel mode (``--features-key`` on a ``daft-perception encode``
file) the objects are slots, and each frame's slot masks are shown beside it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from data.datasets import TrajectoryDataset, open_checked
from data.datasets.schema import OBJECT_KEYS
from data.errors import Parser, UserError
from data.output import close_stream, file_stream, writing
from data.ranges import chosen_episodes, episode_slice
from worldmodel.api import DAFTWorldModel
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs, InteractionPatternGraph
from worldmodel.training.datamodule import feature_names, read_arrays

APP_ID = "daft-worldmodel"
COLUMN_GAP = 300.0  # horizontal distance between the t and t+1 node columns, graph view units
ROW_GAP = 60.0  # vertical distance between attribute nodes, graph view units
PALETTE = ([31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
           [227, 119, 194], [127, 127, 127])  # RGB, one per object slot


def two_columns(n: int) -> np.ndarray:
    """Positions (2n, 2) of ``n`` nodes at ``t`` in a left column and ``n`` at ``t + 1`` in a right one."""
    rows = np.arange(n) * ROW_GAP
    return np.concatenate([np.stack([np.zeros(n), rows], 1), np.stack([np.full(n, COLUMN_GAP), rows], 1)])


def graph_nodes(graph: ClassTemplateGraph) -> tuple[list[str], list[str], np.ndarray]:
    """``(node ids, labels, positions (N, 2))`` of a class template graph laid out in two time columns."""
    names = graph.attribute_names
    ids = [f"{a}@t" for a in names] + [f"{a}@t+1" for a in names] + ["action", "theta", "reward"]
    labels = [f"{a} (t)" for a in names] + [f"{a} (t+1)" for a in names] + ["action", "theta", "reward"]
    n = len(names)
    positions = np.concatenate([
        two_columns(n),
        [[COLUMN_GAP / 2, -ROW_GAP * 1.5], [COLUMN_GAP / 2, n * ROW_GAP + ROW_GAP * 0.5], [-COLUMN_GAP / 2, (n - 1) * ROW_GAP / 2]],
    ])
    return ids, labels, positions


def log_class_graphs(stream: rr.RecordingStream, graphs: DAFTGraphs, static: bool = False) -> None:
    """Log every class template graph under ``graphs/<class>`` (at the stream's current time unless ``static``)."""
    for graph in graphs.class_templates:
        ids, labels, positions = graph_nodes(graph)
        stream.log(f"graphs/{graph.class_name}", rr.GraphNodes(ids, labels=labels, positions=positions, show_labels=True), static=static)
        stream.log(f"graphs/{graph.class_name}", rr.GraphEdges(graph.edges(), graph_type="directed"), static=static)


def pattern_path(graph: InteractionPatternGraph) -> str:
    """Entity path of a pattern graph (entity paths take no spaces)."""
    return f"patterns/{graph.source_class}_to_{graph.target_class}"


def log_pattern_graphs(stream: rr.RecordingStream, graphs: DAFTGraphs) -> None:
    """Log every interaction pattern graph under ``patterns/<sender>_to_<receiver>``, statically: the sender's
    attributes at ``t`` in the left column, the receiver's at ``t + 1`` in the right one."""
    for graph in graphs.interaction_patterns:
        names, n = graph.attribute_names, len(graph.attribute_names)
        ids = [f"sender {a}@t" for a in names] + [f"receiver {a}@t+1" for a in names]
        edges = [(ids[source], ids[n + target]) for target, source in zip(*np.nonzero(graph.state))]
        path = pattern_path(graph)
        stream.log(path, rr.GraphNodes(ids, labels=ids, positions=two_columns(n), show_labels=True), static=True)
        stream.log(path, rr.GraphEdges(edges, graph_type="directed"), static=True)


def ring(k: int) -> np.ndarray:
    """Positions (k, 2) of ``k`` object slots on a circle, graph view units: a slot keeps its place at every step,
    and objects that stand on one another (the same x and y) do not hide each other."""
    angle = 2 * np.pi * np.arange(k) / k - np.pi / 2
    return np.stack([np.cos(angle), np.sin(angle)], 1) * COLUMN_GAP / 2


def log_interactions(
    stream: rr.RecordingStream, base: str, model: DAFTWorldModel, objects, classes, valid, actions, class_names
) -> torch.Tensor:
    """Infer the episode's interaction graph and theta; log the graph at every step (each object slot at its
    place on a ring) and the first latent parameter of every object as a bar chart. Returns theta (K, D)."""
    found = model.infer(objects[None], classes, valid[None], actions[None])
    edges = found.edges[0].cpu().numpy()  # (T, K, K)
    stream.log(f"{base}/theta", rr.BarChart(found.theta[:, 0].cpu().numpy()), static=True)
    places = ring(objects.shape[1])
    for t in range(len(edges)):
        stream.set_time("step", sequence=t)
        present = np.flatnonzero(valid[t].numpy())
        ids = [f"object {k}" for k in present]
        labels = [f"{k}: {class_names[int(classes[k])]}" for k in present]
        stream.log(f"{base}/interactions", rr.GraphNodes(ids, labels=labels, positions=places[present], show_labels=True))
        pairs = [(f"object {j}", f"object {i}") for j, i in zip(*np.nonzero(edges[t]))]
        stream.log(f"{base}/interactions", rr.GraphEdges(pairs, graph_type="directed"))
    return found.theta


def changing_attributes(objects: torch.Tensor, valid: torch.Tensor, names: tuple[str, ...]) -> list[int]:
    """Indices of the attributes that some object changes over the episode (objects (T, K, S)); an attribute
    constant for every object (a colour, a mass) gets no plot."""
    values, present = objects.numpy(), valid.numpy()
    spread = [np.ptp(values[present[:, k], k], axis=0) for k in range(values.shape[1]) if present[:, k].any()]
    moving = np.max(spread, axis=0) > 1e-6 if spread else np.zeros(len(names), bool)
    return [a for a in range(len(names)) if moving[a]]


def object_colour(k: int) -> list[int]:
    """One colour per object slot, the same in every plot."""
    return PALETTE[k % len(PALETTE)]


def log_attributes(
    stream: rr.RecordingStream, base: str, model: DAFTWorldModel, objects, classes, valid, actions, theta
) -> None:
    """Per changing attribute, every object's value (a line) and the model's one-step prediction from the step
    before (dots of the object's colour), under ``base/attributes/<name>/object<k>[_predicted]``."""
    names = model.spec.attribute_names
    steps = len(objects) - 1
    given = {} if theta is None else {"theta": theta.expand(steps, *theta.shape)}
    with torch.no_grad():  # every step's start, one action each: (T, 1, K, S)
        predicted, _ = model.rollout(objects[:-1], classes.expand(steps, -1), actions[:, None], valid[:-1], **given)
    predicted = predicted[:, 0].cpu().numpy()
    shown = changing_attributes(objects, valid, names)
    for k in np.flatnonzero(valid.numpy().any(0)):
        for a in shown:
            path = f"{base}/attributes/{names[a]}/object{k}"
            stream.log(path, rr.SeriesLines(colors=[object_colour(k)], names=[f"object {k}"]), static=True)
            stream.log(f"{path}_predicted", rr.SeriesPoints(colors=[object_colour(k)], names=[f"object {k}, predicted"],
                                                            marker_sizes=[3.0]), static=True)
    for t in range(len(objects)):
        stream.set_time("step", sequence=t)
        for k in np.flatnonzero(valid[t].numpy()):
            for a in shown:
                stream.log(f"{base}/attributes/{names[a]}/object{k}", rr.Scalars(float(objects[t, k, a])))
                if t > 0:
                    stream.log(f"{base}/attributes/{names[a]}/object{k}_predicted", rr.Scalars(float(predicted[t - 1, k, a])))


def blueprint(graphs: DAFTGraphs, chosen: list[int], plotted: dict[int, list[str]], slots: bool, interactions: bool) -> rrb.Blueprint:
    """The graphs in tabs on the left; per episode on the right the frame (and slots, and for a step-2.2 model the
    interaction graph and theta) in a row, alpha per object, then a plot per changing attribute."""
    def episode_view(e: int) -> rrb.Vertical:
        row = [rrb.Spatial2DView(origin=f"episodes/{e}/frame", name="frame")]
        row += [rrb.Spatial2DView(origin=f"episodes/{e}/slots", name="slots")] if slots else []
        if interactions:
            row += [rrb.GraphView(origin=f"episodes/{e}/interactions", name="interaction graph"),
                    rrb.BarChartView(origin=f"episodes/{e}/theta", name="theta per object")]
        plots = [rrb.TimeSeriesView(origin=f"episodes/{e}/attributes/{name}", name=f"{name}, dots predicted",
                                    plot_legend=rrb.PlotLegend(visible=False))  # the colours are alpha's
                 for name in plotted[e]]
        return rrb.Vertical(rrb.Horizontal(*row), rrb.TimeSeriesView(origin=f"episodes/{e}/alpha", name="alpha per object"),
                            *([rrb.Grid(*plots)] if plots else []), row_shares=[2, 1, 3] if plots else [2, 1],
                            name=f"episode {e}")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                *(rrb.GraphView(origin=f"graphs/{g.class_name}", name=g.class_name) for g in graphs.class_templates),
                *(rrb.GraphView(origin=pattern_path(g), name=f"{g.source_class} -> {g.target_class}") for g in graphs.interaction_patterns),
            ),
            rrb.Tabs(*(episode_view(e) for e in chosen)),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def record(ckpt: str, data: str, episodes: slice, out: str | Path, features_key: str | None = None) -> Path:
    """Write the recording of ``episodes`` to ``out`` and return its path; ``features_key`` names the per-object
    features a pixel-mode model was trained on. Data that do not fit the model are a one-line UserError."""
    if not Path(data).is_file():
        raise UserError(f"{data}: no such dataset file; make it with `daft-worldmodel synthetic` or `daft-data generate`")
    model = DAFTWorldModel.load(ckpt)
    spec = model.spec
    pixel_model = spec.attribute_names == feature_names(spec.num_attributes)
    if features_key is None and pixel_model:
        raise UserError(f"{ckpt} was trained on per-object features; name them with --features-key (e.g. slots)")
    if features_key is not None and not pixel_model:
        raise UserError(f"{ckpt} was trained on symbolic attributes; drop --features-key")
    if features_key is None:
        present = TrajectoryDataset(data, window=None, keys=OBJECT_KEYS).attribute_names
        missing = [name for name in spec.attribute_names if name not in present]
        if missing:
            raise UserError(f"{data} lacks the attributes {missing} that {ckpt} was trained on; show it with data "
                            f"of its kind")
        arrays, names, class_names = read_arrays(data, list(spec.attribute_names), None, 1)
    else:
        arrays, names, class_names = read_arrays(data, None, features_key, spec.attribute_dim)
    if (names, class_names) != (spec.attribute_names, spec.class_names):
        raise UserError(f"{data} has attributes {list(names)} and classes {list(class_names)}, {ckpt} was trained on "
                        f"{list(spec.attribute_names)} and {list(spec.class_names)}; show it with data of its kind")
    slots = getattr(model.core, "max_objects", None)
    if slots is not None and arrays["valid"].shape[-1] > slots:
        raise UserError(f"{data} has {arrays['valid'].shape[-1]} object columns, {ckpt} has {slots} object slots")
    with open_checked(data) as f:
        ends = f["episode_ends"][()]
        chosen = chosen_episodes(episodes, len(ends), data)
        starts = np.concatenate([[0], ends[:-1]])
        images = {e: f["images"][starts[e] : ends[e]] for e in chosen}
        slot_masks = {e: f["slot_masks"][starts[e] : ends[e]] for e in chosen} if features_key and "slot_masks" in f else {}
    graphs = model.graphs()
    episode = {}  # e -> (objects (T, K, S), valid (T, K), classes (K,), actions (T - 1, ...), targets (T,))
    for e in chosen:
        rows = slice(int(starts[e]), int(ends[e]))
        episode[e] = (arrays["objects"][rows], arrays["valid"][rows], arrays["classes"][rows.start],
                      arrays["actions"][rows][:-1], arrays["action_targets"][rows].numpy())
    plotted = {e: [spec.attribute_names[a] for a in changing_attributes(v[0], v[1], spec.attribute_names)] for e, v in episode.items()}
    stream = file_stream(APP_ID, out, default_blueprint=blueprint(graphs, chosen, plotted, bool(slot_masks),
                                                                  model.has_interactions))
    log_class_graphs(stream, graphs, static=True)
    log_pattern_graphs(stream, graphs)
    for e, (objects, valid, classes, actions, targets) in episode.items():
        if slot_masks:
            slots = slot_masks[e].shape[1]
            stream.log(f"episodes/{e}/slots", rr.AnnotationContext([(k + 1, f"slot {k}") for k in range(slots)]), static=True)
        theta = None
        if model.has_interactions:
            theta = log_interactions(stream, f"episodes/{e}", model, objects, classes, valid, actions, spec.class_names)
        log_attributes(stream, f"episodes/{e}", model, objects, classes, valid, actions, theta)
        alpha = model.action_binding(objects, classes, actions, valid).cpu().numpy()
        for k in np.flatnonzero(valid.numpy().any(0)):
            stream.log(f"episodes/{e}/alpha/object{k}", rr.SeriesLines(colors=[object_colour(k)], names=[f"object {k}"]), static=True)
        stream.log(f"episodes/{e}/alpha/moved_object", rr.SeriesPoints(colors=[[0, 0, 0]], names=["the moved object"], marker_sizes=[4.0]),
                   static=True)
        for t in range(len(objects)):
            stream.set_time("step", sequence=t)
            stream.log(f"episodes/{e}/frame", rr.Image(images[e][t]))
            if slot_masks:  # class k + 1 is slot k: the viewer may leave class 0 transparent
                stream.log(f"episodes/{e}/slots", rr.SegmentationImage(slot_masks[e][t].argmax(0).astype(np.uint8) + 1))
            if t == len(objects) - 1:
                break
            for k in np.flatnonzero(valid[t].numpy()):
                stream.log(f"episodes/{e}/alpha/object{k}", rr.Scalars(float(alpha[t, k])))
            if targets[t] >= 0:  # on the alpha scale: the line runs on top of the others where the binding is right
                stream.log(f"episodes/{e}/alpha/moved_object", rr.Scalars(float(alpha[t, targets[t]])))
    close_stream(stream)
    return Path(out)


def main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel show``."""
    parser = Parser(prog="daft-worldmodel show", description=__doc__)
    parser.add_argument("--ckpt", required=True, help="world-model checkpoint")
    parser.add_argument("--data", required=True, help="trajectory file (HDF5)")
    parser.add_argument("--episodes", type=episode_slice, default=slice(0, 1), help="episodes to show, e.g. 0:2 (default 0)")
    parser.add_argument("--out", default="worldmodel.rrd", help="recording to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--features-key", default=None,
                        help="pixel mode: the per-object features the model was trained on (e.g. slots)")
    args = parser.parse_args(argv)
    with writing(args.out, inputs=[args.ckpt, args.data], overwrite=args.overwrite) as tmp:
        record(args.ckpt, args.data, args.episodes, tmp, args.features_key)
    print(f"wrote {args.out}")
