"""``daft-worldmodel``: ``fit | validate | test`` (LightningCLI), ``show`` (Rerun) and ``synthetic`` (data).

    daft-worldmodel synthetic --out datasets/synthetic_single.h5 --objects 1 --episodes 300 --seed 0
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --ckpt_path last   # resume
    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --rerun.path step1.rrd   # curves, graphs
    daft-worldmodel show --ckpt CKPT --data FILE.h5 --episodes 0:2 --out graphs.rrd
    daft-worldmodel show --ckpt CKPT --data ENCODED.h5 --features-key slots --out slots.rrd   # pixel mode
"""

from __future__ import annotations

import argparse
import sys

from lightning.pytorch.cli import LightningCLI

from worldmodel.datamodule import SymbolicTrajectoryData
from worldmodel.rerun_training import RerunTraining
from worldmodel.training import WorldModelModule


class WorldModelCLI(LightningCLI):
    """LightningCLI with the data layout linked into the model and a switchable Rerun log of the training."""

    def add_arguments_to_parser(self, parser) -> None:
        parser.link_arguments("data.data_spec", "model.init_args.data_spec", apply_on="instantiate")
        parser.add_lightning_class_args(RerunTraining, "rerun")


def cli_main(args: list[str] | None = None) -> WorldModelCLI:
    """Run a LightningCLI subcommand (``fit``, ``validate``, ``test``, ``predict``)."""
    return WorldModelCLI(
        WorldModelModule, SymbolicTrajectoryData, subclass_mode_model=True,
        save_config_kwargs={"overwrite": True}, args=args,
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
    parser.add_argument("--objects", default="1", help="objects per episode: a count or a range low:high")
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
    low, _, high = args.objects.partition(":")
    objects = int(low) if not high else (int(low), int(high))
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


def main(args: list[str] | None = None) -> None:
    """Console entry point."""
    args = sys.argv[1:] if args is None else list(args)
    if args and args[0] == "show":
        from worldmodel.show import main as show_main

        show_main(args[1:])
    elif args and args[0] == "synthetic":
        synthetic_main(args[1:])
    else:
        cli_main(args)
