"""``daft-control push-switch train|eval|table``: PPO on the Push & Switch training tasks, success on the test settings.

    daft-control push-switch train --model WM.ckpt --model-data SINGLE.h5 MULTI.h5 --out outputs/push_switch/daft
    daft-control push-switch train --model real --real-steps 200000 --out outputs/push_switch/real
    daft-control push-switch train --model scripted --out outputs/push_switch/scripted
    daft-control push-switch eval --policy outputs/push_switch/daft --episodes 100
    daft-control push-switch table outputs/push_switch/daft outputs/push_switch/real

Training runs on {1-Push, 1-Switch, 2-Push, 2-Switch} with the training masses and frictions; ``eval`` runs the
paper's eight settings (or ``--settings NAME ...``): combined skills (S), more objects (O), unseen latent
parameters (L).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from control.push_switch import EVAL_FILE, PushSwitchSettings, evaluate, train
from control.set_policy import POOLINGS
from control.sprites import POLICY_FILE, RESULTS_FILE
from control.sprites_cli import append_rows, check_counts
from data.envs.push_switch_tasks import SETTINGS, TRAINING_SETTINGS
from data.errors import UserError
from data.output import OutputLock, refuse_inputs


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("push-switch", help="PPO for Push & Switch: train in imagination or on the scenes, evaluate",
                            description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", required=True)
    tr = verbs.add_parser("train", help="train a policy on the training tasks with PPO", description=__doc__,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    tr.add_argument("--model", required=True,
                    help="a `daft-worldmodel fit` checkpoint of the scene (PPO in its imagination), `real` (model-free "
                         "PPO on the scenes), or `scripted` (no training: the goal-aware reference controller)")
    tr.add_argument("--model-data", type=Path, nargs="*", default=[],
                    help="the world model's training files: their transitions are reported as the real steps used")
    tr.add_argument("--imagined-steps", type=int, default=1_000_000, help="imagined transitions (default 1M)")
    tr.add_argument("--real-steps", type=int, default=200_000, help="--model real: real transitions (default 200k)")
    tr.add_argument("--envs", type=int, default=64, help="scenes stepped together (default 64)")
    tr.add_argument("--horizon", type=int, default=32, help="steps per PPO iteration; imagination's horizon")
    tr.add_argument("--learning-rate", type=float, default=None, help="Adam's (default 3e-4, annealed)")
    tr.add_argument("--pooling", choices=POOLINGS, default="attention",
                    help="the set policy: self-attention over the objects, or the DeepSets mean")
    tr.add_argument("--theta", action="store_true",
                    help="the policy reads each object's theta (a step-2.2 model); `eval --adapt N` infers it")
    tr.add_argument("--eval-every", type=int, default=10, help="PPO iterations between learning-curve points")
    tr.add_argument("--eval-episodes", type=int, default=40, help="real episodes per learning-curve point")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", type=Path, required=True, help="the run's folder")
    tr.add_argument("--overwrite", action="store_true", help="replace a finished run in --out")
    ev = verbs.add_parser("eval", help="success on the test settings")
    ev.add_argument("--policy", type=Path, required=True, help="a run folder of `push-switch train`")
    ev.add_argument("--settings", nargs="+", default=list(SETTINGS), metavar="NAME",
                    help=f"test settings (default: all eight), or training tasks {list(TRAINING_SETTINGS)}")
    ev.add_argument("--episodes", type=int, default=100)
    ev.add_argument("--adapt", type=int, default=None,
                    help="a policy on theta: infer it from N probe trajectories per scene (0: the prior mean)")
    ev.add_argument("--greedy", action="store_true", help="act with the mean action (default: sampled)")
    ev.add_argument("--seed", type=int, default=0)
    ta = verbs.add_parser("table", help="a markdown table of evaluated runs")
    ta.add_argument("runs", type=Path, nargs="+")
    ta.add_argument("--name", action="append", default=[], metavar="RUN=NAME", help="a row label for a run")


def run_train(args: argparse.Namespace) -> None:
    check_counts(imagined_steps=args.imagined_steps, real_steps=args.real_steps, envs=args.envs, horizon=args.horizon,
                 eval_every=args.eval_every, eval_episodes=args.eval_episodes)
    if args.learning_rate is not None and not args.learning_rate > 0:
        raise UserError(f"--learning-rate must be positive, got {args.learning_rate}")
    if (args.out / RESULTS_FILE).exists() and not args.overwrite:
        raise UserError(f"{args.out} holds a finished run; pass --overwrite to replace it or choose another --out")
    refuse_inputs(args.out, [Path(args.model), *args.model_data], "--out")
    if args.model == "scripted":
        train(PushSwitchSettings("scripted"), args.out)
        print(f"wrote {args.out}: the scripted controller, to evaluate with `push-switch eval --policy {args.out}`")
        return
    ppo = {} if args.learning_rate is None else {"learning_rate": args.learning_rate}
    settings = PushSwitchSettings(args.model, args.seed, args.imagined_steps, args.real_steps,
                                  tuple(map(str, args.model_data)), args.envs, args.horizon, args.eval_every,
                                  args.eval_episodes, args.theta, args.pooling, ppo)
    with OutputLock(args.out / POLICY_FILE):
        results = train(settings, args.out)
    print(f"real success on the training tasks {results['curve'][-1]['success']:.2f} after {results['real_steps']} "
          f"real and {results['imagined_steps']} imagined steps; wrote {args.out}")


def run_eval(args: argparse.Namespace) -> None:
    check_counts(episodes=args.episodes)
    rows = evaluate(args.policy, args.settings, args.episodes, args.seed, args.adapt, args.greedy)
    for row in rows:
        low, high = row["ci95"]
        print(f"{row['setting']}: success {row['success']:.3f} [{low:.2f}, {high:.2f}] over {row['episodes']} episodes")
    path = args.policy / EVAL_FILE
    append_rows(path, rows)


def run_table(args: argparse.Namespace) -> None:
    names = dict(item.split("=", 1) for item in args.name if "=" in item)
    runs = {}
    for run in args.runs:
        try:
            trained = json.loads((run / RESULTS_FILE).read_text())
            rows = json.loads((run / EVAL_FILE).read_text())
        except (OSError, ValueError) as error:
            raise UserError(f"{run}: no readable {RESULTS_FILE} and {EVAL_FILE} ({error}); train and eval it first") from None
        runs[names.get(str(run), run.name)] = (trained, {(r["setting"], r.get("adapt", 0)): r for r in rows})
    lines = ["| setting | " + " | ".join(runs) + " |", "|---|" + "---|" * len(runs)]
    order = [*TRAINING_SETTINGS, *SETTINGS]
    keys = sorted({key for _, rows in runs.values() for key in rows}, key=lambda k: (order.index(k[0]), k[1]))
    for setting, adapt in keys:
        cells = []
        for _, rows in runs.values():
            row = rows.get((setting, adapt))
            cells.append("" if row is None else f"{row['success']:.2f} ({row['ci95'][0]:.2f}-{row['ci95'][1]:.2f})")
        lines.append(f"| {setting}{f' (adapt {adapt})' if adapt else ''} | " + " | ".join(cells) + " |")
    budget = [f"{name}: {t['real_steps']} real, {t['imagined_steps']} imagined steps" for name, (t, _) in runs.items()]
    print("\n".join(lines) + "\n\n" + "; ".join(budget))
