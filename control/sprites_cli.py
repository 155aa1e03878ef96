"""``daft-control sprites train|eval``: PPO for the sprite tasks, in a world model's imagination or on the scene.

    daft-control sprites train --task object_goal --model WM.ckpt --model-data S1.h5 SM.h5 --out outputs/sprites/goal
    daft-control sprites train --task object_goal --model real --real-steps 50000 --out outputs/sprites/goal_real
    daft-control sprites eval --policy outputs/sprites/goal --split train test --episodes 200
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from control.sprite_envs import RealSprites
from control.sprite_tasks import GOAL_TASKS
from control.sprites import (
    CURVE_FILE,
    EVAL_FILE,
    POLICY_FILE,
    RESULTS_FILE,
    ThetaProbe,
    TrainSettings,
    load_policy,
    load_world_model,
    real_success,
    train,
)
from data.errors import UserError
from data.output import OutputLock, refuse_inputs, temporary_name, writing


def add_parser(sub: argparse._SubParsersAction) -> None:
    sprites = sub.add_parser("sprites", help="PPO for the sprite tasks: train in imagination or on the scene, evaluate",
                             description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = sprites.add_subparsers(dest="verb", required=True)
    tr = verbs.add_parser("train", help="train a policy with PPO", description=__doc__,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    tr.add_argument("--task", choices=GOAL_TASKS, required=True)
    tr.add_argument("--model", required=True,
                    help="a `daft-worldmodel fit` checkpoint of the sprite scene (PPO in its imagination), or `real` "
                         "(model-free PPO on the scene)")
    tr.add_argument("--model-data", type=Path, nargs="*", default=[],
                    help="the world model's training files: their transitions are reported as the real steps used")
    tr.add_argument("--reward", choices=("analytic", "learned"), default="analytic",
                    help="imagination's success and failure: the task's rule on the predicted attributes, or a "
                         "relational head learned from --reward-data (beyond the paper's factored reward)")
    tr.add_argument("--reward-data", type=Path, default=None,
                    help="--reward learned: real episodes of the task (`daft-data generate sprites --task TASK`)")
    tr.add_argument("--dense", action="store_true",
                    help="add the scene's dense reward (reward=\"dense\": the decrease of the distance to the target, "
                         "or of the target to the goal), on the real scene and, on the predicted positions, in imagination")
    tr.add_argument("--imagined-steps", type=int, default=1_000_000, help="imagined transitions (default 1M)")
    tr.add_argument("--real-steps", type=int, default=50_000, help="--model real: real transitions (default 50k)")
    tr.add_argument("--envs", type=int, default=256, help="scenes stepped together (default 256)")
    tr.add_argument("--horizon", type=int, default=32, help="steps per PPO iteration; imagination's horizon")
    tr.add_argument("--learning-rate", type=float, default=None, help="Adam's (default 3e-4, annealed)")
    tr.add_argument("--ent-coef", type=float, default=None, help="entropy bonus (default 0.05, the paper's)")
    _add_pixel_arguments(tr, " (the learning curve's episodes, the starts of imagination, model-free PPO's scenes)")
    tr.add_argument("--theta", action="store_true",
                    help="the policy reads each object's latent parameters (a step-2.2 model): imagination draws them "
                         "from the prior; `eval --adapt N` infers them in each new scene")
    tr.add_argument("--eval-every", type=int, default=10, help="PPO iterations between learning-curve points")
    tr.add_argument("--eval-episodes", type=int, default=100, help="real episodes per learning-curve point")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", type=Path, required=True, help="the run's folder")
    tr.add_argument("--overwrite", action="store_true", help="replace a finished run in --out")
    ev = verbs.add_parser("eval", help="success of a trained policy on the real scene")
    ev.add_argument("--policy", type=Path, required=True, help="the --out of `daft-control sprites train`")
    ev.add_argument("--split", nargs="+", choices=("train", "test"), default=["train", "test"])
    ev.add_argument("--episodes", type=int, default=200)
    ev.add_argument("--masses", type=float, nargs="+", default=None, help="per-sprite masses (default the scene's)")
    ev.add_argument("--frictions", type=float, nargs="+", default=None, help="per-sprite frictions")
    ev.add_argument("--adapt", type=int, default=None, metavar="N",
                    help="a policy on theta: infer it in each scene from N trajectories of 10 random steps (step 4; "
                         "their steps are counted); default: the prior mean")
    ev.add_argument("--greedy", action="store_true", help="act with the likeliest action (default: sampled)")
    _add_pixel_arguments(ev, "")
    ev.add_argument("--rerun", type=Path, default=None, metavar="PATH",
                    help="also record --record-episodes episodes of the first split (frames, masks, the arena with the "
                         "agent and its target, actions, rewards) to this .rrd file")
    ev.add_argument("--record-episodes", type=int, default=3)
    ev.add_argument("--seed", type=int, default=0)
    tab = verbs.add_parser("table", help="the markdown table of trained and evaluated runs, one row per evaluation")
    tab.add_argument("runs", type=Path, nargs="+", help="run folders of `sprites train` (with `sprites eval` done)")
    tab.add_argument("--name", action="append", default=[], metavar="RUN=NAME", help="a run's name in the table")


def _add_pixel_arguments(parser: argparse.ArgumentParser, where: str) -> None:
    parser.add_argument("--mode", choices=("symbolic", "pixel"), default="symbolic",
                        help=f"what the policy sees of the real scenes{where}: the simulator's attributes, or the slots "
                             f"of --perception read out (control/sprites_pixel.py)")
    parser.add_argument("--perception", type=Path, default=None,
                        help="--mode pixel: a `daft-perception fit` checkpoint of the sprite scene (Slot Attention or AIR)")
    parser.add_argument("--check-data", type=Path, default=None,
                        help="--mode pixel: a sprite trajectory file with ground truth to score the slot read-out on "
                             "(position error, colour, shape, agent found; in results.json or the eval row)")
    parser.add_argument("--image-size", type=int, default=64,
                        help="--mode pixel: the frame size the scenes render at, that of the perception's training data")


def check_counts(**values: int) -> None:
    """A one-line UserError for the first ``--flag`` count below 1."""
    for name, value in values.items():
        if value < 1:
            raise UserError(f"--{name.replace('_', '-')} must be >= 1, got {value}")


def append_rows(path: Path, rows: list[dict]) -> None:
    """Add ``rows`` to the JSON list in ``path`` under its lock, the file replaced whole; print where."""
    with OutputLock(path):
        previous = json.loads(path.read_text()) if path.is_file() else []
        tmp = temporary_name(path)
        tmp.write_text(json.dumps(previous + rows, indent=1))
        tmp.replace(path)
    print(f"added to {path}")


def run_train(args: argparse.Namespace) -> None:
    check_counts(imagined_steps=args.imagined_steps, real_steps=args.real_steps, envs=args.envs, horizon=args.horizon,
                 eval_every=args.eval_every, eval_episodes=args.eval_episodes)
    if args.model == "real" and args.model_data:
        raise UserError("--model-data counts a world model's data; model-free PPO (--model real) has none")
    if (args.reward == "learned") != (args.reward_data is not None):
        raise UserError("--reward learned needs --reward-data (real episodes of the task), and only it reads them")
    if args.model == "real" and args.reward == "learned":
        raise UserError("--reward learned judges imagined states; model-free PPO (--model real) gets the scene's reward")
    if args.mode == "pixel" and args.theta:
        raise UserError("--theta with --mode pixel: adaptation infers theta from the simulator's states")
    readout = check_pixel(args)[1]
    inputs = [args.model, *args.model_data, args.reward_data] if args.model != "real" else []
    if args.out.is_file():
        raise UserError(f"--out {args.out} is a file; give the run's folder")
    for name in (POLICY_FILE, RESULTS_FILE, CURVE_FILE):
        refuse_inputs(args.out / name, inputs)
    ppo = {k: v for k, v in (("learning_rate", args.learning_rate), ("ent_coef", args.ent_coef)) if v is not None}
    settings = TrainSettings(args.task, args.model, args.seed, args.imagined_steps, args.real_steps,
                             tuple(map(str, args.model_data)), args.envs, args.horizon, args.eval_every,
                             args.eval_episodes, args.theta, args.dense, args.reward,
                             None if args.reward_data is None else str(args.reward_data), ppo,
                             None if args.perception is None else str(args.perception), args.image_size)
    with OutputLock(args.out):
        if (args.out / POLICY_FILE).exists() and not args.overwrite:
            raise UserError(f"{args.out} holds a trained policy; choose another --out, or --overwrite to replace it")
        results = train(settings, args.out, readout=readout)
    if results["reward_head"]:
        head = results["reward_head"]
        print(f"learned reward head, held-out episodes: step agreement {head['agreement']:.3f}, success recall "
              f"{head['success']['recall']:.2f} precision {head['success']['precision']:.2f}, failure recall "
              f"{head['failure']['recall']:.2f} precision {head['failure']['precision']:.2f}")
    last = results["curve"][-1]
    print(f"{args.task}: real success {last['success']:.2f} (train split, {settings.eval_episodes} episodes) after "
          f"{results['imagined_steps']} imagined and {results['real_steps']} real steps")
    print(f"wrote {args.out / POLICY_FILE}, {args.out / RESULTS_FILE} and {args.out / CURVE_FILE}")


def _read(path: Path) -> dict | list:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise UserError(f"{path}: not readable ({type(error).__name__}); run `daft-control sprites train` and "
                        f"`eval` into its folder") from None


def run_table(args: argparse.Namespace) -> None:
    names = dict(n.split("=", 1) for n in args.name if "=" in n)
    lines = ["| run | task | model | reward | real steps | imagined steps | split | masses, frictions | adapt | actions | "
             "seen as | success (95% CI) |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for run in args.runs:
        trained = _read(run / RESULTS_FILE)
        model = trained["settings"]["model"]
        model = "model-free (real scene)" if model == "real" else Path(model).parent.name + "/" + Path(model).name
        settings = trained["settings"]
        reward = ("dense" if settings.get("dense") else "sparse") + (
            "" if model.startswith("model-free") else f", {settings.get('reward', 'analytic')}")
        for row in _read(run / EVAL_FILE):
            unseen = " ".join(f"{k} {row[k]}" for k in ("masses", "frictions") if k in row) or "scene's"
            low, high = row["ci95"]
            lines.append(f"| {names.get(str(run), run.name)} | {trained['settings']['task']} | {model} | {reward} | "
                         f"{trained['real_steps']} | {trained['imagined_steps']} | {row['split']} | {unseen} | "
                         f"{row.get('adapt', 0)} | {row.get('actions', 'sampled')} | {_seen_as(row)} | {row['success']:.3f} "
                         f"({low:.2f}-{high:.2f}) |")
    print("\n".join(lines))


def check_pixel(args: argparse.Namespace) -> tuple:
    """Refuse inconsistent pixel-mode flags. In pixel mode, ``(scenes, scores)``: the factory of scenes seen through
    ``--perception`` and the slot read-out's scores on ``--check-data`` (None without it); ``(RealSprites, None)``
    in symbolic mode."""
    from control.sprites_pixel import pixel_scenes, score_readout

    if args.mode == "symbolic":
        if args.perception is not None or args.check_data is not None:
            raise UserError("--perception and --check-data are for --mode pixel")
        return RealSprites, None
    if args.perception is None:
        raise UserError("--mode pixel needs --perception, a `daft-perception fit` checkpoint of the sprite scene")
    for path in (args.perception, args.check_data):
        if path is not None and not path.is_file():
            raise UserError(f"no file at {path}")
    try:
        scenes, model, resize = pixel_scenes(args.perception, args.image_size)
        scores = None if args.check_data is None else score_readout(model, args.check_data, resize)
    except (ValueError, KeyError, OSError, RuntimeError) as error:
        raise UserError(f"--mode pixel: {error}") from None
    if scores is not None:
        print(f"slot read-out against {args.check_data}: position error {scores['position_error']:.3f} arena units, "
              f"colour {scores['colour_accuracy']:.2f}, shape {scores['class_accuracy']:.2f}, agent found "
              f"{scores['agent_accuracy']:.2f}")
    return scenes, scores


def _seen_as(row: dict) -> str:
    """An eval row's observer: the simulator's attributes, or the perception checkpoint's slots."""
    if row.get("mode", "symbolic") == "symbolic":
        return "attributes"
    return "slots of " + "/".join(Path(row["perception"]).parts[-3:-2])


