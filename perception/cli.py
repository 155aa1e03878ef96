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
from jsonargparse._deprecated import JsonargparseDeprecationWarning
from lightning.pytorch import Callback
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from tqdm import tqdm

from data import TrajectoryDataset
from data.errors import UserError, run_command
from data.lightning_cli import CheckedCLI
from data.ranges import chosen_episodes, episode_slice
from perception.checkpoint import model_from_checkpoint, read_checkpoint, training_interpolation
from perception.datamodule import IMAGE_KEYS, TrajectoryFramesDataModule
from perception.encode import encode_file
from perception.object_centric import ObjectCentricModule
from perception.rerun_views import RerunCallback, show_episodes

TOOLS = ("encode", "show")
LIGHTNING_COMMANDS = ("fit", "validate", "test")
BASE_CONFIG = Path(__file__).parent / "configs" / "base.yaml"
LIGHTNING_CKPT_NAMES = ("last", "best", "hpc", "registry")  # ckpt_path values Lightning resolves itself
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
    """Drop Lightning's advertising tips and a deprecation warning it raises itself, which the user cannot act on."""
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

    def before_instantiate_classes(self) -> None:
        threads = self._get(self.config, "threads")
        if threads is not None:
            if threads < 1:
                raise UserError(f"--threads must be at least 1, got {threads}")
            torch.set_num_threads(threads)

    def _parse_ckpt_path(self) -> None:
        # Lightning reads the checkpoint here, before any hook: check it first
        subcommand = self.config.get("subcommand")
        ckpt_path = self.config[subcommand].get("ckpt_path") if subcommand else None
        if ckpt_path is not None and str(ckpt_path) not in LIGHTNING_CKPT_NAMES:
            check_checkpoint(str(ckpt_path), self.config[subcommand].model.class_path)
        super()._parse_ckpt_path()

    def instantiate_classes(self) -> None:
        try:
            super().instantiate_classes()
        except (ValueError, FileNotFoundError) as err:  # a constructor refused a setting or a file
            cause = err.__cause__ or err.__context__
            while "\n" in str(err) and isinstance(cause, (ValueError, FileNotFoundError)):  # jsonargparse's many-line wrap
                err, cause = cause, cause.__cause__ or cause.__context__
            raise UserError(str(err)) from None
        self.trainer.callbacks.append(ValidationReport())


def check_checkpoint(path: str, class_path: str) -> None:
    """Raise UserError unless ``path`` is a readable perception checkpoint of the configured model class."""
    try:
        checkpoint = read_checkpoint(path)
    except FileNotFoundError as err:
        raise UserError(f"--ckpt_path: {err}; pass a checkpoint that `daft-perception fit` wrote (under "
                        f"checkpoint.dirpath), or `last` to resume the latest") from None
    except ValueError as err:
        raise UserError(f"--ckpt_path: {err}; pass a complete checkpoint of `daft-perception fit`") from None
    saved = checkpoint.get("hyper_parameters", {}).get("_class_path") or checkpoint.get("model_class")
    if saved is None or "state_dict" not in checkpoint:
        raise UserError(f"--ckpt_path: {path} is not a checkpoint of `daft-perception fit`")
    if saved.rpartition(".")[2] != class_path.rpartition(".")[2]:
        raise UserError(f"--ckpt_path: {path} holds a {saved.rpartition('.')[2]} but the config builds a "
                        f"{class_path.rpartition('.')[2]}; pass the config it was trained with")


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


def tool_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="daft-perception", description="use a trained perception model")
    sub = parser.add_subparsers(dest="tool", required=True)
    for name, help_text in (("encode", "write per-frame slot features of a dataset"), ("show", "record slot decompositions in Rerun")):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--ckpt", required=True, help="checkpoint of a trained perception model")
        p.add_argument("--data", required=True, help="HDF5 trajectory file")
        p.add_argument("--out", required=True, help="output file (.h5 for encode, .rrd for show)")
        p.add_argument("--resize", action=argparse.BooleanOptionalAction, default=True,
                       help="resize frames of another size to the model's resolution, as in training (default: on)")
        p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
        p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
        if name == "show":
            p.add_argument("--episodes", type=episode_slice, default=slice(0, 1), help="episodes, e.g. 0:2 (default 0)")
    return parser


def resize_mode(opts: argparse.Namespace, model: ObjectCentricModule, checkpoint: dict) -> str | None:
    """The image interpolation to resize ``opts.data``'s frames with (None: same size), saying so when it resizes."""
    data_size = tuple(TrajectoryDataset(opts.data, keys=IMAGE_KEYS).image_shape)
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


def run_tool(args: Sequence[str]) -> None:
    """``encode`` or ``show``: load a checkpoint (weights only) and apply it to a trajectory file."""
    opts = tool_parser().parse_args(args)
    if opts.threads is not None:
        if opts.threads < 1:
            raise UserError(f"--threads must be at least 1, got {opts.threads}")
        torch.set_num_threads(opts.threads)
    checkpoint = read_checkpoint(opts.ckpt, map_location=opts.device)
    model: ObjectCentricModule = model_from_checkpoint(checkpoint, opts.ckpt).to(torch.device(opts.device))
    resize = resize_mode(opts, model, checkpoint)
    if opts.tool == "encode":
        path = encode_file(model, opts.data, opts.out, checkpoint=opts.ckpt, resize=resize)
        print(f"wrote {path}")
    else:
        frames = TrajectoryDataset(opts.data, keys=IMAGE_KEYS)
        episodes = chosen_episodes(opts.episodes, frames.num_episodes, opts.data)
        show_episodes(model, opts.data, episodes, opts.out, frames.class_names, resize=resize)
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
