"""World-model recovery: class template graphs (SHD, edge F1) and action binding against known ground truth.

    python benchmarks/worldmodel_recovery.py --seeds 0 1 2 3 4 [--out outputs/benchmarks/worldmodel]
    python benchmarks/worldmodel_recovery.py --seeds 0 1 2 --sprites-single S1.h5 --sprites-multi SM.h5 --sprites-test ST.h5
    python benchmarks/worldmodel_recovery.py --skip-synthetic --sprites-features slots \
        --sprites-single E1.h5 --sprites-multi EM.h5 --sprites-test ET.h5      # pixel mode: `daft-perception encode` files

Synthetic part, per seed: a new synthetic world (graphs and dynamics), step 1 on single-object data, step 2.1
on multi-object data, then on held-out multi-object trajectories the binding accuracy and the 1-step and
10-step open-loop errors (standardised MSE). Scene part (optional): the same chain on dataset files, with
binding accuracy against the simulator's ``action_target``, in symbolic mode or, with ``--SCENE-features``, in
pixel mode on the slots of ``daft-perception encode`` files (each slot is an object; the moved object's slot is
the target). Beside each error, that of predicting no change, in the same standardised units. Prints markdown
tables and writes ``results.json``.
"""

from __future__ import annotations

import argparse
import inspect
import json
from collections.abc import Callable
from pathlib import Path

import lightning as L
import numpy as np
import torch

from worldmodel.api import DAFTWorldModel
from worldmodel.datamodule import SymbolicTrajectoryData
from worldmodel.figure import save_figure
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs
from worldmodel.metrics import graphs_recovery, open_loop_error
from worldmodel.model import object_transitions
from worldmodel.synthetic import SyntheticWorld, write_hdf5
from worldmodel.training import ActionBindingLearning, ClassLearning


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


def fit(module: L.LightningModule, data: SymbolicTrajectoryData, steps: int, ckpt_dir: Path, seed: int,
        ckpt_path: Path | None = None) -> Path:
    """Train for ``steps`` optimiser steps (no validation), continuing from ``ckpt_path`` when given; keep the
    last checkpoint and return its path."""
    L.seed_everything(seed, verbose=False)
    # Lightning writes save_last only beside a top-k save, so the one kept "top-k" file (no monitor: the latest,
    # at every epoch end) is last.ckpt itself, what --resume looks for; no version counter: a fresh fit replaces it
    checkpoint = L.pytorch.callbacks.ModelCheckpoint(dirpath=ckpt_dir, filename="last", save_top_k=1, enable_version_counter=False)
    trainer = L.Trainer(
        max_steps=steps, logger=False, callbacks=[checkpoint], enable_progress_bar=False,
        enable_model_summary=False, gradient_clip_val=1.0, limit_val_batches=0,
    )
    trainer.fit(module, data, ckpt_path=ckpt_path, weights_only=True if ckpt_path else None)
    return Path(checkpoint.best_model_path)


def trained(make_module: Callable[[], L.LightningModule], data, steps: int, ckpt_dir: Path, seed: int, resume: bool) -> Path:
    """A checkpoint trained for ``steps``: when resuming, ``ckpt_dir``'s last one if it got that far, else a fit
    continued from it (a run killed mid-fit left an earlier epoch's model there); otherwise a new fit."""
    last = ckpt_dir / "last.ckpt"
    if not (resume and last.exists()):
        return fit(make_module(), data, steps, ckpt_dir, seed)
    try:  # a kill while Lightning rewrote it (each epoch, in place) can leave it truncated
        saved = torch.load(last, map_location="cpu", weights_only=True)
        done, saved_hparams = saved["global_step"], saved["hyper_parameters"]
    except (RuntimeError, EOFError, KeyError) as error:
        raise SystemExit(f"{last}: unreadable checkpoint ({type(error).__name__}); delete it to fit that step again") from error
    # init_from names the previous step's file, which moves when a run's folder is copied; the rest must match,
    # a setting the checkpoint predates counting as its default
    module = make_module()
    defaults = {name: p.default for name, p in inspect.signature(type(module).__init__).parameters.items()}
    asked = {key: value for key, value in module.hparams.items() if key != "init_from"}
    changed = sorted(key for key, value in asked.items() if saved_hparams.get(key, defaults.get(key)) != value)
    if changed:
        raise SystemExit(f"{last}: trained with other settings ({', '.join(changed)}); use another --out or delete it")
    if done > steps:
        print(f"{last}: reusing a fit of {done} steps, more than the {steps} asked for", flush=True)
    if done >= steps:
        return last
    return fit(module, data, steps, ckpt_dir, seed, ckpt_path=last)


