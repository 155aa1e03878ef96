"""``daft-worldmodel``: ``fit | validate | test`` (LightningCLI), ``chain`` (steps 1 and 2.1 in one go),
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
import importlib
import json
import logging
import re
import sys
import warnings
from pathlib import Path
from typing import Any

import torch
from jsonargparse._deprecated import JsonargparseDeprecationWarning
from lightning.pytorch import Trainer
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from data.errors import Parser, UserError, run_command
from data.lightning_cli import CheckedCLI, info_to_stdout, newest_last
from data.output import OutputLock, refuse_inputs, writing
from data.ranges import count, parse_range
from worldmodel.checkpoint import CORE_KEY, CheckpointError
from worldmodel.spec import DataSpec
from worldmodel.training.datamodule import SymbolicTrajectoryData
from worldmodel.training.modules import WorldModelModule
from worldmodel.views.rerun_training import RerunTraining

CONFIGS = Path(__file__).resolve().parent / "configs"
LIGHTNING_COMMANDS = ("fit", "validate", "test")  # no predict: DAFTWorldModel and show are the inference
TOOLS = {
    "chain": "steps 1 and 2.1 from the shipped configs, resumable, scored on a held-out file",
    "synthetic": "write a synthetic trajectory file with known graphs",
    "show": "class template graphs, binding, interactions and theta of episodes, as a Rerun recording",
}
USAGE = f"""usage: daft-worldmodel {{{",".join((*LIGHTNING_COMMANDS, *TOOLS))}}} ... [--threads N]

DAFT world model: train, run the training chain, make synthetic data, show a model.

subcommands:
  fit, validate, test
                        LightningCLI on a config: daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml
""" + "".join(f"  {name:<22}{text}\n" for name, text in TOOLS.items()) + """
options:
  --threads N           CPU threads of torch (default: torch's)
Each subcommand takes --help.
"""


def checkpoint_folders(config: Any) -> list[Path]:
    """The ``dirpath`` of every ``ModelCheckpoint`` among a subcommand config's ``trainer.callbacks``."""
    callbacks = config.trainer.get("callbacks") or []
    folders = []
    for callback in callbacks if isinstance(callbacks, list) else [callbacks]:
        module, _, name = str(callback.get("class_path", "")).rpartition(".")
        try:
            kind = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, ValueError):
            continue  # jsonargparse has already refused an unknown class
        dirpath = (callback.get("init_args") or {}).get("dirpath")
        if isinstance(kind, type) and issubclass(kind, ModelCheckpoint) and dirpath is not None:
            folders.append(Path(dirpath))
    return folders


