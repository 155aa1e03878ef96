"""``daft-control``: the stacking benchmark, success rate against the number of blocks, and PPO for the sprites
and for Push & Switch.

    daft-control stacking --preset quick --out outputs/control/quick
    daft-control table outputs/control/quick outputs/control/paper
    daft-control stacking --model random scripted oracle nochange MODEL.ckpt --blocks 2 4 6 8 --episodes 20 \\
        --seed 0 1 2 --split test --out outputs/control/paper
    daft-control stacking --model nochange MODEL.ckpt --mode pixel --perception SA.ckpt --readout-data TRAIN.h5 \\
        --blocks 2 4 --episodes 10 --out outputs/control/pixel

    daft-control sprites train --task object_goal --model WM.ckpt --out outputs/sprites/goal  (see `sprites --help`)
    daft-control push-switch train --model real --out outputs/push_switch/real  (see `push-switch --help`)

A model is ``random``, ``scripted`` (the goal-aware planner on the true state), ``oracle`` (CEM with the simulator
as the model), ``nochange`` (CEM with a model that predicts nothing moves) or a ``daft-worldmodel fit`` checkpoint
(CEM with that model). Rerunning the same command after a kill continues from the finished episodes; a run with
more models, blocks, seeds or episodes and the same planner settings reuses the episodes already in ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import torch
from tqdm import tqdm

from control import push_switch_cli
from control.evaluate import NAMED_MODELS, RUN_LIST, BenchmarkSettings, pending_jobs, run_jobs, write_json
from control.models import WorldModelPlanner
from control.results import plot, success_table, summarise, table
from control.sprites_cli import add_parser as add_sprites_parser
from control.sprites_cli import run_eval, run_table, run_train
from data.errors import Parser, UserError, run_command
from data.output import OutputLock, refuse_inputs, writing
from perception.checkpoint import read_checkpoint

SHIPPED = Path(__file__).parent / "checkpoints"
DEMO_MODEL = SHIPPED / "stacking_daft.ckpt"  # made by `make demo-models`


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it (shorter in tables and file names)."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


#: Preset values, used where the command line does not set them.
PRESETS = {
    "quick": {"model": ["random", "scripted", "oracle", _shown(DEMO_MODEL)], "blocks": [2, 3], "episodes": 5,
              "seed": [0], "samples": 100, "oracle_samples": 64, "iterations": 3},
    "paper": {"model": ["random", "scripted", "oracle", "nochange", _shown(DEMO_MODEL)], "blocks": [2, 4, 6, 8],
              "episodes": 20, "seed": [0, 1, 2], "samples": 200, "oracle_samples": 96, "iterations": 3},
}
DEFAULTS = {"model": None, "blocks": [2, 4, 6, 8], "episodes": 20, "seed": [0], "samples": 200,
            "oracle_samples": 96, "iterations": 4}
MAX_BLOCKS = 8


def _parser() -> argparse.ArgumentParser:
    parser = Parser(prog="daft-control", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    st = sub.add_parser("stacking", help="success rate of planners and policies against the number of blocks",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    st.add_argument("--model", nargs="+", default=None, metavar="MODEL",
                    help=f"one row each: {', '.join(NAMED_MODELS)} or a world-model checkpoint path")
    st.add_argument("--blocks", type=int, nargs="+", default=None, help="block counts, 1..8 (default 2 4 6 8)")
    st.add_argument("--episodes", type=int, default=None, help="episodes per model, block count and seed (default 20)")
    st.add_argument("--seed", type=int, nargs="+", default=None, help="evaluation seeds; each gives its own goals")
    st.add_argument("--split", choices=("train", "test"), default="test", help="block masses (default test: unseen)")
    st.add_argument("--mode", choices=("symbolic", "pixel"), default="symbolic",
                    help="what the world models and nochange see: the simulator's attributes, or the slots of the "
                         "camera and goal images (random, scripted and oracle read the simulator in both)")
    st.add_argument("--perception", type=Path, default=None, help="pixel mode: a `daft-perception fit` checkpoint")
    st.add_argument("--readout-data", type=Path, default=None,
                    help="pixel mode: a stacking trajectory file (e.g. the perception training file) on which the "
                         "slot -> attribute read-out is fitted")
    st.add_argument("--samples", type=int, default=None, help="CEM population per iteration (default 200)")
    st.add_argument("--oracle-samples", type=int, default=None,
                    help="the oracle's population (default 96: each candidate is a physics simulation)")
    st.add_argument("--iterations", type=int, default=None, help="CEM iterations per action (default 4)")
    st.add_argument("--horizon", type=int, default=2, help="actions per planned sequence (default 2)")
    st.add_argument("--elite-frac", type=float, default=0.1)
    st.add_argument("--mppi-temperature", type=float, default=None, help="weight the elites as MPPI does")
    st.add_argument("--action-space", choices=("object", "box"), default="object",
                    help="object: pick an object + place (x, y); box: the raw (pick x, y, place x, y)")
    st.add_argument("--workers", type=int, default=1, help="episodes run in parallel processes")
    st.add_argument("--threads", type=int, default=None, help="torch threads per worker (default: cores / workers)")
    st.add_argument("--rerun", type=Path, default=None,
                    help="write a Rerun recording of every requested episode (one process; finished ones play again)")
    st.add_argument("--preset", choices=sorted(PRESETS), default=None,
                    help="quick: what `make demo` runs; paper: the full table. Flags given override it")
    st.add_argument("--out", type=Path, required=True, help="directory for results.json, the plot and the episodes")
    add_sprites_parser(sub)
    push_switch_cli.add_parser(sub)
    tab = sub.add_parser("table", help="print the markdown table of one or more results.json files, rows in order")
    tab.add_argument("results", type=Path, nargs="+", help="results.json files (or their directories)")
    tab.add_argument("--by-blocks", action="store_true", help="success rates only, one column per block count")
    tab.add_argument("--name", action="append", default=[], metavar="MODEL=NAME", help="a model's name in the table")
    st.add_argument("--overwrite", action="store_true",
                    help="replace the episodes in --out made with other settings, and an existing --rerun file")
    return parser


def _fingerprint(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _check_model(name: str, blocks: list[int]) -> None:
    """Refuse a model that cannot be planned with, before anything is written."""
    if name in NAMED_MODELS:
        return
    path = Path(name)
    if not path.is_file():
        hint = "" if path.suffix == ".ckpt" else f"unknown model {name!r}: "
        raise UserError(f"{hint}no world-model checkpoint at {name}; give one of {', '.join(NAMED_MODELS)} or a "
                        f"`daft-worldmodel fit` checkpoint" + (" (`make demo-models` makes the shipped one)"
                                                               if path.resolve() == DEMO_MODEL.resolve() else ""))
    try:
        checkpoint = read_checkpoint(path)
    except ValueError as error:
        raise UserError(f"{error}: is the file complete?") from None
    if isinstance(checkpoint, dict) and "model_class" in checkpoint:
        raise UserError(f"{name} is a daft-perception checkpoint: pass it as --perception with --mode pixel, and a "
                        f"world model as --model")
    try:
        limit = WorldModelPlanner.load(path).max_objects
    except ValueError as error:  # a model the planner cannot read positions from, or another package's file
        raise UserError(f"{name}: {error}") from None
    if limit is not None and max(blocks) > limit:
        raise UserError(f"{name} takes at most {limit} objects (an MLP baseline's fixed slots): run it with --blocks "
                        f"up to {limit}")


def _check_pixel_inputs(args: argparse.Namespace) -> list[Path]:
    """The pixel mode's input files, checked; none in symbolic mode."""
    given = [p for p in (args.perception, args.readout_data) if p is not None]
    if args.mode == "symbolic":
        if given:
            raise UserError("--perception and --readout-data are read in --mode pixel only")
        return []
    if len(given) < 2:
        raise UserError("--mode pixel needs --perception (a `daft-perception fit` checkpoint) and --readout-data (a "
                        "stacking trajectory file with ground truth, e.g. the one the perception model trained on)")
    missing = [p for p in given if not p.is_file()]
    if missing:
        raise UserError(f"no such file: {missing[0]}")
    from control.pixel import load_perception

    try:
        load_perception(args.perception)
    except (ValueError, FileNotFoundError, TypeError) as error:
        raise UserError(f"--perception: {error}") from None
    return given