def held_out(ckpt: Path, test_path: str, data_options: dict, window: int) -> dict[str, float]:
    """Binding accuracy and 1-step / ``window``-step errors of a checkpoint on a held-out file, and those of
    predicting no change (``copy_1``, ``copy_open_loop``: the scale of the errors, in the same units)."""
    data = SymbolicTrajectoryData(test_path, window=window, batch_size=256, val_fraction=0.0, test_path=test_path,
                                  **data_options)
    module = ActionBindingLearning.load_from_checkpoint(ckpt, weights_only=True)
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    metrics = trainer.test(module, data, verbose=False)[0]
    no_change, windows = torch.zeros(window), 0  # (window,) the error of predicting the first state, per step ahead
    no_change_1 = 0.0  # the one-step error of predicting the current state, over every step (as mse_1)
    with torch.no_grad():
        for batch in data.test_dataloader():
            states, _ = module.prepare(batch)  # (B, T + 1, K, n, d)
            mask = object_transitions(batch.valid)  # (B, T, K), the mask of the model's errors
            first = states[:, :1].expand(-1, window, -1, -1, -1)
            no_change += open_loop_error(first.flatten(-2), states[:, 1:].flatten(-2), mask) * len(states)
            no_change_1 += float(open_loop_error(states[:, :-1].flatten(-2), states[:, 1:].flatten(-2), mask).mean()) * len(states)
            windows += len(states)
    no_change /= windows  # weighted by batch size, as Lightning averages the logged test metrics
    return {"binding_acc": metrics.get("test/binding_acc", float("nan")), "mse_1": metrics["test/state_mse"],
            "mse_open_loop": metrics["test/open_loop_mse"], "copy_1": no_change_1 / windows, "copy_open_loop": float(no_change[-1])}


def add_class_learning_arguments(parser: argparse.ArgumentParser) -> None:
    """The step-1 arguments that ``class_learning_options`` reads, shared with ``worldmodel_scene_interactions.py``."""
    parser.add_argument("--sparsity", type=float, default=0.005, help="step-1 mask sparsity weight")
    parser.add_argument("--warmup", type=int, default=1500, help="sparsity warm-up steps of step 1")
    parser.add_argument("--residual", action="store_true", help="predictors output each attribute's change (ClassLearning)")
    parser.add_argument("--self-edges", action="store_true", help="keep every attribute's self edge on (ClassLearning)")


def class_learning_options(args: argparse.Namespace) -> dict:
    """``ClassLearning`` options from the step-1 arguments (``--sparsity``, ``--warmup``, ``--residual``,
    ``--self-edges``), shared with ``worldmodel_scene_interactions.py``."""
    return {"sparsity_weight": args.sparsity, "sparsity_warmup": args.warmup, "residual": args.residual,
            "self_edges": args.self_edges}