def run_eval(args: argparse.Namespace) -> None:
    check_counts(episodes=args.episodes, record_episodes=args.record_episodes)
    if args.mode == "pixel" and (args.adapt is not None or args.rerun is not None):
        raise UserError("--mode pixel: --adapt and --rerun read the simulator's states; run them in symbolic mode")
    scenes, readout = check_pixel(args)
    if args.rerun is not None and args.rerun.exists():
        raise UserError(f"--rerun {args.rerun} exists; choose another name")
    policy, task, model = load_policy(args.policy)
    adapter = None
    if policy.theta_dim:
        if args.adapt is not None and args.adapt < 0:
            raise UserError(f"--adapt must be >= 0 trajectories, got {args.adapt}")
        adapter = ThetaProbe(load_world_model(model), trajectories=args.adapt or 0)
    elif args.adapt is not None:
        raise UserError(f"--adapt: the policy in {args.policy} does not read theta (train it with --theta)")
    options = {k: tuple(v) for k, v in (("masses", args.masses), ("frictions", args.frictions)) if v is not None}
    seen = {"mode": "symbolic"} if args.mode == "symbolic" else \
        {"mode": "pixel", "perception": str(args.perception), "readout": readout}
    rows = []
    for split in args.split:
        try:
            row = real_success(policy, task, split, args.episodes, 20_000 + args.seed, adapter=adapter,
                               greedy=args.greedy, scenes=scenes, **options)
        except ValueError as error:  # the scene's own check of the options
            raise UserError(str(error)) from None
        rows.append({**row, **{k: list(v) for k, v in options.items()}, "adapt": args.adapt or 0, **seen})
        low, high = row["ci95"]
        print(f"{task} {split}: success {row['success']:.3f} [{low:.2f}, {high:.2f}] over {args.episodes} episodes, "
              f"{row['actions']} actions")
    if args.rerun is not None:
        from control.sprites_recording import record_episodes

        with writing(args.rerun, [args.policy / POLICY_FILE], flag="--rerun") as tmp:
            outcomes = record_episodes(tmp, policy, task, args.split[0], args.record_episodes, 40_000 + args.seed,
                                       adapter, args.greedy, **options)
        print(f"wrote {args.rerun} ({sum(outcomes)} of {len(outcomes)} recorded episodes succeeded); open it with: "
              f"rerun {args.rerun}")
    path = args.policy / EVAL_FILE
    append_rows(path, rows)

