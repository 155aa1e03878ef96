"""``daft-data``: generate trajectory datasets, summarise them, and view them in Rerun.

    daft-data generate sprites --task object_goal --split train --episodes 200 --steps 50 --seed 0 --out datasets/sprites_train.h5
    daft-data generate sprites --task free --masses 3,12 --frictions 0.3,1.2 --episodes 100 --steps 30 --out datasets/sprites_masses.h5
    daft-data generate stacking --num-blocks 2-6 --split train --episodes 300 --steps 30 --seed 0 --out datasets/stacking_train.h5
    daft-data generate push_switch --push 1,0 --switch 0,1 --episodes 400 --steps 100 --out datasets/push_switch_single.h5
    daft-data info datasets/sprites_train.h5
    daft-data show datasets/sprites_train.h5 --episodes 0:3 --out sprites.rrd
    daft-data demo
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from data.datasets.generate import GenerationSettings, generate_dataset
from data.datasets.summary import summarise
from data.envs.sprites_tasks import DEFAULT_TASK
from data.errors import Parser, UserError, run_command
from data.output import writing
from data.ranges import episode_slice

#: Scene name -> (Gymnasium id, the scene option that caps an episode's steps).
SCENES = {"sprites": ("daft/Sprites-v0", "max_steps"), "stacking": ("daft/Stacking-v0", "max_steps"),
          "push_switch": ("daft/PushSwitch-v0", "max_steps")}
#: The scene-specific options and the scenes that read them; given to another scene, they would be ignored and
#: mislabel the file.
OPTION_SCENES = {"task": ("sprites",), "num_objects": ("sprites",), "masses": ("sprites", "push_switch"),
                 "frictions": ("sprites", "push_switch"), "num_blocks": ("stacking",), "push": ("push_switch",),
                 "switch": ("push_switch",)}


def _count_choices(text: str) -> list[int]:
    """``"4"`` -> [4]; ``"2-6"`` -> [2, 3, 4, 5, 6]; ``"3,5,7"`` -> [3, 5, 7]."""
    try:
        if "-" in text:
            lo, hi = (int(v) for v in text.split("-"))
            values = list(range(lo, hi + 1))
        else:
            values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N, LO-HI or N,N,...; got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"empty range {text!r}")
    return values


def _float_choices(text: str) -> list[float]:
    """``"3,5.5,12"`` -> [3.0, 5.5, 12.0]."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,X,...; got {text!r}") from None


def _push_switch_counts(push: list[int], switch: list[int]) -> list[list[int]]:
    """``--push`` and ``--switch`` lists -> the (boxes, switches) pairs drawn per episode: zipped, a single value
    repeated (``--push 1,0,2,0 --switch 0,1,0,2`` is the paper's four training tasks)."""
    if len(push) > 1 and len(switch) > 1 and len(push) != len(switch):
        raise UserError(f"--push and --switch pair up per episode: give them equally many values or one of them a "
                        f"single value, got {len(push)} and {len(switch)}")
    n = max(len(push), len(switch))
    return [[p, s] for p, s in zip(push * n if len(push) == 1 else push, switch * n if len(switch) == 1 else switch)]


def _settings(args: argparse.Namespace) -> GenerationSettings:
    env_id, step_option = SCENES[args.scene]
    for name, scenes in OPTION_SCENES.items():
        if args.scene not in scenes and getattr(args, name) is not None:
            flag = f"--{name.replace('_', '-')}"
            raise UserError(f"{flag}: {' and '.join(scenes)} option, not read by the {args.scene} scene")
    options: dict = {step_option: args.steps, "image_size": args.image_size}
    choices: dict = {}
    if args.split is not None:
        options["split"] = args.split
    if args.scene != "stacking":
        options.update({k: getattr(args, k) for k in ("masses", "frictions") if getattr(args, k) is not None})
    if args.scene == "sprites":
        options["task"] = args.task or DEFAULT_TASK
        if args.num_objects is not None:
            options["num_objects"] = args.num_objects if len(args.num_objects) > 1 else args.num_objects[0]
    elif args.scene == "push_switch":
        pairs = _push_switch_counts(args.push or [1], args.switch or [1])
        if len(pairs) > 1:
            choices["num_push,num_switch"] = pairs
        else:
            options.update(num_push=pairs[0][0], num_switch=pairs[0][1])
    elif args.num_blocks is not None:
        if len(args.num_blocks) > 1:
            choices["num_blocks"] = args.num_blocks
        else:
            options["num_blocks"] = args.num_blocks[0]
    return GenerationSettings(env_id, options, args.episodes, args.steps, args.seed, choices)


