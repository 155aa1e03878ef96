"""Step 2.2 on a simulator's scenes, symbolic mode: interaction edges against the simulator's contacts, theta
against the hidden masses (and frictions).

    python benchmarks/worldmodel_scene_interactions.py --single S.h5 --multi M.h5 --test T.h5 \\
        --attributes x y z colour --hidden mass --seeds 0 [--out outputs/benchmarks/scene_interactions]

Per seed: step 1 on the single-object file and step 2.1 on the multi-object file (``worldmodel_recovery.chain``)
on ``--attributes`` only, so that the hidden attributes can reach the model only as its latent parameters theta;
then step 2.2 on the multi-object file. On every held-out episode, ``DAFTWorldModel.infer`` gives theta and the
interaction edges from that episode alone:

- interaction-edge F1 of the posterior edges against the file's ``contacts``, pooled over pairs and steps, and
  the all-ones graph's (every pair that exists interacts);
- per hidden attribute, the correlation of theta with it within each class (``theta_correlation``), and beside
  it the linear reference of ``worldmodel_interactions.py`` (a least-squares read-out from the observed
  attributes' trajectory statistics, fitted on the multi-object file with the true values).

Prints a markdown table and writes ``results_<seeds>.json``; ``--resume`` reuses the step-1, step-2.1 and step-2.2
checkpoints already in ``--out`` and continues those a kill left unfinished.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch
from worldmodel_interactions import linear_reference, trajectory_features
from worldmodel_recovery import chain, trained

from worldmodel.api import DAFTWorldModel
from worldmodel.datamodule import SymbolicTrajectoryData
from worldmodel.interactions import transition_pairs
from worldmodel.metrics import interaction_f1, theta_correlation
from worldmodel.training_interactions import InteractionLearning


def episodes(path: str, attributes: list[str], hidden: list[str]) -> list[dict[str, np.ndarray]]:
    """The file's episodes: observed ``objects`` (T + 1, K, n), ``hidden`` (K, h) at the first frame, ``valid``
    (T + 1, K), ``classes`` (K,) and ``contacts`` (T, K, K) of each transition."""
    with h5py.File(path, "r") as f:
        names = json.loads(f.attrs["attribute_names"])
        missing = [a for a in attributes + hidden if a not in names]
        if missing:
            raise ValueError(f"{path} has no attribute {missing}; it has {names}")
        objects, valid, classes, contacts = (f[k][()] for k in ("objects", "valid", "classes", "contacts"))
        ends = f["episode_ends"][()]
    observed, secret = [names.index(a) for a in attributes], [names.index(a) for a in hidden]
    return [{"objects": objects[a:b][..., observed], "hidden": objects[a][:, secret], "valid": valid[a:b],
             "classes": classes[a], "contacts": contacts[a : b - 1]}
            for a, b in zip(np.concatenate([[0], ends[:-1]]), ends)]


def present(eps: list[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(trajectory_features (n, F), hidden values (n, h), class (n,))`` of the objects present at the start."""
    rows = [(trajectory_features(e["objects"])[e["valid"][0]], e["hidden"][e["valid"][0]], e["classes"][e["valid"][0]])
            for e in eps]
    return tuple(np.concatenate(parts) for parts in zip(*rows))


def scores(model: DAFTWorldModel, eps: list[dict[str, np.ndarray]], train: list[dict[str, np.ndarray]],
           hidden: list[str]) -> dict:
    thetas, edges, contacts, masks = [], [], [], []
    for e in eps:
        valid = torch.from_numpy(e["valid"])
        found = model.infer(torch.from_numpy(e["objects"])[None], torch.from_numpy(e["classes"]), valid[None])
        thetas.append(found.theta[valid[0]].numpy())
        edges.append(found.edges[0].flatten())
        contacts.append(torch.from_numpy(e["contacts"]).flatten())
        masks.append(transition_pairs(valid[None])[0].flatten())
    edges, contacts, masks = torch.cat(edges), torch.cat(contacts), torch.cat(masks)
    features, truth, classes = present(eps)
    train_features, train_truth, train_classes = present(train)
    theta = np.concatenate(thetas)
    return {"edge_f1": float(interaction_f1(edges, contacts, masks)),
            "edge_f1_all_ones": float(interaction_f1(masks, contacts, masks)),
            "theta_corr": {name: theta_correlation(theta, truth[:, i], classes) for i, name in enumerate(hidden)},
            "linear_reference": {name: linear_reference((train_features, train_truth[:, i], train_classes),
                                                        (features, truth[:, i], classes))
                                 for i, name in enumerate(hidden)}}


