"""World-model recovery: class template graphs (SHD, edge F1) and action binding against known ground truth.

    daft-bench worldmodel recovery --seeds 0 1 2 3 4 [--out outputs/bench/worldmodel_recovery]
    daft-bench worldmodel recovery --seeds 0 1 2 --sprites-single S1.h5 --sprites-multi SM.h5 --sprites-test ST.h5
    daft-bench worldmodel recovery --skip-synthetic --sprites-features slots \
        --sprites-single E1.h5 --sprites-multi EM.h5 --sprites-test ET.h5      # pixel mode: `daft-perception encode` files

Synthetic part, per seed: a new synthetic world (graphs and dynamics), step 1 on single-object data, step 2.1
on multi-object data, then on held-out multi-object trajectories the binding accuracy and the 1-step and
10-step open-loop errors (standardised MSE). Scene part (optional): the same chain on dataset files, with
binding accuracy against the simulator's ``action_target``, in symbolic mode or, with ``--SCENE-features``, in
pixel mode on the slots of ``daft-perception encode`` files (each slot is an object; the moved object's slot is
the target). Beside each error, that of predicting no change, in the same standardised units. One row per
seed and part (per class for the synthetic graphs); every seed's data, checkpoints, ``learned_graphs.json`` and
``learned_graphs.png`` go to ``--out``. Each part trains with its shipped configs (``worldmodel/configs``:
``synthetic_step1.yaml`` and ``synthetic_step21.yaml``, ``sprites_*``, ``stacking_*``) through
``worldmodel.training.pipeline.chain``; ``--steps1``, ``--steps2``, ``--sparsity``, ``--warmup``, ``--[no-]residual``
and ``--[no-]self-edges`` override them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from benchmarks.cli import BenchmarkError
from worldmodel.api import DAFTWorldModel
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs
from worldmodel.metrics import graphs_recovery
from worldmodel.synthetic import SyntheticWorld, write_hdf5
from worldmodel.training.pipeline import (
    add_chain_arguments,
    chain,
    chain_recipes,
    read_chain,
)
from worldmodel.views.figure import save_figure


def sprites_implied(names: tuple[str, ...], class_names: tuple[str, ...]) -> DAFTGraphs:
    """What the sprite physics implies: position from itself and its velocity, velocity from itself (floor
    friction and mass set the deceleration), constant properties from themselves only, and the action moving
    the agent (a circle) through its position and velocity. Rewards are not scored (``free`` task)."""
    n = len(names)
    state = np.eye(n, dtype=bool)
    index = {name: i for i, name in enumerate(names)}
    for pos, vel in (("x", "vx"), ("y", "vy")):
        if pos in index and vel in index:
            state[index[pos], index[vel]] = True
    for vel in ("vx", "vy"):
        for cause in ("mass", "friction"):
            if vel in index and cause in index:
                state[index[vel], index[cause]] = True
    moved = np.array([name in ("x", "y", "vx", "vy") for name in names])
    return DAFTGraphs(tuple(
        ClassTemplateGraph(c, names, state, moved & (c == "circle"), np.zeros(n, bool), np.zeros(n, bool), False)
        for c in class_names
    ))


def stacking_implied(names: tuple[str, ...], class_names: tuple[str, ...]) -> DAFTGraphs:
    """What the stacking physics implies: every attribute from itself, and the action moving the picked block's
    position (the binding decides which block); rewards are not scored."""
    n = len(names)
    moved = np.array([name in ("x", "y", "z", "vx", "vy", "vz") for name in names])
    return DAFTGraphs(tuple(
        ClassTemplateGraph(c, names, np.eye(n, dtype=bool), moved, np.zeros(n, bool), np.zeros(n, bool), False)
        for c in class_names
    ))


def synthetic(seed: int, args: argparse.Namespace) -> dict:
    out = args.out / f"synthetic_seed{seed}"
    out.mkdir(parents=True, exist_ok=True)
    world = SyntheticWorld.sample(seed)
    files = {}
    for name, objects, episodes, data_seed in (("single", 1, args.episodes, 1000 + seed), ("multi", (2, 4), args.episodes, 2000 + seed),
                                                ("test", (2, 4), args.episodes // 3, 3000 + seed)):
        files[name] = str(out / f"{name}.h5")
        if not (args.resume and Path(files[name]).exists()):
            write_hdf5(files[name], world, world.generate(episodes, 30, objects, data_seed, max_objects=4), data_seed)
    recipes = chain_recipes(args, *read_chain("synthetic_step1.yaml", "synthetic_step21.yaml"))
    ckpt, scores = chain(files["single"], files["multi"], files["test"], out, seed, *recipes, resume=args.resume)
    model = DAFTWorldModel.load(ckpt)
    model.graphs().save(out / "learned_graphs.json")
    save_figure(model.graphs(), out / "learned_graphs.png", world.graphs())
    recovery = graphs_recovery(model.graphs(), world.graphs())
    # a kept self edge (self_edges) that the world lacks is always an extra edge: counted apart, it is no error of learning
    kept = {g.class_name: int((~np.diag(g.state)).sum()) * bool(recipes[0].option("self_edges")) for g in world.graphs().class_templates}
    return {"seed": seed, **scores, "shd": {c: r["shd"] for c, r in recovery.items()}, "kept_self_edges": kept,
            "f1": {c: round(r["f1"], 3) for c, r in recovery.items()}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=300, help="training episodes per synthetic file")
    add_chain_arguments(parser)
    parser.add_argument("--eval-window", type=int, default=10,
                        help="open-loop steps of the scene evaluation (at most the shortest test episode)")
    parser.add_argument("--skip-synthetic", action="store_true")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the data files and step-1 and step-2.1 checkpoints already in --out, continuing unfinished ones")
    for scene in ("sprites", "stacking"):
        for part in ("single", "multi", "test"):
            parser.add_argument(f"--{scene}-{part}", default=None, help=f"{scene} {part} file")
        parser.add_argument(f"--{scene}-attributes", nargs="+", default=None)
        parser.add_argument(f"--{scene}-features", default=None, metavar="KEY",
                            help=f"pixel mode: model the per-object features KEY of {scene} files written by "
                                 "`daft-perception encode` (e.g. slots) instead of the symbolic attributes")
        parser.add_argument(f"--{scene}-attribute-dim", type=int, default=4, help="numbers per attribute in pixel mode")


def scene_rows(scene: str, files: list[str], args: argparse.Namespace) -> list[dict]:
    features = getattr(args, f"{scene}_features")
    if features is not None and getattr(args, f"{scene}_attributes") is not None:
        raise BenchmarkError(f"--{scene}-attributes selects symbolic columns; it cannot be combined with --{scene}-features")
    if features is None:
        mode, data_options = "symbolic", {"attributes": getattr(args, f"{scene}_attributes")}
    else:
        mode, data_options = f"pixel: {features}", {"features_key": features, "attribute_dim": getattr(args, f"{scene}_attribute_dim")}
    rows = []
    for seed in args.seeds:
        out = args.out / (f"{scene}_seed{seed}" if features is None else f"{scene}_{features}_seed{seed}")
        recipes = chain_recipes(args, *read_chain(f"{scene}_step1.yaml", f"{scene}_step21.yaml"))
        ckpt, scores = chain(*files, out, seed, *recipes, data_options, args.eval_window, args.resume)
        learned = DAFTWorldModel.load(ckpt).graphs()
        learned.save(out / "learned_graphs.json")
        if features is None:  # slot features have no physics to draw the implied graphs of
            implied = (sprites_implied if scene == "sprites" else stacking_implied)(
                learned.class_templates[0].attribute_names, learned.class_names
            )
            save_figure(learned, out / "learned_graphs.png", implied)
        rows.append({"part": scene, "mode": mode, "seed": seed, "binding_acc": scores["binding_acc"],
                     "mse_1": scores["mse_1"], "copy_1": scores["copy_1"],
                     f"mse_{args.eval_window}": scores["mse_open_loop"], f"copy_{args.eval_window}": scores["copy_open_loop"]})
        print(f"{scene} seed {seed}: binding acc {scores['binding_acc']:.3f}, 1-step MSE {scores['mse_1']:.4f} "
              f"(no change {scores['copy_1']:.4f})", flush=True)
    return rows


def run(args: argparse.Namespace) -> list[dict]:
    rows = []
    if not args.skip_synthetic:
        exact = 0
        for seed in args.seeds:
            r = synthetic(seed, args)
            exact += all(v == r["kept_self_edges"][c] for c, v in r["shd"].items())
            for c in r["shd"]:
                rows.append({"part": "synthetic", "seed": seed, "class": c, "shd": r["shd"][c],
                             "kept_self_edges": r["kept_self_edges"][c], "f1": r["f1"][c],
                             "binding_acc": r["binding_acc"], "mse_1": r["mse_1"], "mse_10": r["mse_open_loop"]})
            print(f"synthetic seed {seed}: SHD {list(r['shd'].values())}, binding acc {r['binding_acc']:.3f}", flush=True)
        print(f"exact recovery (SHD 0 in every class, kept self edges apart): {exact} of {len(args.seeds)} seeds")
    for scene in ("sprites", "stacking"):
        files = [getattr(args, f"{scene}_{part}") for part in ("single", "multi", "test")]
        if all(files):
            rows += scene_rows(scene, files, args)
    return rows