def _parser() -> argparse.ArgumentParser:
    parser = Parser(prog="daft-data", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="roll out the exploration policy and write an HDF5 dataset (resumable)")
    gen.add_argument("scene", choices=sorted(SCENES))
    gen.add_argument("--out", type=Path, required=True, help="the .h5 file to write")
    gen.add_argument("--episodes", type=int, default=200)
    gen.add_argument("--steps", type=int, default=50, help="steps per episode at most (episodes can end earlier)")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--split", choices=("train", "test"), default=None, help="generalisation preset (scene default: train)")
    gen.add_argument("--image-size", type=int, default=64)
    gen.add_argument("--workers", type=int, default=1)
    gen.add_argument("--overwrite", action="store_true", help="replace a finished file or interrupted run made with other settings")
    gen.add_argument("--task", default=None, help=f"sprites (default {DEFAULT_TASK}): object_goal, object_interaction, object_comparison, property_comparison, or free (no goal: random episodes run to --steps)")
    gen.add_argument("--num-objects", type=_count_choices, default=None, help="sprites: objects besides the agent, N or LO-HI or N,N,...")
    gen.add_argument("--masses", type=_float_choices, default=None, help="sprites, push_switch: per-object mass choices X,X,... (default: the split's, train 4,6,8,10), e.g. unseen values for a test file")
    gen.add_argument("--frictions", type=_float_choices, default=None, help="sprites, push_switch: per-object friction choices X,X,... (default: the split's, train 0.4,0.6,0.8,1.0)")
    gen.add_argument("--num-blocks", type=_count_choices, default=None, help="stacking: blocks, N or LO-HI (drawn per episode)")
    gen.add_argument("--push", type=_count_choices, default=None, help="push_switch: boxes, N or N,N,... paired with --switch per episode (default 1)")
    gen.add_argument("--switch", type=_count_choices, default=None, help="push_switch: switches, N or N,N,... (default 1)")

    info = sub.add_parser("info", help="summarise a dataset")
    info.add_argument("file", type=Path)

    show = sub.add_parser("show", help="write a Rerun recording of some episodes")
    show.add_argument("file", type=Path)
    show.add_argument("--episodes", type=episode_slice, default=slice(0, 3), help="START:STOP (default 0:3)")
    show.add_argument("--out", type=Path, required=True, help="the .rrd file to write")
    show.add_argument("--overwrite", action="store_true", help="replace an existing --out")

    demo = sub.add_parser("demo", help="generate a small sprite dataset and a Rerun recording of it")
    demo.add_argument("--out-dir", type=Path, default=Path("outputs/demo"))
    demo.add_argument("--episodes", type=int, default=20)
    return parser


def _show(file: Path, episodes: slice, out: Path, overwrite: bool) -> None:
    from data.datasets.rerun_view import log_dataset

    with writing(out, inputs=[file], overwrite=overwrite) as tmp:
        log_dataset(file, episodes, tmp)
    print(f"wrote {out}; open it with: rerun {out}")


def _run(args: argparse.Namespace) -> None:
    if args.command == "generate":
        path = generate_dataset(_settings(args), args.out, workers=args.workers, overwrite=args.overwrite)
        print(summarise(path))
    elif args.command == "info":
        print(summarise(args.file))
    elif args.command == "show":
        _show(args.file, args.episodes, args.out, args.overwrite)
    elif args.command == "demo":
        h5 = args.out_dir / "sprites_demo.h5"
        settings = GenerationSettings("daft/Sprites-v0", {"task": "object_interaction", "max_steps": 50}, args.episodes, 50, 0)
        generate_dataset(settings, h5, overwrite=True)  # the demo's own folder: a rerun replaces its files
        print(summarise(h5))
        _show(h5, slice(0, 3), args.out_dir / "sprites_demo.rrd", overwrite=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    resume = "rerun the same command to resume from the finished episodes" if args.command in ("generate", "demo") else "nothing was written"
    return run_command("daft-data", lambda: _run(args), resume)


if __name__ == "__main__":
    sys.exit(main())