def settings_from(args: argparse.Namespace) -> tuple[BenchmarkSettings, list[Path]]:
    """The run's settings, checked, and its input files."""
    preset = PRESETS.get(args.preset, {})
    value = {k: getattr(args, k) if getattr(args, k) is not None else preset.get(k, DEFAULTS[k]) for k in DEFAULTS}
    if not value["model"]:
        raise UserError("give --model (e.g. --model random scripted oracle) or --preset quick")
    bad = [b for b in value["blocks"] if not 1 <= b <= MAX_BLOCKS]
    if bad:
        raise UserError(f"--blocks {bad[0]}: the stacking scene holds 1 to {MAX_BLOCKS} blocks")
    if value["episodes"] < 1:
        raise UserError(f"--episodes must be >= 1, got {value['episodes']}")
    if args.workers < 1 or (args.threads is not None and args.threads < 1):
        raise UserError("--workers and --threads must be >= 1")
    for name in value["model"]:
        _check_model(name, value["blocks"])
    inputs = [Path(m) for m in value["model"] if m not in NAMED_MODELS] + _check_pixel_inputs(args)
    try:
        settings = BenchmarkSettings(
            models=tuple(dict.fromkeys(value["model"])), blocks=tuple(dict.fromkeys(value["blocks"])),
            episodes=value["episodes"], split=args.split, mode=args.mode, seeds=tuple(dict.fromkeys(value["seed"])),
            samples=value["samples"], oracle_samples=value["oracle_samples"], iterations=value["iterations"],
            horizon=args.horizon, elite_frac=args.elite_frac, mppi_temperature=args.mppi_temperature,
            action_space=args.action_space,
            perception=None if args.perception is None else f"{args.perception}#{_fingerprint(args.perception)}",
            readout_data=None if args.readout_data is None else f"{args.readout_data}#{_fingerprint(args.readout_data)}",
            fingerprints={m: _fingerprint(Path(m)) for m in value["model"] if m not in NAMED_MODELS})
        for model in settings.models:
            settings.cem_config(model)
    except ValueError as error:
        raise UserError(str(error)) from None
    if args.horizon < 1:
        raise UserError(f"--horizon must be >= 1, got {args.horizon}")
    if args.out.is_file():
        raise UserError(f"--out {args.out} is a file; give the folder of the run")
    for path in (args.out / "results.json", args.out / "success_vs_blocks.png"):
        refuse_inputs(path, inputs)
    if args.rerun is not None:
        refuse_inputs(args.rerun, inputs, "--rerun")
    return settings, inputs