class WorldModelCLI(CheckedCLI):
    """``CheckedCLI`` with the data layout linked into the model and a switchable Rerun log of the training; the
    data are checked against the model (and the ``--ckpt_path`` checkpoint) before the run starts."""

    linked_settings = ("data_spec",)  # from the data; check_data compares the checkpoint's with it
    trained_for: tuple[Path, dict[str, Any]] | None = None  # --ckpt_path and the checkpoint it holds

    @staticmethod
    def subcommands() -> dict[str, set[str]]:
        return {name: keys for name, keys in LightningCLI.subcommands().items() if name in LIGHTNING_COMMANDS}

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        super().add_arguments_to_parser(parser)
        parser.link_arguments("data.data_spec", "model.init_args.data_spec", apply_on="instantiate")
        parser.add_lightning_class_args(RerunTraining, "rerun")

    def checkpoint_file(self, ckpt_path: str) -> Path | None:
        """``last``: the newest ``last*.ckpt`` in the config's checkpoint folders, as Lightning picks it."""
        if ckpt_path != "last":
            return super().checkpoint_file(ckpt_path)
        folders = checkpoint_folders(self.config[self.config.subcommand])
        if not folders:
            raise UserError("--ckpt_path last: the config has no ModelCheckpoint with a dirpath to find it in; "
                            "pass the checkpoint file")
        found = newest_last(folders)
        if found is None:
            raise UserError(f"--ckpt_path last: no last checkpoint in {', '.join(map(str, folders))} (nothing to "
                            f"resume or score); train first with `daft-worldmodel fit` without --ckpt_path")
        return found

    def check_checkpoint(self, checkpoint: dict[str, Any], path: Path) -> None:
        if CORE_KEY not in checkpoint or "state_dict" not in checkpoint:
            raise CheckpointError(f"--ckpt_path {path} is not a checkpoint of `daft-worldmodel fit` (no {CORE_KEY!r} "
                                  f"entry); pass a last.ckpt of a world-model fit")
        saved = str((checkpoint.get("hyper_parameters") or {}).get("_class_path", ""))
        built = str(self.config[self.config.subcommand].model.class_path)
        if saved and saved.rpartition(".")[2] != built.rpartition(".")[2]:
            raise CheckpointError(f"--ckpt_path {path} holds a {saved.rpartition('.')[2]}, the config builds a "
                                  f"{built.rpartition('.')[2]}; pass the config it was trained with")
        self.trained_for = (path, checkpoint)

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand]
        if config.rerun.path is not None:
            model = config.model.get("init_args") or {}
            ckpt = self.trained_for[0] if self.trained_for else config.get("ckpt_path")
            refuse_inputs(config.rerun.path, [config.data.train_path, config.data.val_path, config.data.test_path,
                                              model.get("init_from"), ckpt], flag="--rerun.path")

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except (ValueError, FileNotFoundError) as error:
            raise UserError(self._explain(error)) from None

    def instantiate_trainer(self, **kwargs: Any) -> Trainer:
        self.check_data(self.datamodule, self.model)  # model and data are built, the trainer not yet
        return super().instantiate_trainer(**kwargs)

    def check_data(self, data: SymbolicTrajectoryData, model: WorldModelModule) -> None:
        """Raise UserError unless the data have the layout of the model (and of the ``--ckpt_path`` checkpoint) and
        no more objects than it has slots."""
        train_path = self.config[self.subcommand].data.train_path
        if self.trained_for is not None:
            path, checkpoint = self.trained_for
            try:
                DataSpec.from_dict(checkpoint[CORE_KEY]["spec"]).compatible_with(data.spec)
            except UserError as error:
                raise UserError(f"--ckpt_path {path} was trained on other data than {train_path}: {error}; give "
                                f"data of its kind, or train a model on these") from None
            # a resumed fit standardises with the checkpoint's statistics: other training windows would record others
            recorded = (checkpoint.get("hyper_parameters") or {}).get("data_spec")
            if self.subcommand == "fit" and recorded not in (None, data.data_spec):
                raise UserError(f"--ckpt_path {path} was trained on other windows than these of {train_path} (another "
                                f"file, split or window); resume on the data it was trained on, or fit anew without "
                                f"--ckpt_path")
        slots = getattr(model.core, "max_objects", None)
        columns = max(arrays["valid"].shape[-1] for arrays in [data.arrays, *(split for split, _ in data.splits.values())])
        if slots is not None and columns > slots:
            raise UserError(f"{train_path} (or its val/test file) has {columns} object columns, the model "
                            f"{slots} slots; raise model.init_args.max_objects")

    def _explain(self, error: BaseException) -> str:
        """One line: the cause (jsonargparse wraps it, or lists it among the subtypes it tried) and, for a missing
        file, the command that makes it: the earlier step's fit for ``init_from``, else the config's ``Data:`` line
        if it writes that file."""
        while not isinstance(error, UserError) and isinstance(error.__cause__ or error.__context__, Exception):
            error = error.__cause__ or error.__context__
        message = str(error)
        causes = [line.strip()[2:] for line in message.splitlines()
                  if line.strip().startswith("- ") and "Expected a <class 'NoneType'>" not in line]
        cause = causes[0] if causes and not isinstance(error, UserError) else message.splitlines()[0]
        if cause.startswith("init_from"):
            found = re.search(r"outputs/worldmodel/(\w+)/checkpoints/", cause)
            config = CONFIGS / f"{found.group(1)}.yaml" if found else None
            if config is not None and config.exists():
                return f"{cause}; make it first: daft-worldmodel fit --config worldmodel/configs/{config.name}"
            return f"{cause}; make it first with the earlier step's `daft-worldmodel fit` (or `daft-worldmodel chain`)"
        if "no such" not in cause:
            return cause
        missing = cause.partition(": ")[0]
        for path in self.config.get(self.subcommand, self.config).get("config") or []:
            header = re.search(r"^# Data: (.+)$", Path(str(path)).read_text(), re.MULTILINE)
            if header and f" {missing} " in f"{header.group(1)} ":  # the command writes this very file
                return f"{cause}; make it first: {header.group(1)}"
        return f"{cause}; make it first with `daft-worldmodel synthetic` or `daft-data generate`"