def chain(
    single: str, multi: str, test: str, out: Path, seed: int, steps1: int, steps2: int,
    data_options: dict, step1_options: dict, window: int = 10, resume: bool = False,
) -> tuple[Path, dict[str, float]]:
    """Step 1 on ``single``, step 2.1 on ``multi`` (``SymbolicTrajectoryData`` options ``data_options``, e.g. the
    attributes to model); returns the step-2.1 checkpoint and its ``held_out`` scores on ``test``."""
    data1 = SymbolicTrajectoryData(single, window=1, batch_size=256, val_fraction=0.0, **data_options)

    def step1() -> ClassLearning:
        L.seed_everything(seed, verbose=False)  # the initial weights of the published figures
        return ClassLearning(data1.data_spec, **step1_options)

    ckpt1 = trained(step1, data1, steps1, out / "step1", seed, resume)
    data2 = SymbolicTrajectoryData(multi, window=1, batch_size=256, val_fraction=0.0, **data_options)
    ckpt2 = trained(lambda: ActionBindingLearning(data2.data_spec, str(ckpt1)), data2, steps2, out / "step2", seed, resume)
    return ckpt2, held_out(ckpt2, test, data_options, window)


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
    ckpt, scores = chain(files["single"], files["multi"], files["test"], out, seed, args.steps1, args.steps2, {},
                         class_learning_options(args), resume=args.resume)
    model = DAFTWorldModel.load(ckpt)
    model.graphs().save(out / "learned_graphs.json")
    save_figure(model.graphs(), out / "learned_graphs.png", world.graphs())
    recovery = graphs_recovery(model.graphs(), world.graphs())
    return {"seed": seed, **scores, "shd": {c: r["shd"] for c, r in recovery.items()},
            "f1": {c: round(r["f1"], 3) for c, r in recovery.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmarks/worldmodel"))
    parser.add_argument("--episodes", type=int, default=300, help="training episodes per synthetic file")
    parser.add_argument("--steps1", type=int, default=3500, help="optimiser steps of step 1")
    parser.add_argument("--steps2", type=int, default=3000, help="optimiser steps of step 2.1")
    add_class_learning_arguments(parser)
    parser.add_argument("--threads", type=int, default=1)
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
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results: dict[str, list] = {"synthetic": []}
    if not args.skip_synthetic:
        print("| seed | SHD per class | edge F1 per class | binding acc (held out) | 1-step MSE | 10-step MSE |")
        print("|---|---|---|---|---|---|")
        for seed in args.seeds:
            r = synthetic(seed, args)
            results["synthetic"].append(r)
            print(f"| {seed} | {list(r['shd'].values())} | {list(r['f1'].values())} | {r['binding_acc']:.3f} | "
                  f"{r['mse_1']:.4f} | {r['mse_open_loop']:.4f} |", flush=True)
        exact = sum(all(v == 0 for v in r["shd"].values()) for r in results["synthetic"])
        print(f"\nexact recovery (SHD 0 in every class): {exact} of {len(args.seeds)} seeds")
    for scene in ("sprites", "stacking"):
        files = [getattr(args, f"{scene}_{part}") for part in ("single", "multi", "test")]
        if not all(files):
            continue
        features = getattr(args, f"{scene}_features")
        if features is not None and getattr(args, f"{scene}_attributes") is not None:
            parser.error(f"--{scene}-attributes selects symbolic columns; it cannot be combined with --{scene}-features")
        if features is None:
            mode, data_options = "symbolic", {"attributes": getattr(args, f"{scene}_attributes")}
        else:
            mode, data_options = f"pixel: {features}", {"features_key": features, "attribute_dim": getattr(args, f"{scene}_attribute_dim")}
        results[scene] = []
        print(f"\n{scene} ({mode})\n| seed | binding acc vs action_target | 1-step MSE (no change) | "
              f"{args.eval_window}-step MSE (no change) |\n|---|---|---|---|")
        for seed in args.seeds:
            out = args.out / (f"{scene}_seed{seed}" if features is None else f"{scene}_{features}_seed{seed}")
            ckpt, scores = chain(*files, out, seed, args.steps1, args.steps2, data_options,
                                 class_learning_options(args), args.eval_window,
                                 args.resume)
            learned = DAFTWorldModel.load(ckpt).graphs()
            learned.save(out / "learned_graphs.json")
            if features is None:  # slot features have no physics to draw the implied graphs of
                implied = (sprites_implied if scene == "sprites" else stacking_implied)(
                    learned.class_templates[0].attribute_names, learned.class_names
                )
                save_figure(learned, out / "learned_graphs.png", implied)
            results[scene].append({"seed": seed, **scores})
            print(f"| {seed} | {scores['binding_acc']:.3f} | {scores['mse_1']:.4f} ({scores['copy_1']:.4f}) | "
                  f"{scores['mse_open_loop']:.4f} ({scores['copy_open_loop']:.4f}) |", flush=True)
        for key in ("binding_acc", "mse_1", "mse_open_loop", "copy_1", "copy_open_loop"):
            values = np.array([r[key] for r in results[scene]])
            print(f"{key}: {values.mean():.4f} +- {values.std():.4f}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=1, default=float))


if __name__ == "__main__":
    main()
