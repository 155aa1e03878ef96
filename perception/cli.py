"""``daft-perception``: train, evaluate and use object-centric perception models.

``fit``/``validate``/``test`` are a LightningCLI (any ``ObjectCentricModule`` subclass as ``model.class_path``);
the last checkpoint is written at every validation (``checkpoint.save_last``), also when ``checkpoint.monitor``
keeps a best one. ``encode`` and ``show`` work for any model. perception/README.md lists every switch.
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import torch
from jsonargparse import ArgumentError
from jsonargparse._deprecated import JsonargparseDeprecationWarning
from lightning.pytorch import Callback, Trainer
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from tqdm import tqdm

from data import TrajectoryDataset
from data.errors import Parser, UserError, run_command
from data.lightning_cli import LIGHTNING_CKPT_NAMES, CheckedCLI, info_to_stdout, newest_last
from data.output import OutputError, refuse_inputs, writing
from data.ranges import chosen_episodes, episode_slice
from perception.checkpoint import (
    CheckpointError,
    model_from_checkpoint,
    read_checkpoint,
    training_interpolation,
    training_kind,
)
from perception.datamodule import TrajectoryFramesDataModule, check_kind, read_frames
from perception.encode import encode_file
from perception.object_centric import ObjectCentricModule
from perception.rerun_views import RerunCallback, show_episodes

TOOLS = ("encode", "show")
LIGHTNING_COMMANDS = ("fit", "validate", "test")
BASE_CONFIG = Path(__file__).parent / "configs" / "base.yaml"
#: the data file each subcommand reads its frames from (``validate`` falls back to the training file)
STAGE_DATA = {"fit": "train_path", "validate": "val_path", "test": "test_path"}
HELP = """usage: daft-perception {fit,validate,test,encode,show} ...

Train, score and use object-centric perception models (Slot Attention, AIR).

subcommands:
  fit        train a model       daft-perception fit --config perception/configs/slot_attention_stacking_cpu.yaml
  validate   score a checkpoint on the validation episodes (--config CFG --ckpt_path CKPT)
  test       score a checkpoint on data.test_path (--config CFG --ckpt_path CKPT)
  encode     write per-frame slot features of a trajectory file (--ckpt CKPT --data FILE.h5 --out FEATURES.h5)
  show       record slot decompositions of episodes in Rerun (--ckpt CKPT --data FILE.h5 --out slots.rrd)

`daft-perception SUBCOMMAND --help` lists a subcommand's options; perception/README.md explains them.
"""


def quiet_lightning() -> None:
    """Drop Lightning's advertising tips and a deprecation warning it raises itself, which the user cannot act on,
    and keep its information lines off stderr."""
    info_to_stdout()
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)")
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        logging.getLogger(name).addFilter(lambda record: "Tip:" not in record.getMessage())


class LatestCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` whose ``last.ckpt`` is the state at the latest validation.

    Lightning (2.6) writes ``last.ckpt`` only when it also saves a top-k checkpoint, so with a ``monitor`` the
    "last" file stays at the best step and ``--ckpt_path last`` would resume from there, losing every later step.
    """

    def on_validation_end(self, trainer, pl_module) -> None:
        super().on_validation_end(trainer, pl_module)
        if self.save_last and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


class ValidationReport(Callback):
    """One line per validation during ``fit``: the step and every ``val/`` metric (FG-ARI first)."""

    def on_validation_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking or trainer.state.fn != "fit" or not trainer.is_global_zero:
            return
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/") and v.numel() == 1}
        names = sorted(metrics, key=lambda k: (k != "val/fg_ari", k))
        tqdm.write(f"step {trainer.global_step}: " + ", ".join(f"{k} {metrics[k]:.3f}" for k in names))