def _no_chatter(record: logging.LogRecord) -> bool:
    """Lightning's advertising tips say nothing about the run; its note on Ctrl-C is replaced by the line on how
    to resume."""
    message = record.getMessage()
    return "Tip:" not in message and "Detected KeyboardInterrupt" not in message


for _name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
    logging.getLogger(_name).addFilter(_no_chatter)


def cli_main(args: list[str]) -> WorldModelCLI:
    """Run a LightningCLI subcommand (``fit``, ``validate``, ``test``) on ``args``."""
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
            parser_kwargs={command: base for command in LIGHTNING_COMMANDS},  # read before any --config
        )


def object_counts(text: str) -> int | tuple[int, int]:
    """``--objects``: a count ``n`` or an inclusive range ``low:high``, at least 1 (an argparse type)."""
    objects = parse_range(text)
    low, high = (objects, objects) if isinstance(objects, int) else objects
    if low is None or high is None:
        raise argparse.ArgumentTypeError(f"a range needs both ends, got {text!r}")
    if not 1 <= low <= high:
        raise argparse.ArgumentTypeError(f"expected a count of at least 1 or a range low:high with 1 <= low <= high, "
                                         f"got {text!r}")
    return objects


def synthetic_main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel synthetic``: write a synthetic trajectory file with known graphs."""
    from worldmodel.synthetic import SyntheticWorld, write_hdf5

    parser = Parser(prog="daft-worldmodel synthetic", description=synthetic_main.__doc__)
    parser.add_argument("--out", required=True, help="HDF5 file to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--world-seed", type=count(0), default=0, help="seed of the graphs and dynamics")
    parser.add_argument("--seed", type=count(0), default=0, help="seed of the trajectories")
    parser.add_argument("--episodes", type=count(1), default=300)
    parser.add_argument("--steps", type=count(1), default=30, help="actions per episode")
    parser.add_argument("--objects", type=object_counts, default=1,
                        help="objects per episode: a count or a range low:high (inclusive)")
    parser.add_argument("--max-objects", type=count(1), default=None, help="slots per frame (default: the largest count)")
    parser.add_argument("--classes", type=count(1), default=3)
    parser.add_argument("--attributes", type=count(3), default=5, help="attributes per object (the first two: position)")
    parser.add_argument("--theta", action="store_true", help="latent parameters with theta edges (step 2.2)")
    parser.add_argument("--interactions", action="store_true", help="contact-triggered interaction patterns (step 2.2)")
    parser.add_argument("--theta-range", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                        help="|theta| uniform on [LOW, HIGH] with a random sign (default: theta uniform on [-1, 1])")
    parser.add_argument("--episodes-per-scene", type=count(1), default=1,
                        help="consecutive episodes of the same objects and parameters, for adaptation (infer)")
    args = parser.parse_args(argv)
    most = args.objects if isinstance(args.objects, int) else args.objects[1]
    if args.max_objects is not None and args.max_objects < most:
        parser.error(f"--max-objects {args.max_objects} is below the largest object count {most}")
    with writing(args.out, overwrite=args.overwrite) as tmp:  # an existing --out is refused before the work
        world = SyntheticWorld.sample(
            args.world_seed, args.classes, args.attributes, theta=args.theta, interactions=args.interactions
        )
        try:
            arrays = world.generate(args.episodes, args.steps, args.objects, args.seed, args.max_objects,
                                    args.theta_range, args.episodes_per_scene)
        except ValueError as error:
            parser.error(str(error))
        write_hdf5(tmp, world, arrays, args.seed)
    print(args.out)


def chain_main(argv: list[str]) -> None:
    """Entry of ``daft-worldmodel chain``: step 1 on a single-object file and step 2.1 on a multi-object file,
    with the recipes of the shipped configs (overridable), then binding accuracy and 1-step / open-loop errors on
    a held-out file. ``--resume`` reuses or continues the checkpoints already in ``--out``."""
    from worldmodel.training.pipeline import add_chain_arguments, chain, chain_recipes, read_chain

    parser = Parser(prog="daft-worldmodel chain", description=chain_main.__doc__)
    parser.add_argument("--single", required=True, help="single-object trajectory file (step 1)")
    parser.add_argument("--multi", required=True, help="multi-object trajectory file (step 2.1)")
    parser.add_argument("--test", required=True, help="held-out multi-object file")
    parser.add_argument("--out", required=True, type=Path, help="folder of the step1/ and step2/ checkpoints")
    parser.add_argument("--step1-config", default="synthetic_step1.yaml", help="config of step 1 (name in worldmodel/configs or path)")
    parser.add_argument("--step21-config", default="synthetic_step21.yaml", help="config of step 2.1")
    parser.add_argument("--attributes", nargs="+", default=None, help="symbolic mode: the attributes to model (default all)")
    parser.add_argument("--features-key", default=None, help="pixel mode: per-object features of `daft-perception encode` files")
    parser.add_argument("--attribute-dim", type=count(1), default=4, help="numbers per attribute with --features-key")
    parser.add_argument("--eval-window", type=count(1), default=10, help="open-loop steps of the held-out scores")
    parser.add_argument("--seed", type=count(0), default=0)
    parser.add_argument("--resume", action="store_true", help="reuse or continue the checkpoints in --out")
    add_chain_arguments(parser)
    args = parser.parse_args(argv)
    try:
        recipes = read_chain(args.step1_config, args.step21_config)
    except (OSError, KeyError, ValueError) as error:
        parser.error(f"cannot read the step configs: {error}")
    if args.features_key is not None and args.attributes is not None:
        parser.error("--attributes selects symbolic columns; it cannot be combined with --features-key")
    refuse_inputs(args.out, [args.single, args.multi, args.test])
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"--out {args.out} is a file; the chain writes a folder of checkpoints: choose another --out")
    data_options = ({"attributes": args.attributes} if args.features_key is None
                    else {"features_key": args.features_key, "attribute_dim": args.attribute_dim})
    info_to_stdout()
    with OutputLock(args.out):  # two chains on one folder would mix their steps
        earlier = [path for path in (args.out / "step1" / "last.ckpt", args.out / "step2" / "last.ckpt") if path.exists()]
        if earlier and not args.resume:
            raise UserError(f"--out {args.out} holds the checkpoints of an earlier chain ({earlier[0]}); pass --resume "
                            f"to reuse or continue them, or choose another --out")
        try:
            ckpt, scores = chain(args.single, args.multi, args.test, args.out, args.seed, *chain_recipes(args, *recipes),
                                 data_options, args.eval_window, args.resume)
        except UserError as error:  # a missing or wrong file, an attribute the file lacks
            if "no such" in str(error):
                raise UserError(f"{error}; make the files with `daft-worldmodel synthetic` or `daft-data generate`") from None
            raise
    print(json.dumps({"checkpoint": str(ckpt), **scores}, indent=1, default=float))


def main(args: list[str] | None = None) -> int:
    """Console entry point; returns the exit code."""
    threads = Parser(prog="daft-worldmodel", add_help=False)
    threads.add_argument("--threads", type=count(1), default=None)
    known, args = threads.parse_known_args(list(sys.argv[1:] if args is None else args))
    if known.threads is not None:
        torch.set_num_threads(known.threads)
    command = args[0] if args else None
    if command in (None, "-h", "--help"):
        print(USAGE, end="")
        return 0

    def body() -> None:
        if command == "show":
            from worldmodel.views.show import main as show_main

            show_main(args[1:])
        elif command == "synthetic":
            synthetic_main(args[1:])
        elif command == "chain":
            chain_main(args[1:])
        elif command in LIGHTNING_COMMANDS:
            cli_main(args)
        else:
            raise UserError(f"unknown subcommand {command!r}; choose one of "
                            f"{', '.join((*LIGHTNING_COMMANDS, *TOOLS))} (see daft-worldmodel --help)")

    if command == "chain":
        out = next((args[i + 1] for i, word in enumerate(args[:-1]) if word == "--out"), "OUT")
        interrupted = f"the finished steps are in {out}: rerun the same command with --resume to go on"
    elif command == "fit":
        interrupted = "rerun the same command with --ckpt_path last to resume from the last checkpoint"
    else:
        interrupted = "nothing was written"
    return run_command(f"daft-worldmodel {command}", body, interrupted)


if __name__ == "__main__":
    sys.exit(main())