def _claim_out(out: Path, settings: BenchmarkSettings, overwrite: bool) -> OutputLock:
    """Lock ``out`` for this run and check (or record) its settings; returns the held lock."""
    lock = OutputLock(out)
    lock.acquire()
    try:
        _check_recorded(out, settings, overwrite)
    except BaseException:
        lock.release()
        raise
    return lock


def _check_recorded(out: Path, settings: BenchmarkSettings, overwrite: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    recorded = out / "settings.json"
    if recorded.is_file():
        try:
            previous = {k: v for k, v in json.loads(recorded.read_text()).items() if k not in RUN_LIST}
        except (json.JSONDecodeError, AttributeError):
            previous = None
        if previous != settings.how():
            if not overwrite:
                changed = sorted(k for k in settings.how() if (previous or {}).get(k) != settings.how()[k])
                raise UserError(f"{out} holds episodes planned with other settings ({', '.join(changed)}); choose "
                                f"another --out, or --overwrite to replace them")
            shutil.rmtree(out / "episodes", ignore_errors=True)
            (out / "readout.npz").unlink(missing_ok=True)
    write_json(recorded, settings.to_json())


def _readout(settings: BenchmarkSettings, out: Path) -> Path | None:
    """Pixel mode: the slot read-out, fitted once per run directory (``DIR/readout.npz``)."""
    if settings.mode != "pixel":
        return None
    path = out / "readout.npz"
    if not path.is_file():
        from control.pixel import SlotReadout, load_perception

        model, resize = load_perception(settings.perception_path)
        print(f"fitting the slot read-out on {settings.readout_path} ...", flush=True)
        SlotReadout.fit(model, settings.readout_path, resize).save(path)
    return path


def stacking(args: argparse.Namespace) -> None:
    settings, inputs = settings_from(args)
    with contextlib.ExitStack() as stack:
        if args.rerun is not None:  # first: a refused recording leaves --out as it was
            rerun_tmp = stack.enter_context(writing(args.rerun, inputs, args.overwrite, flag="--rerun"))
        stack.callback(_claim_out(args.out, settings, args.overwrite).release)
        records, jobs = pending_jobs(settings, args.out)
        readout = _readout(settings, args.out)
        recorder = None
        if args.rerun is not None:  # a recording shows every requested episode: finished ones are played again
            from control.recording import EpisodeRecorder

            records, jobs = [], pending_jobs(settings, args.out, include_done=True)[1]
            recorder = EpisodeRecorder(rerun_tmp, [job[:4] for job in jobs])
        threads = args.threads or max(1, torch.get_num_threads() // args.workers)
        with tqdm(total=len(records) + len(jobs), initial=len(records), unit="episode", desc="stacking",
                  dynamic_ncols=True) as bar:
            for record in run_jobs(settings, jobs, args.out, args.workers, threads, recorder, readout):
                records.append(record)
                mine = [r["success"] for r in records
                        if (r["model"], r["blocks"]) == (record["model"], record["blocks"])]
                bar.set_postfix_str(f"{record['model'][-24:]} {record['blocks']} blocks: success {sum(mine)}/{len(mine)}")
                bar.update()
        rows = summarise(records, settings)
        results = {"settings": settings.to_json(), "rows": rows}
        if readout is not None:
            from control.pixel import SlotReadout

            fitted = SlotReadout.load(readout)
            results["readout"] = {"position_error": fitted.position_error, "frames": fitted.frames,
                                  "identity_accuracy": fitted.identity_accuracy}
            print(f"slot read-out: position error {fitted.position_error:.2f} block widths on held-out frames; "
                  f"goal matching {fitted.identity_accuracy:.2f} of the objects right")
        write_json(args.out / "results.json", results)
        plot(rows, args.out / "success_vs_blocks.png",
             f"stacking, {settings.split} split, {settings.mode} mode, {len(settings.seeds)} seed(s)")
        print(table(rows))
        print(f"wrote {args.out / 'results.json'} and {args.out / 'success_vs_blocks.png'}")
        if recorder is not None:
            recorder.close()
    if args.rerun is not None:  # renamed onto its name as the block closed
        print(f"wrote {args.rerun}; open it with: rerun {args.rerun}")


def print_table(paths: list[Path], by_blocks: bool = False, names: Sequence[str] = ()) -> None:
    rows = []
    for path in paths:
        path = path / "results.json" if path.is_dir() else path
        try:
            rows += json.loads(path.read_text())["rows"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
            raise UserError(f"{path}: not a daft-control results file ({type(error).__name__})") from None
    renames = dict(n.split("=", 1) for n in names if "=" in n)
    if len(renames) != len(names):
        raise UserError(f"--name takes MODEL=NAME, got {[n for n in names if '=' not in n][0]!r}")
    if by_blocks:
        print(success_table(rows, renames))
    else:
        print(table([{**r, "model": renames.get(r["model"], r["model"])} for r in rows]))


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "table":
        return run_command("daft-control", lambda: print_table(args.results, args.by_blocks, args.name))
    if args.command == "sprites":
        verbs = {"train": run_train, "eval": run_eval, "table": run_table}
        return run_command("daft-control", lambda: verbs[args.verb](args))
    if args.command == "push-switch":
        verbs = {"train": push_switch_cli.run_train, "eval": push_switch_cli.run_eval, "table": push_switch_cli.run_table}
        return run_command("daft-control", lambda: verbs[args.verb](args))
    return run_command("daft-control", lambda: stacking(args),
                       "run the same command again to continue from the finished episodes")


if __name__ == "__main__":
    sys.exit(main())
