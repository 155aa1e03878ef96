"""``daft-worldmodel show``: class template graphs and the action binding of episodes, as a Rerun recording; for a
step-2.2 model also the interaction pattern graphs and, per episode, the inferred interaction graph at every step
and each object's inferred latent parameters. In pixel mode (``--features-key`` on a ``daft-perception encode``
file) the objects are slots, and each frame's slot masks are shown beside it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from data.datasets import open_checked
from worldmodel.api import DAFTWorldModel
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs, InteractionPatternGraph
from worldmodel.ranges import parse_range
from worldmodel.training.datamodule import feature_names, read_arrays

APP_ID = "daft-worldmodel"
COLUMN_GAP = 300.0  # horizontal distance between the t and t+1 node columns, graph view units
ROW_GAP = 60.0  # vertical distance between attribute nodes, graph view units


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


def log_interactions(
    stream: rr.RecordingStream, base: str, model: DAFTWorldModel, objects, classes, valid, class_names
) -> None:
    """Infer the episode's interaction graph and theta; log the graph at every step (objects placed at their
    first two attributes, scaled) and the first latent parameter of every object as a bar chart."""
    found = model.infer(objects[None], classes, valid[None])
    edges = found.edges[0].cpu().numpy()  # (T, K, K)
    stream.log(f"{base}/theta", rr.BarChart(found.theta[:, 0].cpu().numpy()), static=True)
    for t in range(len(edges)):
        stream.set_time("step", sequence=t)
        present = np.flatnonzero(valid[t].numpy())
        ids = [f"object {k}" for k in present]
        labels = [f"{k}: {class_names[int(classes[k])]}" for k in present]
        positions = objects[t, present, :2].numpy() * [COLUMN_GAP, -COLUMN_GAP]
        stream.log(f"{base}/interactions", rr.GraphNodes(ids, labels=labels, positions=positions, show_labels=True))
        pairs = [(f"object {j}", f"object {i}") for j, i in zip(*np.nonzero(edges[t]))]
        stream.log(f"{base}/interactions", rr.GraphEdges(pairs, graph_type="directed"))


def parse_episodes(text: str, num_episodes: int) -> list[int]:
    """``"a:b"`` (half-open) or ``"i"`` -> episode indices, checked against the file."""
    try:
        parsed = parse_range(text)
    except ValueError as error:
        raise ValueError(f"--episodes: {error}") from None
    chosen = [parsed] if isinstance(parsed, int) else list(range(num_episodes))[slice(*parsed)]
    if not chosen or min(chosen) < 0 or max(chosen) >= num_episodes:
        raise ValueError(f"--episodes {text} selects no episode of the {num_episodes} in the file")
    return chosen


def record(ckpt: str, data: str, episodes: str, out: str, features_key: str | None = None) -> Path:
    """Write the recording and return its path; ``features_key`` names the per-object features a pixel-mode model
    was trained on."""
    model = DAFTWorldModel.load(ckpt)
    spec = model.spec
    pixel_model = spec.attribute_names == feature_names(spec.num_attributes)
    if features_key is None and pixel_model:
        raise ValueError("this model was trained on per-object features; name them with --features-key (e.g. slots)")
    if features_key is not None and not pixel_model:
        raise ValueError("this model was trained on symbolic attributes; drop --features-key")
    if features_key is None:
        arrays, names, class_names = read_arrays(data, list(spec.attribute_names), None, 1)
    else:
        arrays, names, class_names = read_arrays(data, None, features_key, spec.attribute_dim)
    if (names, class_names) != (spec.attribute_names, spec.class_names):
        raise ValueError(f"{data} has attributes {names} and classes {class_names}, the model {spec.attribute_names} "
                         f"and {spec.class_names}")
    with open_checked(data) as f:
        ends = f["episode_ends"][()]
        chosen = parse_episodes(episodes, len(ends))
        starts = np.concatenate([[0], ends[:-1]])
        images = {e: f["images"][starts[e] : ends[e]] for e in chosen}
        slot_masks = {e: f["slot_masks"][starts[e] : ends[e]] for e in chosen} if features_key and "slot_masks" in f else {}
    graphs = model.graphs()
    interaction_views = [  # a step-2.2 model's views of an episode
        lambda e: rrb.GraphView(origin=f"episodes/{e}/interactions", name="interaction graph"),
        lambda e: rrb.BarChartView(origin=f"episodes/{e}/theta", name="theta per object"),
    ] if model.has_interactions else []
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                *(rrb.GraphView(origin=f"graphs/{g.class_name}", name=g.class_name) for g in graphs.class_templates),
                *(rrb.GraphView(origin=pattern_path(g), name=f"{g.source_class} -> {g.target_class}") for g in graphs.interaction_patterns),
            ),
            rrb.Tabs(*(
                rrb.Vertical(
                    rrb.Spatial2DView(origin=f"episodes/{e}/frame", name="frame"),
                    *([rrb.Spatial2DView(origin=f"episodes/{e}/slots", name="slots")] if slot_masks else []),
                    rrb.BarChartView(origin=f"episodes/{e}/binding", name="alpha over objects"),
                    rrb.TimeSeriesView(origin=f"episodes/{e}/alpha", name="alpha per object"),
                    *(view(e) for view in interaction_views),
                    name=f"episode {e}",
                )
                for e in chosen
            )),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )
    path = Path(out)
    stream = rr.RecordingStream(APP_ID)
    stream.save(path, default_blueprint=blueprint)
    log_class_graphs(stream, graphs, static=True)
    log_pattern_graphs(stream, graphs)
    for e in chosen:
        if slot_masks:
            slots = slot_masks[e].shape[1]
            stream.log(f"episodes/{e}/slots", rr.AnnotationContext([(k + 1, f"slot {k}") for k in range(slots)]), static=True)
        rows = slice(int(starts[e]), int(ends[e]))
        objects, valid, classes = arrays["objects"][rows], arrays["valid"][rows], arrays["classes"][rows.start]
        if model.has_interactions:
            log_interactions(stream, f"episodes/{e}", model, objects, classes, valid, spec.class_names)
        alpha = model.action_binding(objects, classes, arrays["actions"][rows][:-1], valid).cpu().numpy()
        targets = arrays["action_targets"][rows].numpy()
        for t in range(len(objects)):
            stream.set_time("step", sequence=t)
            stream.log(f"episodes/{e}/frame", rr.Image(images[e][t]))
            if slot_masks:  # class k + 1 is slot k: the viewer may leave class 0 transparent
                stream.log(f"episodes/{e}/slots", rr.SegmentationImage(slot_masks[e][t].argmax(0).astype(np.uint8) + 1))
            if t == len(objects) - 1:
                break
            stream.log(f"episodes/{e}/binding", rr.BarChart(alpha[t]))
            for k in np.flatnonzero(valid[t].numpy()):
                stream.log(f"episodes/{e}/alpha/object{k}", rr.Scalars(float(alpha[t, k])))
            stream.log(f"episodes/{e}/alpha/true_target", rr.Scalars(float(targets[t])))
    stream.flush()
    return path


def main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel show``."""
    parser = argparse.ArgumentParser(prog="daft-worldmodel show", description=__doc__)
    parser.add_argument("--ckpt", required=True, help="world-model checkpoint")
    parser.add_argument("--data", required=True, help="trajectory file (HDF5)")
    parser.add_argument("--episodes", default="0:1", help="episodes to show, e.g. 0:2 (default 0:1)")
    parser.add_argument("--out", default="worldmodel.rrd", help="recording to write")
    parser.add_argument("--features-key", default=None,
                        help="pixel mode: the per-object features the model was trained on (e.g. slots)")
    args = parser.parse_args(argv)
    print(record(args.ckpt, args.data, args.episodes, args.out, args.features_key))
