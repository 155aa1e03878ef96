"""Step 2.2 recovery on synthetic ground truth: interaction edges, interaction patterns and latent parameters.

    python benchmarks/worldmodel_interactions.py --seeds 0 1 2 3 4 [--out outputs/benchmarks/interactions]

Per seed: a new synthetic world with contact-triggered interactions and one latent parameter per object; step 1
on single-object data, step 2.1 and step 2.2 on scenes of 2 to 3 objects. Then, on held-out scenes (each
episode a new scene: new objects and parameter values) of 2 to 3 objects, of 4 (a count never trained on) and
of 2 to 3 with |theta| in [1, 1.5] (values never trained on: training draws theta on [-1, 1]),
``DAFTWorldModel.infer`` gives each scene's theta and interaction edges from its own trajectory; on a fourth
split of 2 to 3 objects, from the ``FEW`` trajectories of each scene together (step 4 adapts from a few):

- interaction-edge F1 of the posterior edges against the true contacts, pooled over pairs and steps (beside it
  the prior's F1, on the observed states, and the all-ones graph's, the score of no inference);
- SHD of the class templates (step 1's, frozen since: a parent step 1 missed is one that theta or the
  interactions may stand in for), per class;
- SHD of the learned interaction pattern graphs against the true ones (all ordered class pairs);
- SHD of the learned theta masks (theta -> attribute edges of the class templates) against the true ones;
- |correlation| of the inferred theta with the true one within each class (its sign and scale are not
  identifiable, and each class fixes its own), averaged over the classes. Beside it, the same score of a
  linear least-squares read-out of theta from each object's trajectory statistics, fitted per class on the
  training file with the true theta: a reference for how much of theta one trajectory reveals (with ``FEW``
  trajectories, the read-out of their mean statistics).

Step 2.2 trains on its own file of ``--episodes3`` episodes (600) in scenes of ``--scene-episodes`` (2), each
window's theta inferred from another episode of its scene (``SymbolicTrajectoryData(theta_context=True)``), its
edge effects scored under the masks' probabilities (``--effect-masks expected``). The earlier defaults, step 2.2
on the step-2.1 file with hard masks for 2000 steps: ``--episodes3 300 --scene-episodes 1 --effect-masks hard
--steps3 2000``.

Prints a markdown table and writes ``results_<seeds>.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch
from einops import rearrange
from worldmodel_recovery import trained

from worldmodel.api import DAFTWorldModel
from worldmodel.datamodule import SymbolicTrajectoryData
from worldmodel.figure import save_edges_over_time
from worldmodel.interactions import transition_pairs
from worldmodel.metrics import graphs_recovery, interaction_f1, structural_hamming_distance, theta_correlation
from worldmodel.synthetic import SyntheticWorld, write_hdf5
from worldmodel.training import ActionBindingLearning, ClassLearning
from worldmodel.training_interactions import EDGE_ESTIMATORS, EFFECT_MASKS, PRIOR_FITS, InteractionLearning, edge_scores

CLASSES, ATTRIBUTES, STEPS = 2, 4, 20  # per world; steps per episode
WINDOW3, BATCH3 = 8, 64  # step 2.2's training windows: steps per window, windows per batch
UNSEEN_THETA = (1.0, 1.5)  # |theta| of the held-out split with unseen parameter values
FEW = 3  # trajectories per scene of the held-out split that infer reads together


def episodes_per_scene(split: str) -> int:
    """Trajectories per scene of a file written by ``make_world``: ``FEW`` for ``test_few``, else one."""
    return FEW if split == "test_few" else 1


def pattern_shd(model: DAFTWorldModel, world: SyntheticWorld) -> int:
    """Edges that differ between the learned and true interaction patterns, over every ordered class pair."""
    def dense(graphs) -> np.ndarray:
        out = np.zeros((CLASSES, CLASSES, ATTRIBUTES, ATTRIBUTES), bool)
        names = list(world.class_names)
        for g in graphs.interaction_patterns:
            out[names.index(g.target_class), names.index(g.source_class)] = g.state
        return out
    return structural_hamming_distance(dense(model.graphs()), dense(world.graphs()))


def theta_mask_shd(model: DAFTWorldModel, world: SyntheticWorld) -> int:
    """Theta edges that differ between the learned and true class templates, over every class."""
    learned, true = model.graphs().class_templates, world.graphs().class_templates
    return sum(structural_hamming_distance(a.theta, b.theta) for a, b in zip(learned, true, strict=True))


def by_episode(arrays: dict[str, np.ndarray], episodes: int, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The generator's flat per-frame ``arrays`` of ``keys``, split into ``episodes`` equal episodes (E, T + 1, ...)."""
    return {key: rearrange(arrays[key], "(e t) ... -> e t ...", e=episodes) for key in keys}


