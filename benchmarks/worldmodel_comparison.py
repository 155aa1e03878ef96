"""DAFT against its ablations and two baselines: open-loop prediction error on held-out scenes (paper Fig. 3D).

    daft-bench worldmodel comparison --seeds 0 1 2 [--out outputs/bench/worldmodel_comparison]

Per seed, on the synthetic worlds of ``daft-bench worldmodel interactions`` (contact-triggered interactions, one latent
parameter per object):

- DAFT: steps 1, 2.1 and 2.2;
- the step-2.2 ablations: ``dynamic_edges=False``, ``pattern_factorisation=False``, ``latent_parameters=False``;
- no class templates: ``template_factorisation=False`` from step 1 on, then steps 2.1 and 2.2;
- the GNN and MLP baselines (``worldmodel.nn.baselines``), trained on step 2.2's file for as many optimiser steps as
  steps 2.1 and 2.2 together.

Step 2.2 (every variant) follows ``daft-bench worldmodel interactions``: its own file of ``--episodes3`` episodes in scenes
of ``--scene-episodes``, theta from another episode of the window's scene, edge effects under ``--effect-masks``.

Each held-out episode is a new scene. A model sees its first ``--context`` steps (a step-2.2 model infers the
objects' theta from them, ``DAFTWorldModel.infer``), then predicts the next ``--horizon`` states open loop from
the actions; the error is the squared error of the last predicted state in units of the multi-object training
data's standard deviations (one scale for every model), averaged over objects and attributes. Held out: scenes
of 2 to 3 objects (the training counts), of 4, and of 2 to 3 with |theta| in [1, 1.5] (training draws it on
[-1, 1]). One row per seed and model, a column per held-out split.

For DAFT it also scores the open loop with other edges than its prior's: the true contacts (an oracle) and
none, and gives the F1 of the prior's open-loop edges against the true contacts and against the contacts of
the predicted positions (pairs closer than the world's contact radius): how much of DAFT's open-loop error
comes from its edges.
``--resume`` reuses the checkpoints of an earlier run (to score again) and continues those a kill left unfinished.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from benchmarks.cli import BenchmarkError
from worldmodel.api import DAFTWorldModel
from worldmodel.evaluation import (
    ABLATIONS,
    STEPS,
    by_episode,
    final_error,
    make_world,
    predicted_state,
    scene_theta,
)
from worldmodel.metrics import interaction_f1
from worldmodel.nn.interactions import transition_pairs
from worldmodel.spec import DataSpec
from worldmodel.synthetic import CONTACT_RADIUS
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.modules import BaselineLearning
from worldmodel.training.pipeline import (
    StepRecipe,
    add_chain_arguments,
    add_step22_arguments,
    chain_recipes,
    read_chain,
    steps_1_21,
    trained,
)

MODELS = (*ABLATIONS, "no class templates", "GNN baseline", "MLP baseline")
SPLITS = ("test", "test4", "test_theta")  # the held-out splits of one trajectory per scene (make_world)
DIAGNOSTICS = ("true contacts as edges", "no edges", "prior_f1_vs_contacts", "prior_f1_vs_predicted_contacts",
               "predicted_contacts_f1")  # the keys of edge_diagnostics


def held_out(arrays: dict[str, np.ndarray], episodes: int, context: int, horizon: int) -> dict[str, torch.Tensor]:
    """The held-out episodes as tensors (E, T + 1, ...), checked against the open-loop window."""
    if context + horizon > STEPS:
        raise BenchmarkError(f"--context + --horizon must be at most {STEPS}, got {context + horizon}")
    keys = ("objects", "valid", "classes", "actions", "contacts")
    return {key: torch.from_numpy(v) for key, v in by_episode(arrays, episodes, keys).items()}


def prediction_error(model: DAFTWorldModel, ep: dict[str, torch.Tensor], context: int, horizon: int, spec: DataSpec) -> float:
    """Mean squared error of ``predicted_state``, standardised with ``spec``'s statistics (one scale for every
    model: the DAFT cores keep the step-1 data's own)."""
    return final_error(predicted_state(model, ep, context, horizon), ep, context, horizon, spec)


