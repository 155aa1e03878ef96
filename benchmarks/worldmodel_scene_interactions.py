"""Step 2.2 on a simulator's scenes, symbolic or pixel mode: interaction edges against the simulator's contacts,
theta against the hidden masses (and frictions), and the open-loop error of DAFT, its ablations and two baselines.

    daft-bench worldmodel scenes --single S.h5 --multi M.h5 --test T.h5 [T2.h5 ...] \\
        --attributes x y z colour --hidden mass --seeds 0 [--out outputs/bench/worldmodel_scenes]
    daft-bench worldmodel scenes --features slots --single ES.h5 --multi EM.h5 --test ET.h5 \\
        --hidden mass friction --theta-dim 2      # pixel mode, on files written by `daft-perception encode`

Per seed: step 1 on the single-object file and step 2.1 on the multi-object file (``worldmodel_recovery.chain``)
on ``--attributes`` only, so that the hidden attributes can reach the model only as its latent parameters theta
(pixel mode: on the slots ``--features``, each slot an object, the ground truth following the object it was
matched to); then step 2.2 on the multi-object file. On every episode of each ``--test`` file,
``DAFTWorldModel.infer`` gives theta and the interaction edges from that episode alone:

- interaction-edge F1 of the posterior edges against the file's ``contacts``, pooled over pairs and steps, and
  the all-ones graph's (every pair that exists interacts);
- per hidden attribute, the correlation of theta with it within each class (``theta_correlation``), and beside
  it the linear reference of ``daft-bench worldmodel interactions`` (a least-squares read-out from the observed
  attributes' trajectory statistics, fitted on the multi-object file with the true values).

Prediction (``--models``): the models of ``daft-bench worldmodel comparison`` trained on the same files (the step-2.2
ablations on the same step 2.1, "no class templates" from its own step 1, the GNN and MLP baselines on the
multi-object file for as many steps as steps 2.1 and 2.2 together), and the step-2.1 model (no interactions).
Each sees the first ``--context`` steps of a test episode (step-2.2 models infer theta from them) and predicts the
next ``--horizon`` states open loop; the error is that of the last state in the multi-object file's standard
deviations, beside that of predicting no change, in all and per attribute.

Rows: per seed and test file, one of the recovery scores (theta correlations per hidden attribute and class,
``theta_vs_observed`` the correlation of theta with each observed attribute's mean) and one per model of the
open-loop errors, in all and per attribute. ``--resume`` reuses the checkpoints already in ``--out`` and continues
those a kill left unfinished.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch

from benchmarks.cli import BenchmarkError
from data.datasets import open_checked
from data.datasets.features import MATCHED_OBJECTS
from data.datasets.schema import EPISODE_ENDS
from worldmodel.api import DAFTWorldModel
from worldmodel.evaluation import (
    ABLATIONS,
    attribute_errors,
    linear_reference,
    predicted_state,
    trajectory_features,
)
from worldmodel.metrics import interaction_f1, theta_correlation
from worldmodel.nn.interactions import transition_pairs
from worldmodel.spec import DataSpec
from worldmodel.training.datamodule import SymbolicTrajectoryData, read_arrays
from worldmodel.training.interactions import EFFECT_MASKS
from worldmodel.training.modules import BaselineLearning
from worldmodel.training.pipeline import (
    StepRecipe,
    add_chain_arguments,
    chain,
    chain_recipes,
    read_chain,
    trained,
)

STEP21 = "step 2.1 (no interactions)"
MODELS = (*(name for name in ABLATIONS if name != "DAFT"), "no class templates", "GNN baseline", "MLP baseline")  # besides DAFT and step 2.1
EPISODE_KEYS = ("objects", "valid", "classes", "actions", "contacts", "hidden")


def hidden_values(f: h5py.File, hidden: list[str], slots: bool) -> torch.Tensor:
    """The hidden attributes (N, K, h) of each object, or in pixel mode of the object each slot was matched to
    (NaN for a slot matched to none)."""
    names = json.loads(f.attrs["attribute_names"])
    missing = [a for a in hidden if a not in names]
    if missing:
        raise ValueError(f"{f.filename} has no attribute {missing}; it has {names}")
    values = torch.from_numpy(f["objects"][()][..., [names.index(a) for a in hidden]])  # (N, O, h)
    if not slots:
        return values
    matched = torch.from_numpy(f[MATCHED_OBJECTS][()])  # (N, K)
    gathered = torch.gather(values, 1, matched.clamp_min(0)[..., None].expand(-1, -1, len(hidden)))
    return torch.where((matched >= 0)[..., None], gathered, torch.nan)


def episodes(path: str, data_options: dict, hidden: list[str]) -> list[dict[str, torch.Tensor]]:
    """The file's episodes as the model reads them, each a dict of ``EPISODE_KEYS`` per frame (T + 1, ...):
    ``objects`` (T + 1, K, S), ``valid``, ``classes`` (T + 1, K), ``actions``, ``contacts`` (T + 1, K, K) and
    ``hidden`` (T + 1, K, h); the last frame's action and contacts belong to no transition."""
    features_key = data_options.get("features_key")
    arrays, _, _ = read_arrays(path, data_options.get("attributes"), features_key, data_options.get("attribute_dim"),
                               contacts=True)
    with open_checked(path) as f:
        arrays["hidden"] = hidden_values(f, hidden, features_key is not None)
        ends = f[EPISODE_ENDS][()]
    return [{key: arrays[key][a:b] for key in EPISODE_KEYS} for a, b in zip(np.concatenate([[0], ends[:-1]]), ends)]


