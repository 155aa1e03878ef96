"""Step 2.2 recovery on synthetic ground truth: interaction edges, interaction patterns and latent parameters.

    daft-bench worldmodel interactions --seeds 0 1 2 3 4 [--out outputs/bench/worldmodel_interactions]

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
edge effects scored under the masks' probabilities (``--effect-masks expected``); steps 1 and 2.1 follow the
synthetic configs (``worldmodel.training.pipeline``) with this benchmark's step counts, 2000 and 500.

One row per seed and held-out split; every seed's files, checkpoints, ``learned_graphs.json`` and
``edges_over_time.png`` go to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np
import torch

from worldmodel.api import DAFTWorldModel
from worldmodel.evaluation import (
    ATTRIBUTES,
    BATCH3,
    CLASSES,
    STEPS,
    WINDOW3,
    by_episode,
    by_scene,
    episodes_per_scene,
    linear_reference,
    make_world,
    trajectory_features,
)
from worldmodel.metrics import (
    graphs_recovery,
    interaction_f1,
    structural_hamming_distance,
    theta_correlation,
)
from worldmodel.nn.interactions import transition_pairs
from worldmodel.synthetic import SyntheticWorld
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.interactions import (
    EDGE_ESTIMATORS,
    PRIOR_FITS,
    InteractionLearning,
    edge_scores,
)
from worldmodel.training.pipeline import (
    StepRecipe,
    add_chain_arguments,
    add_step22_arguments,
    chain_recipes,
    read_chain,
    steps_1_21,
    trained,
)
from worldmodel.views.figure import save_edges_over_time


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
    states, actions = module.prepare(batch)
    with torch.no_grad():
        encoding = module.core.encode_edges(states, batch.classes, batch.valid, actions)
    return float(edge_scores(encoding, batch.contacts)["edge_f1_prior"])


def run_seed(seed: int, args: argparse.Namespace) -> dict:
    out = args.out / f"seed{seed}"
    world, files, test_arrays = make_world(seed, out, args.episodes, args.test_episodes, args.scene_episodes, args.episodes3)
    step1, step21 = chain_recipes(args, *read_chain("synthetic_step1.yaml", "synthetic_step21.yaml"))
    _, ckpt2 = steps_1_21(files["single"], files["multi"], out, seed, step1, step21, resume=args.resume)
    options = {"edge_estimator": args.edge_estimator, "edge_weight": args.edge_weight, "mask_lr": args.mask_lr,
               "sparsity_weight": args.sparsity_weight, "theta_kl_weight": args.theta_kl_weight,
               "held_out_theta": not args.whole_window_theta, "prior_fit": args.prior_fit,
               "edge_warmup": args.edge_warmup, "effect_masks": args.effect_masks}
    step22 = StepRecipe.read("synthetic_step22.yaml").replace(args.steps3, **options)
    data3 = step22.datamodule(files["step22"], window=args.window3, batch_size=args.batch3, theta_context=args.scene_episodes > 1)
    ckpt3 = trained(lambda: step22.make(data3.data_spec, ckpt2), data3, step22.steps, out / f"step22_{args.edge_estimator}",
                    seed, args.resume)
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=300, help="training episodes of steps 1 and 2.1 (one file each)")
    parser.add_argument("--test-episodes", type=int, default=60)
    add_chain_arguments(parser)
    parser.set_defaults(steps1=2000, steps2=500)  # this benchmark's smaller worlds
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


def seed_rows(r: dict) -> list[dict]:
    """One row per held-out split; theta correlations per class, the linear reference's beside them."""
    rows = []
    for split in ("test", "test4", "test_theta", "test_few"):
        scores = r[split]
        row = {"seed": r["seed"], "split": split, "template_shd": " / ".join(map(str, r["template_shd"])),
               "pattern_shd": r["pattern_shd"], "theta_mask_shd": r["theta_mask_shd"],
               "edge_f1": scores["edge_f1"], "prior_f1": r["prior_f1"] if split == "test" else None,
               "edge_f1_all_ones": scores["edge_f1_all_ones"]}
        for c, value in scores["theta_corr_per_class"].items():
            row[f"theta_corr_{c}"] = value
            row[f"linear_reference_{c}"] = scores["theta_corr_linear_reference"][c]
        rows.append(row)
    return rows


def run(args: argparse.Namespace) -> list[dict]:
    rows = []
    for seed in args.seeds:
        r = run_seed(seed, args)
        rows += seed_rows(r)
        print(f"seed {seed}: pattern SHD {r['pattern_shd']}, edge F1 {r['test']['edge_f1']:.3f}", flush=True)
    return rows
