"""``daft-worldmodel``: ``fit | validate | test | predict`` (LightningCLI), ``chain`` (steps 1 and 2.1 in one go),
``synthetic`` (data with known graphs) and ``show`` (Rerun).

    daft-worldmodel synthetic --out datasets/synthetic_single.h5 --objects 1 --episodes 300 --seed 0
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --threads 2
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --ckpt_path last   # resume
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --rerun.path step1.rrd   # curves, graphs
    daft-worldmodel chain --single S.h5 --multi M.h5 --test T.h5 --out outputs/chain
    daft-worldmodel show --ckpt CKPT --data FILE.h5 --episodes 0:2 --out graphs.rrd
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import warnings
from pathlib import Path

import torch
from jsonargparse._deprecated import JsonargparseDeprecationWarning
from lightning.pytorch.cli import LightningCLI

from data.ranges import parse_range
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.modules import WorldModelModule
from worldmodel.views.rerun_training import RerunTraining

CONFIGS = Path(__file__).resolve().parent / "configs"
LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")
TOOLS = {
    "chain": "steps 1 and 2.1 from the shipped configs, resumable, scored on a held-out file",
    "synthetic": "write a synthetic trajectory file with known graphs",
    "show": "class template graphs, binding, interactions and theta of episodes, as a Rerun recording",
}
USAGE = f"""usage: daft-worldmodel {{{",".join((*LIGHTNING_COMMANDS, *TOOLS))}}} ... [--threads N]

DAFT world model: train, run the training chain, make synthetic data, show a model.

subcommands:
  fit, validate, test, predict
                        LightningCLI on a config: daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml
""" + "".join(f"  {name:<22}{text}\n" for name, text in TOOLS.items()) + """
options:
  --threads N           CPU threads of torch (default: torch's)
Each subcommand takes --help.
"""


class UserError(ValueError):
    """Bad input that the user can fix: printed as one line, without a traceback."""


class WorldModelCLI(LightningCLI):
    """LightningCLI with the data layout linked into the model, a switchable Rerun log of the training and one-line
    errors for a missing or wrong file."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("data.data_spec", "model.init_args.data_spec", apply_on="instantiate")
        parser.add_lightning_class_args(RerunTraining, "rerun")

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except (ValueError, FileNotFoundError) as error:
            raise UserError(self._explain(str(error))) from None

    def _explain(self, message: str) -> str:
        """One line: the cause (jsonargparse lists it among the subtypes it tried) and the command that makes the
        file: the earlier step's fit for ``init_from``, else the config's ``Data:`` line."""
        causes = [line.strip()[2:] for line in message.splitlines()
                  if line.strip().startswith("- ") and "Expected a <class 'NoneType'>" not in line]
        cause = causes[0] if causes else message.splitlines()[0]
        if cause.startswith("init_from"):
            found = re.search(r"outputs/worldmodel/(\w+)/checkpoints/", cause)
            config = CONFIGS / f"{found.group(1)}.yaml" if found else None
            if config is not None and config.exists():
                return f"{cause}; make it first: daft-worldmodel fit --config worldmodel/configs/{config.name}"
            return f"{cause}; make it first with the earlier step's `daft-worldmodel fit` (or `daft-worldmodel chain`)"
        for path in self.config.get(self.subcommand, self.config).get("config") or []:
            header = re.search(r"^# Data: (.+)$", Path(str(path)).read_text(), re.MULTILINE)
            if header:
                return f"{cause}; make it first: {header.group(1)}"
        return f"{cause}; make it first with `daft-worldmodel synthetic` or `daft-data generate`"


def _no_tips(record: logging.LogRecord) -> bool:
    """Lightning's advertising tips say nothing about the run."""
    return "Tip:" not in record.getMessage()


for _name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
    logging.getLogger(_name).addFilter(_no_tips)


def cli_main(args: list[str]) -> WorldModelCLI:
    """Run a LightningCLI subcommand (``fit``, ``validate``, ``test``, ``predict``) on ``args``."""
    with warnings.catch_warnings():
        # we always pass args (the console's, less --threads): Lightning warns whenever sys.argv has some too
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter")
        # Lightning's own calls into jsonargparse's deprecated API: nothing a user of this CLI can change
        warnings.filterwarnings("ignore", category=JsonargparseDeprecationWarning)
        warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated")  # Lightning's, with this torch
        # small files make epochs shorter than Lightning's logging interval; the metrics are logged per step anyway
        warnings.filterwarnings("ignore", message=r"The number of training batches .* is smaller than the logging interval")
        base = {"default_config_files": [str(Path(__file__).parent / "configs" / "base.yaml")]}
        return WorldModelCLI(
            WorldModelModule, SymbolicTrajectoryData, subclass_mode_model=True,
            save_config_kwargs={"overwrite": True}, args=args,
            parser_kwargs={command: base for command in LightningCLI.subcommands()},  # read before any --config
        )


def synthetic_main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel synthetic``: write a synthetic trajectory file with known graphs."""
    from worldmodel.synthetic import SyntheticWorld, write_hdf5

    parser = argparse.ArgumentParser(prog="daft-worldmodel synthetic", description=synthetic_main.__doc__)
    parser.add_argument("--out", required=True, help="HDF5 file to write")
    parser.add_argument("--world-seed", type=int, default=0, help="seed of the graphs and dynamics")
    parser.add_argument("--seed", type=int, default=0, help="seed of the trajectories")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--objects", default="1", help="objects per episode: a count or a range low:high (inclusive)")
    parser.add_argument("--max-objects", type=int, default=None, help="slots per frame (default: the largest count)")
    parser.add_argument("--classes", type=int, default=3)
    parser.add_argument("--attributes", type=int, default=5)
    parser.add_argument("--theta", action="store_true", help="latent parameters with theta edges (step 2.2)")
    parser.add_argument("--interactions", action="store_true", help="contact-triggered interaction patterns (step 2.2)")
    parser.add_argument("--theta-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                        help="|theta| uniform on [LOW, HIGH] with a random sign (default: theta uniform on [-1, 1])")
    parser.add_argument("--episodes-per-scene", type=int, default=1,
                        help="consecutive episodes of the same objects and parameters, for adaptation (infer)")
    args = parser.parse_args(argv)
    if Path(args.out).exists():
        parser.error(f"{args.out} exists; choose another --out or delete it")
    try:
        objects = parse_range(args.objects)
    except ValueError as error:
        parser.error(f"--objects: {error}")
    if isinstance(objects, tuple) and None in objects:
        parser.error(f"--objects: a range needs both ends, got {args.objects!r}")
    world = SyntheticWorld.sample(
        args.world_seed, args.classes, args.attributes, theta=args.theta, interactions=args.interactions
    )
    try:
        arrays = world.generate(args.episodes, args.steps, objects, args.seed, args.max_objects, args.theta_range,
                                args.episodes_per_scene)
    except ValueError as error:
        parser.error(str(error))
    write_hdf5(args.out, world, arrays, args.seed)
    print(args.out)


def chain_main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel chain``: step 1 on a single-object file and step 2.1 on a multi-object file,
    with the recipes of the shipped configs (overridable), then binding accuracy and 1-step / open-loop errors on
    a held-out file. ``--resume`` reuses or continues the checkpoints already in ``--out``."""
    from worldmodel.training.pipeline import add_chain_arguments, chain, chain_recipes, read_chain

    parser = argparse.ArgumentParser(prog="daft-worldmodel chain", description=chain_main.__doc__)
    parser.add_argument("--single", required=True, help="single-object trajectory file (step 1)")
    parser.add_argument("--multi", required=True, help="multi-object trajectory file (step 2.1)")
    parser.add_argument("--test", required=True, help="held-out multi-object file")
    parser.add_argument("--out", required=True, type=Path, help="folder of the step1/ and step2/ checkpoints")
    parser.add_argument("--step1-config", default="synthetic_step1.yaml", help="config of step 1 (name in worldmodel/configs or path)")
    parser.add_argument("--step21-config", default="synthetic_step21.yaml", help="config of step 2.1")
    parser.add_argument("--attributes", nargs="+", default=None, help="symbolic mode: the attributes to model (default all)")
    parser.add_argument("--features-key", default=None, help="pixel mode: per-object features of `daft-perception encode` files")
    parser.add_argument("--attribute-dim", type=int, default=4, help="numbers per attribute with --features-key")
    parser.add_argument("--eval-window", type=int, default=10, help="open-loop steps of the held-out scores")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true")
    add_chain_arguments(parser)
    args = parser.parse_args(argv)
    try:
        recipes = read_chain(args.step1_config, args.step21_config)
    except (OSError, KeyError, ValueError) as error:
        parser.error(f"cannot read the step configs: {error}")
    if args.features_key is not None and args.attributes is not None:
        parser.error("--attributes selects symbolic columns; it cannot be combined with --features-key")
    data_options = ({"attributes": args.attributes} if args.features_key is None
                    else {"features_key": args.features_key, "attribute_dim": args.attribute_dim})
    try:
        ckpt, scores = chain(args.single, args.multi, args.test, args.out, args.seed, *chain_recipes(args, *recipes),
                             data_options, args.eval_window, args.resume)
    except ValueError as error:  # a missing or wrong file, an attribute the file lacks
        parser.error(f"{error}; make the files with `daft-worldmodel synthetic` or `daft-data generate`")
    print(json.dumps({"checkpoint": str(ckpt), **scores}, indent=1, default=float))


def main(args: list[str] | None = None) -> None:
    """Console entry point."""
    args = list(sys.argv[1:] if args is None else args)
    threads = argparse.ArgumentParser(add_help=False)
    threads.add_argument("--threads", type=int, default=None)
    known, args = threads.parse_known_args(args)
    if known.threads is not None:
        if known.threads < 1:
            raise SystemExit(f"daft-worldmodel: error: --threads must be at least 1, got {known.threads}")
        torch.set_num_threads(known.threads)
    command = args[0] if args else None
    if command in (None, "-h", "--help"):
        print(USAGE, end="")
        return
    try:
        if command == "show":
            from worldmodel.views.show import main as show_main

            show_main(args[1:])
        elif command == "synthetic":
            synthetic_main(args[1:])
        elif command == "chain":
            chain_main(args[1:])
        else:
            cli_main(args)
    except (UserError, FileNotFoundError) as error:
        raise SystemExit(f"daft-worldmodel {command}: error: {error}") from None