class PerceptionCLI(CheckedCLI):
    """LightningCLI with a last checkpoint at every validation, a switchable Rerun callback, a validation line,
    ``--threads``, and bad input (files, settings) raised as :class:`UserError` before training starts."""

    #: the training-data kind of ``--ckpt_path`` (None where it records none) and its path
    checkpoint_kind: tuple[dict | None, Path | None] = (None, None)

    @staticmethod
    def subcommands() -> dict[str, set[str]]:
        # no predict: the data module has no predict loader, encode is the inference command
        return {k: v for k, v in LightningCLI.subcommands().items() if k in LIGHTNING_COMMANDS}

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        super().add_arguments_to_parser(parser)
        parser.add_lightning_class_args(LatestCheckpoint, "checkpoint")
        parser.set_defaults({"checkpoint.save_last": True})
        parser.add_lightning_class_args(RerunCallback, "rerun")
        parser.add_argument("--threads", type=int | None, default=None, help="torch CPU threads (default: torch's choice)")
        # the frames are resized to the model's input size, so the two cannot disagree
        parser.link_arguments("model.init_args.resolution", "data.resolution", apply_on="parse")

    def parse_arguments(self, parser: LightningArgumentParser, args) -> None:
        try:
            super().parse_arguments(parser, args)
        except ArgumentError as error:
            if "--> data.resolution" not in str(error):
                raise
            raise UserError("data.resolution is model.init_args.resolution (the frames are resized to the model's "
                            "input size): set that instead") from None

    def checkpoint_file(self, ckpt_path: str) -> Path:
        # `last` as Lightning resolves it (the newest last*.ckpt of checkpoint.dirpath), but none is an error, not
        # a silent start from scratch
        if ckpt_path in LIGHTNING_CKPT_NAMES:
            if ckpt_path != "last":
                raise UserError(f"--ckpt_path {ckpt_path}: pass the checkpoint file, or `last` for the latest under "
                                f"checkpoint.dirpath")
            dirpath = self.config[self.config.subcommand].checkpoint.dirpath
            if dirpath is None:
                raise UserError("--ckpt_path last looks in checkpoint.dirpath, which is not set: set it to the folder "
                                "of the run, or pass the checkpoint file")
            found = newest_last([Path(dirpath)])
            if found is None:
                raise UserError(f"--ckpt_path last: no last checkpoint in {dirpath}; run `daft-perception fit` "
                                f"without --ckpt_path to start, or set checkpoint.dirpath to an earlier run's folder")
            return found
        if not Path(ckpt_path).is_file():
            raise UserError(f"--ckpt_path {ckpt_path}: no such checkpoint; pass a checkpoint that `daft-perception "
                            f"fit` wrote (under checkpoint.dirpath), or `last` to resume the latest")
        return Path(ckpt_path)

    def check_checkpoint(self, checkpoint: dict, path: Path) -> None:
        saved = (checkpoint.get("hyper_parameters") or {}).get("_class_path") or checkpoint.get("model_class")
        if saved is None or "state_dict" not in checkpoint:
            raise UserError(f"--ckpt_path {path} is not a checkpoint of `daft-perception fit`")
        built = self.config[self.config.subcommand].model.class_path
        if saved.rpartition(".")[2] != built.rpartition(".")[2]:
            raise UserError(f"--ckpt_path {path} holds a {saved.rpartition('.')[2]} but the config builds a "
                            f"{built.rpartition('.')[2]}; pass the config it was trained with")
        self.checkpoint_kind = (training_kind(checkpoint), path)

    def before_instantiate_classes(self) -> None:
        threads = self._get(self.config, "threads")
        if threads is not None:
            if threads < 1:
                raise UserError(f"--threads must be at least 1, got {threads}")
            torch.set_num_threads(threads)
        self.check_outputs()

    def check_outputs(self) -> None:
        """Refuse a checkpoint folder that is a file and a Rerun file that is one of the run's inputs."""
        dirpath = self._get(self.config, "checkpoint").dirpath
        if dirpath is not None and Path(dirpath).exists() and not Path(dirpath).is_dir():
            raise OutputError(f"checkpoint.dirpath {dirpath} is a file; give the folder to write checkpoints to")
        rerun_path = self._get(self.config, "rerun").path
        if rerun_path is not None:
            data = self._get(self.config, "data")
            inputs = [data.train_path, data.val_path, data.test_path, self._get(self.config, "ckpt_path"),
                      *map(str, self._get(self.config, "config") or [])]
            refuse_inputs(rerun_path, inputs, "--rerun.path")
            if Path(rerun_path).is_dir():
                raise OutputError(f"--rerun.path {rerun_path} is a folder; give the .rrd file to write")

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except (ValueError, FileNotFoundError) as err:  # a constructor refused a setting or a file
            cause = err.__cause__ or err.__context__
            while "\n" in str(err) and isinstance(cause, (ValueError, FileNotFoundError)):  # jsonargparse's many-line wrap
                err, cause = cause, cause.__cause__ or cause.__context__
            raise UserError(str(err)) from None
        self.trainer.callbacks.append(ValidationReport())

    def instantiate_trainer(self, **kwargs) -> Trainer:
        # the model, data and checkpoint checked against each other before the Trainer prints its first line
        self.model.check_data(self.datamodule)
        if self.subcommand is not None:
            kind, ckpt = self.checkpoint_kind
            name = STAGE_DATA[self.subcommand]
            if self.subcommand == "validate" and self.datamodule.val_path is None:
                name = "train_path"  # its held-out episodes
            path = getattr(self.datamodule, name)
            if kind is not None and path is not None:
                check_kind(f"data.{name}", read_frames(f"data.{name}", path), kind, f"the checkpoint {ckpt}")
            self.datamodule.check(self.subcommand)
        return super().instantiate_trainer(**kwargs)