def run_seed(seed: int, args: argparse.Namespace) -> dict:
    out = args.out / f"seed{seed}"
    step1_options = {"sparsity_weight": args.sparsity, "sparsity_warmup": args.warmup}
    ckpt2, step21 = chain(args.single, args.multi, args.test, out, seed, args.steps1, args.steps2, {"attributes": args.attributes},
                          step1_options, window=args.eval_window, resume=args.resume)
    data = SymbolicTrajectoryData(args.multi, window=args.window, batch_size=64, attributes=args.attributes,
                                  val_fraction=0.0)
    ckpt3 = trained(lambda: InteractionLearning(data.data_spec, str(ckpt2), theta_dim=args.theta_dim), data, args.steps3,
                    out / "step22", seed, args.resume)
    model = DAFTWorldModel.load(ckpt3)
    model.graphs().save(out / "learned_graphs.json")
    test, train = episodes(args.test, args.attributes, args.hidden), episodes(args.multi, args.attributes, args.hidden)
    return {"seed": seed, "binding_acc": step21["binding_acc"], **scores(model, test, train, args.hidden)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--single", required=True, help="single-object trajectory file (step 1)")
    parser.add_argument("--multi", required=True, help="multi-object trajectory file (steps 2.1 and 2.2)")
    parser.add_argument("--test", required=True, help="held-out multi-object file")
    parser.add_argument("--attributes", nargs="+", required=True, help="the attributes the model observes")
    parser.add_argument("--hidden", nargs="+", required=True, help="attributes to compare theta with (not observed)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmarks/scene_interactions"))
    parser.add_argument("--steps1", type=int, default=1500)
    parser.add_argument("--steps2", type=int, default=1500)
    parser.add_argument("--steps3", type=int, default=1500)
    parser.add_argument("--sparsity", type=float, default=0.005, help="step-1 mask sparsity weight")
    parser.add_argument("--warmup", type=int, default=1500, help="sparsity warm-up steps of step 1")
    parser.add_argument("--window", type=int, default=8, help="training window of step 2.2")
    parser.add_argument("--eval-window", type=int, default=10, help="open-loop steps of the step-2.1 evaluation")
    parser.add_argument("--theta-dim", type=int, default=1)
    parser.add_argument("--resume", action="store_true", help="reuse the checkpoints already in --out, continuing those a kill left unfinished")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    if set(args.attributes) & set(args.hidden):
        parser.error(f"an attribute cannot be both observed and hidden: {sorted(set(args.attributes) & set(args.hidden))}")
    torch.set_num_threads(args.threads)
    results = [run_seed(seed, args) for seed in args.seeds]
    print("| seed | binding acc | edge F1 / all ones | " + " | ".join(f"theta vs {h} per class (linear reference)" for h in args.hidden)
          + " |\n|---|---|---|" + "---|" * len(args.hidden))
    for r in results:
        cells = [" / ".join(f"{v:.2f}" for v in r["theta_corr"][h].values()) + " ("
                 + " / ".join(f"{v:.2f}" for v in r["linear_reference"][h].values()) + ")" for h in args.hidden]
        print(f"| {r['seed']} | {r['binding_acc']:.3f} | {r['edge_f1']:.3f} / {r['edge_f1_all_ones']:.3f} | " + " | ".join(cells) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"results_{'_'.join(map(str, args.seeds))}.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
