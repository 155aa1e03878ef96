"""``daft-perception``: train, evaluate and use object-centric perception models.

    daft-perception fit --config perception/configs/slot_attention_sprites_cpu.yaml
    daft-perception fit --config perception/configs/slot_attention_sprites_cpu.yaml --ckpt_path last   # resume
    daft-perception validate --config CFG --ckpt_path last
    daft-perception test --config CFG --data.test_path datasets/sprites_test.h5 --ckpt_path last
    daft-perception fit --config CFG --rerun.path outputs/train.rrd       # Rerun views at each validation
    daft-perception fit --config CFG --print_config
    daft-perception encode --ckpt CKPT --data FILE.h5 --out FEATURES.h5
    daft-perception show --ckpt CKPT --data FILE.h5 --episodes 0:2 --out slots.rrd

``fit``/``validate``/``test`` are a LightningCLI (any ``ObjectCentricModule`` subclass as ``model.class_path``);
the last checkpoint is written at every validation (``checkpoint.save_last``), also when ``checkpoint.monitor``
keeps a best one. ``encode`` and ``show`` work for any model.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from data import TrajectoryDataset
from perception.checkpoint import model_from_checkpoint, read_checkpoint, training_interpolation
from perception.datamodule import IMAGE_KEYS, TrajectoryFramesDataModule
from perception.encode import encode_file
from perception.object_centric import ObjectCentricModule
from perception.rerun_views import RerunCallback, show_episodes

TOOLS = ("encode", "show")


class LatestCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` whose ``last.ckpt`` is the state at the latest validation.

    Lightning (2.6) writes ``last.ckpt`` only when it also saves a top-k checkpoint, so with a ``monitor`` the
    "last" file stays at the best step and ``--ckpt_path last`` would resume from there, losing every later step.
    """

    def on_validation_end(self, trainer, pl_module) -> None:
        super().on_validation_end(trainer, pl_module)
        if self.save_last and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


class PerceptionCLI(LightningCLI):
    """LightningCLI with a last checkpoint at every validation and a switchable Rerun callback."""

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_lightning_class_args(LatestCheckpoint, "checkpoint")
        parser.set_defaults({"checkpoint.save_last": True})
        parser.add_lightning_class_args(RerunCallback, "rerun")


def cli_main(args: Sequence[str] | None = None, run: bool = True) -> PerceptionCLI:
    """Run the LightningCLI on ``args`` (``sys.argv`` when None); with ``run=False`` only build it (no subcommand)."""
    return PerceptionCLI(
        ObjectCentricModule,
        TrajectoryFramesDataModule,
        subclass_mode_model=True,
        seed_everything_default=0,
        save_config_kwargs={"overwrite": True},
        auto_configure_optimizers=False,
        args=args,
        run=run,
    )


def parse_episodes(text: str) -> list[int]:
    """``"0:2"`` -> [0, 1]; ``"3"`` -> [3]; ``"0,4"`` -> [0, 4]."""
    try:
        if ":" in text:
            start, stop = (int(x) for x in text.split(":"))
            episodes = list(range(start, stop))
        else:
            episodes = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"episodes must look like 0:2, 3 or 0,4; got {text!r}") from None
    if not episodes or min(episodes) < 0:
        raise argparse.ArgumentTypeError(f"episodes must be a non-empty range of indices >= 0; got {text!r}")
    return episodes


def tool_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="daft-perception", description="use a trained perception model")
    sub = parser.add_subparsers(dest="tool", required=True)
    for name, help_text in (("encode", "write per-frame slot features of a dataset"), ("show", "record slot decompositions in Rerun")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--ckpt", required=True, help="checkpoint of a trained perception model")
        p.add_argument("--data", required=True, help="HDF5 trajectory file")
        p.add_argument("--out", required=True, help="output file (.h5 for encode, .rrd for show)")
        p.add_argument("--resize", action="store_true", help="resize frames to the model's resolution, as in training")
        p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
        if name == "show":
            p.add_argument("--episodes", type=parse_episodes, default=[0], help="episodes, e.g. 0:2 (default 0)")
    return parser


def run_tool(args: Sequence[str]) -> None:
    """``encode`` or ``show``: load a checkpoint (weights only) and apply it to a trajectory file."""
    opts = tool_parser().parse_args(args)
    checkpoint = read_checkpoint(opts.ckpt, map_location=opts.device)
    model: ObjectCentricModule = model_from_checkpoint(checkpoint, opts.ckpt).to(torch.device(opts.device))
    resize = training_interpolation(checkpoint) if opts.resize else None
    if opts.tool == "encode":
        path = encode_file(model, opts.data, opts.out, checkpoint=opts.ckpt, resize=resize)
        print(f"wrote {path}")
    else:
        class_names = TrajectoryDataset(opts.data, keys=IMAGE_KEYS).class_names
        show_episodes(model, opts.data, opts.episodes, opts.out, class_names, resize=resize)
        print(f"wrote {opts.out}")


def main(args: Sequence[str] | None = None) -> None:
    """Console entry point: ``encode``/``show`` tools, else the LightningCLI subcommands."""
    argv = list(sys.argv[1:] if args is None else args)
    if argv and argv[0] in TOOLS:
        try:
            run_tool(argv)
        except (ValueError, FileNotFoundError) as err:
            raise SystemExit(f"daft-perception {argv[0]}: error: {err}") from None
    else:
        cli_main(None if args is None else argv)  # None: LightningCLI reads sys.argv itself


if __name__ == "__main__":
    main()