def edge_diagnostics(model: DAFTWorldModel, ep: dict[str, torch.Tensor], context: int, horizon: int, spec: DataSpec) -> dict[str, float]:
    """A step-2.2 model's open loop with the true contacts as edges and with none, and the F1 of its prior's
    open-loop edges against the true contacts and against the contacts of its own predicted positions."""
    core, classes, valid = model.core, ep["classes"][:, context], ep["valid"][:, context]
    window = slice(context, context + horizon)
    pairs = transition_pairs(ep["valid"][:, context : context + horizon + 1])  # (E, H, K, K)
    contacts = ep["contacts"][:, window] & pairs
    start = core.standardize(ep["objects"][:, context].float())[:, None]
    actions, theta = model.spec.action_features(ep["actions"][:, window]), scene_theta(model, ep, context)

    def unroll(edges: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        given = {} if edges is None else {"edges": edges.float()}
        with torch.no_grad():
            out = core.unroll(start, classes, valid, actions, False, theta=theta, **given)
        return core.destandardize(out.states), out.edges.bool()

    predicted, prior_edges = unroll(None)
    positions = torch.cat([ep["objects"][:, context, None], predicted[:, :-1]], 1)[..., :2]  # (E, H, K, 2) at each step
    near = (torch.cdist(positions, positions) < CONTACT_RADIUS) & pairs
    return {"true contacts as edges": final_error(unroll(contacts)[0][:, -1], ep, context, horizon, spec),
            "no edges": final_error(unroll(torch.zeros_like(contacts))[0][:, -1], ep, context, horizon, spec),
            "prior_f1_vs_contacts": float(interaction_f1(prior_edges, contacts, pairs)),
            "prior_f1_vs_predicted_contacts": float(interaction_f1(prior_edges, near, pairs)),
            "predicted_contacts_f1": float(interaction_f1(near, contacts, pairs))}


def train_daft(files: dict, out: Path, seed: int, args: argparse.Namespace, template_factorisation: bool) -> dict[str, Path]:
    """Step 1, 2.1 and every step-2.2 variant (only the full model without class templates); checkpoints by name."""
    step1, step21 = chain_recipes(args, *read_chain("synthetic_step1.yaml", "synthetic_step21.yaml"))
    step1 = step1.replace(template_factorisation=template_factorisation)
    _, ckpt2 = steps_1_21(files["single"], files["multi"], out, seed, step1, step21, resume=args.resume)
    step22 = StepRecipe.read("synthetic_step22.yaml").replace(args.steps3, effect_masks=args.effect_masks)
    data3 = step22.datamodule(files["step22"], theta_context=args.scene_episodes > 1)
    variants = {name: switches for name, switches in ABLATIONS.items() if name in args.models}
    if not template_factorisation:
        variants = {"no class templates": {}}
    return {name: trained(lambda switches=switches: step22.make(data3.data_spec, ckpt2, **switches),
                          data3, step22.steps, out / f"step22_{name.replace(' ', '_')}", seed, args.resume)
            for name, switches in variants.items()}


def run_seed(seed: int, args: argparse.Namespace) -> dict[str, dict[str, float]]:
    out = args.out / f"seed{seed}"
    _, files, test_arrays = make_world(seed, out, args.episodes, args.test_episodes, args.scene_episodes, args.episodes3)
    ckpts = train_daft(files, out / "daft", seed, args, True) if set(ABLATIONS) & set(args.models) else {}
    if "no class templates" in args.models:
        ckpts.update(train_daft(files, out / "flat", seed, args, False))
    baselines = [architecture for architecture in ("gnn", "mlp") if f"{architecture.upper()} baseline" in args.models]
    data = SymbolicTrajectoryData(files["step22"], window=1, batch_size=256, val_fraction=0.0) if baselines else None
    for architecture in baselines:
        ckpts[f"{architecture.upper()} baseline"] = trained(lambda architecture=architecture: BaselineLearning(data.data_spec, architecture), data,
                                                            args.steps2 + args.steps3, out / architecture, seed, args.resume)
    scale = SymbolicTrajectoryData(files["multi"], window=1, batch_size=256, val_fraction=0.0).spec  # the errors' units
    test = {split: held_out(test_arrays[split], args.test_episodes, args.context, args.horizon) for split in SPLITS}
    results = {name: {split: prediction_error(DAFTWorldModel.load(ckpt), ep, args.context, args.horizon, scale)
                      for split, ep in test.items()}
               for name, ckpt in ckpts.items()}
    if "DAFT" in ckpts:
        model = DAFTWorldModel.load(ckpts["DAFT"])
        results["DAFT edges"] = {split: edge_diagnostics(model, ep, args.context, args.horizon, scale)
                                 for split, ep in test.items()}
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=300, help="training episodes per file")
    parser.add_argument("--test-episodes", type=int, default=60)
    add_chain_arguments(parser)
    parser.set_defaults(steps1=2000, steps2=500)  # the smaller worlds of `daft-bench worldmodel interactions`
    add_step22_arguments(parser)
    parser.add_argument("--context", type=int, default=10, help="observed steps before the open-loop prediction")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--resume", action="store_true", help="reuse the checkpoints already in --out, continuing those a kill left unfinished")
    parser.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS), metavar="NAME",
                        help=f"the models to train and score, of {MODELS}")


def run(args: argparse.Namespace) -> list[dict]:
    print(f"{args.horizon}-step open-loop error after {args.context} observed steps (standardised MSE)")
    rows = []
    for seed in args.seeds:
        results = run_seed(seed, args)
        rows += [{"seed": seed, "model": name, **results[name]} for name in MODELS if name in results]
        for key in DIAGNOSTICS if "DAFT edges" in results else ():
            rows.append({"seed": seed, "model": f"DAFT, {key.replace('_', ' ')}",
                         **{split: results["DAFT edges"][split][key] for split in SPLITS}})
        print(f"seed {seed}: " + ", ".join(f"{row['model']} {row['test']:.3f}" for row in rows if row["seed"] == seed), flush=True)
    return rows