def known(e: dict[str, torch.Tensor]) -> torch.Tensor:
    """(K,) the objects present at an episode's start whose hidden values are known (pixel mode: matched slots)."""
    return e["valid"][0] & e["hidden"][0].isfinite().all(-1)


def present(eps: list[dict[str, torch.Tensor]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(trajectory_features (n, F), hidden values (n, h), class (n,))`` of the ``known`` objects."""
    rows = [(trajectory_features(e["objects"].numpy())[known(e)], e["hidden"][0][known(e)].numpy(),
             e["classes"][0][known(e)].numpy()) for e in eps]
    return tuple(np.concatenate(parts) for parts in zip(*rows))


def recovery(model: DAFTWorldModel, eps: list[dict[str, torch.Tensor]], train: list[dict[str, torch.Tensor]],
             hidden: list[str], observed: list[str] | None) -> dict:
    """Edge F1 against the contacts and theta correlation with the hidden values, each episode its own scene; in
    symbolic mode also theta's correlation with the ``observed`` attributes' means over the episode, which shows
    theta standing in for an observed attribute (the stacking height did, while step 1 gave it no parent)."""
    observed = observed or []
    thetas, edges, contacts, masks = [], [], [], []
    for e in eps:
        first = e["valid"].to(torch.int64).argmax(0)  # (K,) a slot's first present frame (pixel mode: slots come and go)
        found = model.infer(e["objects"][None], e["classes"].gather(0, first[None])[0], e["valid"][None],
                            e["actions"][None, :-1])  # an episode's last row starts no step
        thetas.append(found.theta[known(e)].numpy())
        edges.append(found.edges[0].flatten())
        contacts.append(e["contacts"][:-1].flatten())
        masks.append(transition_pairs(e["valid"][None])[0].flatten())
    edges, contacts, masks = torch.cat(edges), torch.cat(contacts), torch.cat(masks)
    features, truth, classes = present(eps)
    train_features, train_truth, train_classes = present(train)
    theta = np.concatenate(thetas)
    means = features[:, : len(observed)]  # trajectory_features starts with each number's mean over time
    return {"edge_f1": float(interaction_f1(edges, contacts, masks)),
            "edge_f1_all_ones": float(interaction_f1(masks, contacts, masks)),
            "theta_corr": {name: theta_correlation(theta, truth[:, i], classes) for i, name in enumerate(hidden)},
            "linear_reference": {name: linear_reference((train_features, train_truth[:, i], train_classes),
                                                        (features, truth[:, i], classes))
                                 for i, name in enumerate(hidden)},
            "theta_vs_observed": {name: theta_correlation(theta, means[:, i], classes) for i, name in enumerate(observed)}}


def stacked(eps: list[dict[str, torch.Tensor]], length: int) -> dict[str, torch.Tensor]:
    """The first ``length`` frames of every episode that has them, stacked (E, length, ...)."""
    long = [e for e in eps if len(e["objects"]) >= length]
    return {key: torch.stack([e[key][:length] for e in long]) for key in EPISODE_KEYS}


def train_models(
    args: argparse.Namespace, out: Path, seed: int, data_options: dict, max_objects: int
) -> tuple[dict[str, Path], dict, DataSpec]:
    """Checkpoints by model name (``DAFT`` and step 2.1 always), the step-2.1 model's binding accuracy and errors,
    and the multi-object data's spec (the one scale of every model's errors). ``max_objects``: the MLP baseline's
    fixed slot count, the most objects (pixel mode: slots) of any file."""
    recipe = StepRecipe.read("synthetic_step22.yaml").replace(args.steps3, theta_dim=args.theta_dim, effect_masks=args.effect_masks,
                                                              action_encoders=args.action_encoders,
                                                              pair_messages=args.pair_messages,
                                                              refine_templates=args.refine_templates)
    data3 = recipe.datamodule(args.multi, window=args.window, theta_context=False, **data_options)
    step1, step21_recipe = chain_recipes(args, *read_chain(f"{args.configs}_step1.yaml", f"{args.configs}_step21.yaml"))

    def step22(step2: Path, directory: Path, switches: dict) -> Path:
        return trained(lambda: recipe.make(data3.data_spec, step2, **switches), data3, recipe.steps, directory, seed, args.resume)

    def daft_chain(root: Path, options: dict) -> tuple[Path, dict]:
        return chain(args.single, args.multi, args.test[0], root, seed, step1.replace(**options), step21_recipe, data_options,
                     window=args.eval_window, resume=args.resume)

    step2, step21 = daft_chain(out, {})
    ckpts = {STEP21: step2}
    for name, switches in ABLATIONS.items():
        if name == "DAFT" or name in args.models:
            ckpts[name] = step22(step2, out / ("step22" if name == "DAFT" else f"step22_{name.replace(' ', '_')}"), switches)
    if "no class templates" in args.models:
        flat, _ = daft_chain(out / "flat", {"template_factorisation": False})
        ckpts["no class templates"] = step22(flat, out / "flat" / "step22", {})
    data = SymbolicTrajectoryData(args.multi, window=1, batch_size=256, val_fraction=0.0, **data_options)
    for architecture in ("gnn", "mlp"):
        if f"{architecture.upper()} baseline" in args.models:
            options = {"max_objects": max_objects} if architecture == "mlp" else {}
            ckpts[f"{architecture.upper()} baseline"] = trained(
                lambda architecture=architecture, options=options: BaselineLearning(data.data_spec, architecture, **options), data, args.steps2 + args.steps3,
                out / architecture, seed, args.resume)
    return ckpts, step21, data.spec


def run_seed(seed: int, args: argparse.Namespace, data_options: dict, files: dict[str, list[dict[str, torch.Tensor]]]) -> dict:
    """Train (or reuse) one seed's models and score them on ``files``, the ``episodes`` of every file by path."""
    out = args.out / f"seed{seed}"
    ckpts, step21, spec = train_models(args, out, seed, data_options, max(eps[0]["valid"].shape[-1] for eps in files.values()))
    model = DAFTWorldModel.load(ckpts["DAFT"])
    model.graphs().save(out / "learned_graphs.json")
    train = files[args.multi]
    result = {"seed": seed, "binding_acc": step21["binding_acc"], "recovery": {}, "prediction": {}, "per_attribute": {},
              "attributes": list(spec.attribute_names)}
    for path in args.test:
        eps = files[path]
        result["recovery"][path] = recovery(model, eps, train, args.hidden, args.attributes)
        ep = stacked(eps, args.context + args.horizon + 1)
        last = {"no change": ep["objects"][:, args.context]}
        last |= {name: predicted_state(DAFTWorldModel.load(ckpt), ep, args.context, args.horizon) for name, ckpt in ckpts.items()}
        errors = {name: attribute_errors(state, ep, args.context, args.horizon, spec) for name, state in last.items()}
        result["prediction"][path] = {name: float(e.mean()) for name, e in errors.items()}
        result["per_attribute"][path] = {name: e.tolist() for name, e in errors.items()}
    return result


def seed_rows(r: dict) -> list[dict]:
    """The flat rows of one seed's ``run_seed`` result: recovery per test file, then the errors per model."""
    rows = []
    for path, found in r["recovery"].items():
        row = {"seed": r["seed"], "test": Path(path).name, "model": "DAFT recovery", "binding_acc": r["binding_acc"],
               "edge_f1": found["edge_f1"], "edge_f1_all_ones": found["edge_f1_all_ones"]}
        for hidden, per_class in found["theta_corr"].items():
            row |= {f"theta_vs_{hidden}_{c}": v for c, v in per_class.items()}
            row |= {f"linear_reference_{hidden}_{c}": v for c, v in found["linear_reference"][hidden].items()}
        for name, per_class in found["theta_vs_observed"].items():
            row |= {f"theta_vs_{name}_mean_{c}": v for c, v in per_class.items()}
        rows.append(row)
    for path, errors in r["prediction"].items():
        for name, error in errors.items():
            per_attribute = dict(zip(r["attributes"], r["per_attribute"][path][name]))
            rows.append({"seed": r["seed"], "test": Path(path).name, "model": name, "error": error,
                         **{f"error_{a}": v for a, v in per_attribute.items()}})
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--single", required=True, help="single-object trajectory file (step 1)")
    parser.add_argument("--multi", required=True, help="multi-object trajectory file (steps 2.1 and 2.2)")
    parser.add_argument("--test", nargs="+", required=True, help="held-out multi-object files (the first also scores step 2.1)")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--attributes", nargs="+", help="symbolic mode: the attributes the model observes")
    mode.add_argument("--features", metavar="KEY", help="pixel mode: the per-slot features of `daft-perception encode` files")
    parser.add_argument("--attribute-dim", type=int, default=None,
                        help="numbers per attribute in pixel mode (default: the one the encoded files record)")
    parser.add_argument("--hidden", nargs="+", required=True, help="attributes to compare theta with (not observed)")
    parser.add_argument("--models", nargs="*", choices=MODELS, default=list(MODELS), metavar="NAME",
                        help=f"models to train and score besides DAFT and step 2.1, of {MODELS}")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--configs", choices=("sprites", "stacking", "push_switch"), default="stacking",
                        help="the step-1 and step-2.1 configs (worldmodel/configs/NAME_step1.yaml, NAME_step21.yaml)")
    add_chain_arguments(parser)
    parser.set_defaults(steps1=1500, steps2=1500)
    parser.add_argument("--steps3", type=int, default=1500)
    parser.add_argument("--effect-masks", choices=EFFECT_MASKS, default="expected",
                        help="masks the step-2.2 edge effects are scored under (InteractionLearning)")
    parser.add_argument("--window", type=int, default=8, help="training window of step 2.2")
    parser.add_argument("--eval-window", type=int, default=10, help="open-loop steps of the step-2.1 evaluation")
    parser.add_argument("--context", type=int, default=10, help="observed steps before the open-loop prediction")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--theta-dim", type=int, default=1)
    parser.add_argument("--action-encoders", action="store_true",
                        help="step 2.2's edge and theta encoders also read the bound action (InteractionWorldModel)")
    parser.add_argument("--pair-messages", action="store_true",
                        help="step 2.2's messages are learned functions of each pair (InteractionWorldModel)")
    parser.add_argument("--refine-templates", action="store_true",
                        help="step 2.2 learns the class templates' state and action masks again (InteractionLearning)")
    parser.add_argument("--resume", action="store_true", help="reuse the checkpoints already in --out, continuing those a kill left unfinished")


def run(args: argparse.Namespace) -> list[dict]:
    if set(args.attributes or []) & set(args.hidden):
        raise BenchmarkError(f"an attribute cannot be both observed and hidden: {sorted(set(args.attributes) & set(args.hidden))}")
    for path in args.test:  # before hours of training, not after
        with open_checked(path) as f:
            longest = int(np.diff(f[EPISODE_ENDS][()], prepend=0).max())
        if longest < args.context + args.horizon + 1:
            raise BenchmarkError(f"{path}: its longest episode has {longest} frames, fewer than --context + --horizon + 1 = "
                                 f"{args.context + args.horizon + 1}")
    data_options = ({"attributes": args.attributes} if args.features is None
                    else {"features_key": args.features, "attribute_dim": args.attribute_dim})
    try:  # read once, and before any training: a wrong attribute or file fails here
        files = {path: episodes(path, data_options, args.hidden) for path in (args.multi, *args.test)}
    except (OSError, ValueError) as error:
        raise BenchmarkError(str(error)) from None
    rows = []
    for seed in args.seeds:
        rows += seed_rows(run_seed(seed, args, data_options, files))
        print(f"seed {seed} done", flush=True)
    return rows