def by_scene(arrays: dict[str, np.ndarray], scenes: int, per_scene: int, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``by_episode`` grouped into scenes of ``per_scene`` consecutive episodes: (scenes, per_scene, T + 1, ...)."""
    return {key: rearrange(value, "(e n) ... -> e n ...", n=per_scene)
            for key, value in by_episode(arrays, scenes * per_scene, keys).items()}


def scene_scores(model: DAFTWorldModel, arrays: dict[str, np.ndarray], scenes: int, per_scene: int = 1) -> dict[str, float]:
    """Infer every held-out scene from its ``per_scene`` trajectories; edge F1 and theta correlation against the truth."""
    per = by_scene(arrays, scenes, per_scene, ("objects", "valid", "contacts", "theta", "classes"))
    thetas, truths, classes, edges, contacts, masks = [], [], [], [], [], []
    for e in range(scenes):
        valid = torch.from_numpy(per["valid"][e])  # (N, T + 1, K)
        found = model.infer(torch.from_numpy(per["objects"][e]), torch.from_numpy(per["classes"][e, 0, 0]), valid)
        present = valid[0, 0]
        thetas.append(found.theta[present, 0])
        truths.append(torch.from_numpy(per["theta"][e, 0, 0])[present])
        classes.append(torch.from_numpy(per["classes"][e, 0, 0])[present])
        edges.append(found.edges)
        contacts.append(torch.from_numpy(per["contacts"][e, :, :-1]))
        masks.append(transition_pairs(valid))
    contacts, masks = torch.cat(contacts), torch.cat(masks)
    f1 = interaction_f1(torch.cat(edges), contacts, masks)
    per_class = theta_correlation(torch.cat(thetas).numpy(), torch.cat(truths).numpy(), torch.cat(classes).numpy())
    return {"edge_f1": float(f1), "edge_f1_all_ones": float(interaction_f1(masks, contacts, masks)),
            "theta_corr": float(np.nanmean(list(per_class.values()))), "theta_corr_per_class": per_class}


def trajectory_features(objects: np.ndarray) -> np.ndarray:
    """Trajectories (..., T + 1, K, n) -> per-object features (..., K, F): the means over time of
    ``[s, s' - s, tanh s]``, the standard deviations of ``[s, tanh s]``, and a bias."""
    s, after = objects[..., :-1, :, :], objects[..., 1:, :, :]
    bias = np.ones((*objects.shape[:-3], objects.shape[-2], 1))
    return np.concatenate([np.concatenate([s, after - s, np.tanh(s)], -1).mean(-3),
                           np.concatenate([s, np.tanh(s)], -1).std(-3), bias], -1)


def linear_reference(train: tuple[np.ndarray, ...], test: tuple[np.ndarray, ...]) -> dict[int, float]:
    """Per-class correlation (``theta_correlation``) on ``test`` of a least-squares read-out fitted on ``train``;
    each is ``(features (n, F), true parameter (n,), class (n,))`` of the present objects."""
    (x, y, c), (x_test, y_test, c_test) = train, test
    predicted = np.zeros_like(y_test)
    for k in np.unique(c_test):
        weights = np.linalg.lstsq(x[c == k], y[c == k], rcond=None)[0]
        predicted[c_test == k] = x_test[c_test == k] @ weights
    return theta_correlation(predicted, y_test, c_test)


def trajectory_statistics(
    arrays: dict[str, np.ndarray], scenes: int, per_scene: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(trajectory_features (n, F), true theta (n,), class (n,))`` of the present objects of equal scenes, the
    features averaged over each scene's ``per_scene`` trajectories."""
    per = by_scene(arrays, scenes, per_scene, ("objects", "valid", "theta", "classes"))
    present = per["valid"][:, 0, 0]
    return (trajectory_features(per["objects"]).mean(1)[present], per["theta"][:, 0, 0][present],
            per["classes"][:, 0, 0][present])


def training_statistics(train_file: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``trajectory_statistics`` of a training file written by ``make_world``."""
    with h5py.File(train_file, "r") as f:
        train = {k: f[k][()] for k in ("objects", "valid", "theta", "classes")}
    return trajectory_statistics(train, len(train["objects"]) // (STEPS + 1))


def edge_picture(model: DAFTWorldModel, arrays: dict[str, np.ndarray], episodes: int, path: Path) -> None:
    """The inferred edges over time of the held-out episode with the most objects and contacts, as a PNG."""
    per_episode = by_episode(arrays, episodes, ("objects", "valid", "contacts", "classes"))
    e = int(np.argmax([per_episode["valid"][e, 0].sum() * 1000 + per_episode["contacts"][e].sum() for e in range(episodes)]))
    valid = torch.from_numpy(per_episode["valid"][e])
    found = model.infer(torch.from_numpy(per_episode["objects"][e])[None], torch.from_numpy(per_episode["classes"][e, 0]), valid[None])
    save_edges_over_time(per_episode["objects"][e, :-1, :, :2], found.edges[0].bool().numpy(),
                         per_episode["contacts"][e, :-1], per_episode["valid"][e, :-1], path)


def prior_f1(ckpt: Path, test: str) -> float:
    """Interaction-edge F1 of the prior (causal, on the observed states) on a held-out file."""
    module = InteractionLearning.load_from_checkpoint(ckpt, weights_only=True).eval()
    data = SymbolicTrajectoryData(test, window=STEPS, batch_size=1024, val_fraction=0.0, contacts=True, test_path=test)
    batch = next(iter(data.test_dataloader()))
    states, _ = module.prepare(batch)
    with torch.no_grad():
        encoding = module.core.encode_edges(states, batch.classes, batch.valid)
    return float(edge_scores(encoding, batch.contacts)["edge_f1_prior"])


def make_world(
    seed: int, out: Path, episodes: int, test_episodes: int, scene_episodes: int = 1, episodes3: int | None = None
) -> tuple[SyntheticWorld, dict, dict]:
    """The seed's world and its files (written once): ``(world, paths, held-out arrays)``; training files of 2 to 3
    objects, held out ``test`` (2 to 3 objects, new scenes), ``test4`` (4 objects, a count never trained on),
    ``test_theta`` (2 to 3 objects whose |theta| is in [1, 1.5], values never trained on: training draws [-1, 1])
    and ``test_few`` (2 to 3 objects, ``FEW`` episodes per scene). ``paths["step22"]`` is step 2.2's training
    file: ``multi`` itself, or with ``scene_episodes > 1`` or ``episodes3`` other than ``episodes`` a file of
    ``episodes3`` episodes in scenes of ``scene_episodes``."""
    out.mkdir(parents=True, exist_ok=True)
    world = SyntheticWorld.sample(seed, num_classes=CLASSES, num_attributes=ATTRIBUTES, theta=True, interactions=True)
    # name: (objects, data seed, theta range, episodes, episodes per scene)
    specs = {"single": (1, 1000, None, episodes, 1), "multi": ((2, 3), 2000, None, episodes, 1),
             "test": ((2, 3), 3000, None, test_episodes, 1), "test4": (4, 4000, None, test_episodes, 1),
             "test_theta": ((2, 3), 5000, UNSEEN_THETA, test_episodes, 1),
             "test_few": ((2, 3), 6000, None, test_episodes * FEW, FEW)}
    episodes3 = episodes if episodes3 is None else episodes3
    scenes = f"multi_{episodes3}_scenes{scene_episodes}"  # named by its size, so that --resume never reads another
    if (episodes3, scene_episodes) != (episodes, 1):
        specs[scenes] = ((2, 3), 2000, None, episodes3, scene_episodes)
    files, test_arrays = {}, {}
    for name, (objects, data_seed, theta_range, count, per_scene) in specs.items():
        arrays = world.generate(count, STEPS, objects, data_seed + seed, max_objects=4 if name == "test4" else 3,
                                theta_range=theta_range, episodes_per_scene=per_scene)
        files[name] = str(out / f"{name}.h5")
        if name.startswith("test"):
            test_arrays[name] = arrays
        if not Path(files[name]).exists():
            write_hdf5(files[name], world, arrays, data_seed + seed)
    files["step22"] = files.get(scenes, files["multi"])
    return world, files, test_arrays


def add_step1_arguments(parser: argparse.ArgumentParser) -> None:
    """The step-1 and step-2.1 options, shared with ``worldmodel_comparison.py``."""
    parser.add_argument("--steps1", type=int, default=2000, help="optimiser steps of step 1")
    parser.add_argument("--steps2", type=int, default=500, help="optimiser steps of step 2.1")
    parser.add_argument("--sparsity1", type=float, default=0.005, help="step-1 mask sparsity weight (as worldmodel_recovery.py)")
    parser.add_argument("--warmup1", type=int, default=1500, help="step-1 sparsity warm-up steps (as worldmodel_recovery.py)")
    parser.add_argument("--residual", action="store_true", help="predictors output each attribute's change (ClassLearning)")


def add_step22_arguments(parser: argparse.ArgumentParser) -> None:
    """Step 2.2's data, effect masks and length, shared with ``worldmodel_comparison.py``."""
    parser.add_argument("--episodes3", type=int, default=600, help="training episodes of step 2.2 (in scenes of --scene-episodes)")
    parser.add_argument("--scene-episodes", type=int, default=2,
                        help="episodes per scene of step 2.2's file; above 1, theta from another episode of the scene (theta_context)")
    parser.add_argument("--effect-masks", choices=EFFECT_MASKS, default="expected", help="masks the edge effects are scored under (InteractionLearning)")
    parser.add_argument("--steps3", type=int, default=3000, help="optimiser steps of step 2.2")


def class_learning(data_spec: dict, args: argparse.Namespace, **switches) -> ClassLearning:
    """A step-1 module with the sparsity options of ``add_step1_arguments``."""
    return ClassLearning(data_spec, sparsity_weight=args.sparsity1, sparsity_warmup=args.warmup1, residual=args.residual, **switches)


def run_seed(seed: int, args: argparse.Namespace) -> dict:
    out = args.out / f"seed{seed}"
    world, files, test_arrays = make_world(seed, out, args.episodes, args.test_episodes, args.scene_episodes, args.episodes3)
    data1 = SymbolicTrajectoryData(files["single"], window=1, batch_size=256, val_fraction=0.0)
    ckpt1 = trained(lambda: class_learning(data1.data_spec, args), data1, args.steps1, out / "step1", seed, args.resume)
    data2 = SymbolicTrajectoryData(files["multi"], window=1, batch_size=256, val_fraction=0.0)
    ckpt2 = trained(lambda: ActionBindingLearning(data2.data_spec, str(ckpt1)), data2, args.steps2, out / "step2", seed, args.resume)
    data3 = SymbolicTrajectoryData(files["step22"], window=args.window3, batch_size=args.batch3,
                                   val_fraction=0.0, theta_context=args.scene_episodes > 1)
    options = {"edge_estimator": args.edge_estimator, "edge_weight": args.edge_weight, "mask_lr": args.mask_lr,
               "sparsity_weight": args.sparsity_weight, "theta_kl_weight": args.theta_kl_weight,
               "held_out_theta": not args.whole_window_theta, "prior_fit": args.prior_fit,
               "edge_warmup": args.edge_warmup, "effect_masks": args.effect_masks}
    ckpt3 = trained(lambda: InteractionLearning(data3.data_spec, str(ckpt2), **options),
                    data3, args.steps3, out / f"step22_{args.edge_estimator}", seed, args.resume)
    model = DAFTWorldModel.load(ckpt3)
    model.graphs().save(out / "learned_graphs.json")
    edge_picture(model, test_arrays["test"], args.test_episodes, out / "edges_over_time.png")
    templates = graphs_recovery(model.graphs(), world.graphs())  # without theta: learned in step 1, frozen since
    result = {"seed": seed, "template_shd": [r["shd"] for r in templates.values()],
              "pattern_shd": pattern_shd(model, world), "theta_mask_shd": theta_mask_shd(model, world),
              "prior_f1": prior_f1(ckpt3, files["test"])}
    train = training_statistics(files["multi"])
    for name, arrays in test_arrays.items():
        per_scene = episodes_per_scene(name)
        result[name] = scene_scores(model, arrays, args.test_episodes, per_scene)
        test = trajectory_statistics(arrays, args.test_episodes, per_scene)
        result[name]["theta_corr_linear_reference"] = linear_reference(train, test)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmarks/interactions"))
    parser.add_argument("--episodes", type=int, default=300, help="training episodes of steps 1 and 2.1 (one file each)")
    parser.add_argument("--test-episodes", type=int, default=60)
    add_step1_arguments(parser)
    add_step22_arguments(parser)
    parser.add_argument("--window3", type=int, default=WINDOW3, help="steps per training window of step 2.2")
    parser.add_argument("--batch3", type=int, default=BATCH3, help="windows per batch of step 2.2")
    parser.add_argument("--edge-estimator", choices=EDGE_ESTIMATORS, default="counterfactual")
    parser.add_argument("--edge-weight", type=float, default=0.03)
    parser.add_argument("--edge-warmup", type=int, default=300, help="steps of random edges before the posterior's (InteractionLearning)")
    parser.add_argument("--prior-fit", choices=PRIOR_FITS, default="posterior", help="how the counterfactual prior learns (InteractionLearning)")
    parser.add_argument("--mask-lr", type=float, default=3e-3, help="learning rate of the pattern and theta masks")
    parser.add_argument("--sparsity-weight", type=float, default=0.005, help="price of a pattern or theta mask edge")
    parser.add_argument("--theta-kl-weight", type=float, default=0.0, help="weight of the latent parameter KL")
    parser.add_argument("--whole-window-theta", action="store_true", help="theta pooled over the whole window in training (the earlier estimator)")
    parser.add_argument("--resume", action="store_true", help="reuse the checkpoints already in --out, continuing those a kill left unfinished")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("| seed | template SHD per class | pattern SHD | theta mask SHD | edge F1 (posterior / prior / all ones) | theta corr per class (linear"
          " reference) | 4 objects: edge F1 / all ones | 4 objects: theta corr per class (linear reference) |"
          " unseen theta: edge F1 | unseen theta: theta corr per class (linear reference) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    results = []
    for seed in args.seeds:
        r = run_seed(seed, args)
        results.append(r)
        corr = {name: " / ".join(f"{v:.2f}" for v in r[name]["theta_corr_per_class"].values())
                + " (" + " / ".join(f"{v:.2f}" for v in r[name]["theta_corr_linear_reference"].values()) + ")"
                for name in ("test", "test4", "test_theta")}
        print(f"| {seed} | {' / '.join(map(str, r['template_shd']))} | {r['pattern_shd']} | {r['theta_mask_shd']} | {r['test']['edge_f1']:.3f} / {r['prior_f1']:.3f} / "
              f"{r['test']['edge_f1_all_ones']:.3f} | {corr['test']} | {r['test4']['edge_f1']:.3f} / "
              f"{r['test4']['edge_f1_all_ones']:.3f} | {corr['test4']} | {r['test_theta']['edge_f1']:.3f} | "
              f"{corr['test_theta']} |", flush=True)
    print(f"\ntheta corr per class (linear reference) and edge F1 from {FEW} trajectories per scene (2 to 3 objects):")
    for r in results:
        few = r["test_few"]
        print(f"seed {r['seed']}: " + " / ".join(f"{v:.2f}" for v in few["theta_corr_per_class"].values()) + " ("
              + " / ".join(f"{v:.2f}" for v in few["theta_corr_linear_reference"].values()) + f"), edge F1 {few['edge_f1']:.3f}")
    exact = sum(r["pattern_shd"] == 0 for r in results)
    print(f"\npatterns exact (SHD 0): {exact} of {len(results)} seeds")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"results_{'_'.join(map(str, args.seeds))}.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