def cli_main(args: Sequence[str] | None = None, run: bool = True) -> PerceptionCLI:
    """Run the LightningCLI on ``args`` (``sys.argv`` when None); with ``run=False`` only build it (no subcommand)."""
    with warnings.catch_warnings():
        # args given from Python (tests, notebooks, benchmarks) while sys.argv holds the caller's own: intended
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter")
        # Lightning's own calls into jsonargparse's deprecated API: nothing a user of this CLI can change
        warnings.filterwarnings("ignore", category=JsonargparseDeprecationWarning)
        return PerceptionCLI(
            ObjectCentricModule,
            TrajectoryFramesDataModule,
            subclass_mode_model=True,
            seed_everything_default=0,
            save_config_kwargs={"overwrite": True},
            auto_configure_optimizers=False,
            parser_kwargs=base_config(LIGHTNING_COMMANDS if run else ()),
            args=args,
            run=run,
        )


def base_config(subcommands: Sequence[str]) -> dict:
    """``configs/base.yaml`` read before any ``--config``: for each subcommand's parser, or the one parser of a
    CLI built without a subcommand."""
    base = {"default_config_files": [str(BASE_CONFIG)]}
    return {command: base for command in subcommands} if subcommands else base


def device(name: str) -> torch.device:
    """A ``--device`` value as a torch device, refused when unknown or not here."""
    try:
        chosen = torch.device(name)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"unknown device {name!r}; e.g. cpu or cuda") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{name}: no CUDA device here; use --device cpu")
    return chosen


def tool_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="daft-perception", description="use a trained perception model")
    sub = parser.add_subparsers(dest="tool", required=True)
    for name, help_text in (("encode", "write per-frame slot features of a dataset"), ("show", "record slot decompositions in Rerun")):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--ckpt", required=True, help="checkpoint of a trained perception model")
        p.add_argument("--data", required=True, help="HDF5 trajectory file")
        p.add_argument("--out", required=True, help="output file (.h5 for encode, .rrd for show)")
        p.add_argument("--overwrite", action="store_true", help="replace --out if it exists (default: refuse)")
        p.add_argument("--resize", action=argparse.BooleanOptionalAction, default=True,
                       help="resize frames of another size to the model's resolution, as in training (default: on)")
        p.add_argument("--device", type=device, default="cpu", help="torch device, e.g. cpu or cuda")
        p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
        if name == "show":
            p.add_argument("--episodes", type=episode_slice, default=slice(0, 1), help="episodes, e.g. 0:2 (default 0)")
    return parser


def resize_mode(opts: argparse.Namespace, frames: TrajectoryDataset, model: ObjectCentricModule,
                checkpoint: dict) -> str | None:
    """The image interpolation to resize ``frames`` (of ``opts.data``) with (None: same size), saying so when it
    resizes."""
    data_size = tuple(frames.image_shape)
    _, h, w = model.image_shape
    if data_size == (h, w):
        return None
    if not opts.resize:
        raise UserError(f"the model expects {h}x{w} images but {opts.data} holds {data_size[0]}x{data_size[1]}; "
                        f"drop --no-resize to resize them")
    interpolation = training_interpolation(checkpoint)
    print(f"resizing {opts.data}'s {data_size[0]}x{data_size[1]} frames to the model's {h}x{w} ({interpolation}, as in "
          f"training)")
    return interpolation


def load_tool_model(opts: argparse.Namespace) -> tuple[dict, ObjectCentricModule]:
    """``--ckpt``'s checkpoint and its model, on ``--device``; a one-line error for anything else."""
    try:
        checkpoint = read_checkpoint(opts.ckpt, map_location=opts.device)
        return checkpoint, model_from_checkpoint(checkpoint, opts.ckpt).to(opts.device)
    except CheckpointError as err:
        raise UserError(f"--ckpt {err}; pass a checkpoint that `daft-perception fit` wrote") from None


def run_tool(args: Sequence[str]) -> None:
    """``encode`` or ``show``: load a checkpoint (weights only) and apply it to a trajectory file of its kind."""
    opts = tool_parser().parse_args(args)
    if opts.threads is not None:
        if opts.threads < 1:
            raise UserError(f"--threads must be at least 1, got {opts.threads}")
        torch.set_num_threads(opts.threads)
    with writing(opts.out, inputs=[opts.data, opts.ckpt], overwrite=opts.overwrite) as tmp:
        checkpoint, model = load_tool_model(opts)
        frames = read_frames("--data", opts.data)
        check_kind("--data", frames, training_kind(checkpoint), f"--ckpt {opts.ckpt}")
        resize = resize_mode(opts, frames, model, checkpoint)
        if opts.tool == "encode":
            encode_file(model, opts.data, tmp, checkpoint=opts.ckpt, resize=resize)
        else:
            episodes = chosen_episodes(opts.episodes, frames.num_episodes, opts.data)
            show_episodes(model, opts.data, episodes, tmp, frames.class_names, resize=resize)
    print(f"wrote {opts.out}")


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point: the help, the ``encode``/``show`` tools, else the LightningCLI subcommands."""
    argv = list(sys.argv[1:] if args is None else args)
    if not argv or argv[0] in ("-h", "--help"):
        print(HELP, end="")
        return 0
    if argv[0] not in TOOLS + LIGHTNING_COMMANDS:
        print(f"daft-perception: error: unknown subcommand {argv[0]!r}; choose one of "
              f"{', '.join(LIGHTNING_COMMANDS + TOOLS)} (see daft-perception --help)", file=sys.stderr)
        return 2
    quiet_lightning()

    def body() -> None:
        if argv[0] in TOOLS:
            run_tool(argv)
        else:
            cli_main(None if args is None else argv)  # None: LightningCLI reads sys.argv itself

    resume = "rerun with --ckpt_path last to resume from the last checkpoint" if argv[0] == "fit" else "nothing was written"
    return run_command(f"daft-perception {argv[0]}", body, resume)


if __name__ == "__main__":
    sys.exit(main())
