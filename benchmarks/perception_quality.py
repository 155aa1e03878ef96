"""Perception quality against wall-clock time: FG-ARI curves over seeds, classifier accuracy, tracking consistency.

    daft-bench perception quality --config perception/configs/slot_attention_sprites_cpu.yaml \\
        --minutes 30 --seeds 0 1 2 --out outputs/quality_sprites
    daft-bench perception quality --config CFG --merge RUN0/runs.json RUN1/runs.json --out DIR

Each seed trains the config for ``--minutes`` of wall-clock time (``trainer.max_time``), recording the
validation metrics (held-out episodes) against elapsed minutes, then scores the last checkpoint on validation
and on ``data.test_path`` (the test split) when it exists, and on the test split also the checkpoint kept for
its best validation FG-ARI when the config keeps one (``checkpoint.monitor``). Writes ``runs.json`` (the curves)
and ``fg_ari_vs_minutes.png`` to ``--out`` besides the results, and prints mean +- std over seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import lightning.pytorch as pl
import numpy as np

from perception.cli import cli_main

METRICS = ("val/fg_ari", "val/mse", "val/class_acc", "val/tracking")


class WallClockCurve(pl.Callback):
    """Records the validation metrics with the wall-clock minutes since training started."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.points: list[dict[str, float]] = []

    def on_train_start(self, trainer, pl_module) -> None:
        self.start = time.perf_counter()

    def on_validation_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        point = {"minutes": (time.perf_counter() - self.start) / 60, "step": trainer.global_step}
        point.update({k: float(v) for k, v in trainer.callback_metrics.items() if k in METRICS})
        self.points.append(point)
        print(f"  {point['minutes']:6.1f} min step {point['step']:6d} " + " ".join(f"{k}={point.get(k, float('nan')):.3f}" for k in METRICS), flush=True)


def run_seed(config: str, seed: int, minutes: float, out_dir: Path, extra: list[str]) -> dict:
    ckpt_dir = out_dir / f"seed{seed}"
    h, rem = divmod(int(minutes * 60), 3600)
    args = ["--config", config, "--seed_everything", str(seed), "--trainer.max_time", f"00:{h:02d}:{rem // 60:02d}:{rem % 60:02d}",
            "--trainer.logger", "false", "--trainer.enable_progress_bar", "false", "--checkpoint.dirpath", str(ckpt_dir), *extra]
    cli = cli_main(args, run=False)
    curve = WallClockCurve()
    cli.trainer.callbacks.append(curve)
    cli.trainer.fit(cli.model, cli.datamodule)
    cli.trainer.callbacks.remove(curve)  # the scoring below is not a point of the training curve
    final = {k: float(v) for r in cli.trainer.validate(cli.model, cli.datamodule, verbose=False) for k, v in r.items()}
    test, best_test = {}, {}
    best = cli.trainer.checkpoint_callback.best_model_path if cli.trainer.checkpoint_callback.monitor else ""
    if cli.datamodule.test_path and os.path.isfile(cli.datamodule.test_path):
        results = cli.trainer.test(cli.model, cli.datamodule, verbose=False)
        test = {k: v for r in results for k, v in r.items()}
        if best:  # the checkpoint the config keeps for its best val FG-ARI, scored on data it was not chosen on
            results = cli.trainer.test(cli.model, cli.datamodule, ckpt_path=best, verbose=False, weights_only=True)
            best_test = {k: v for r in results for k, v in r.items()}
    return {"seed": seed, "curve": curve.points, "final_val": final, "test": test, "best_checkpoint": best,
            "best_test": best_test, "steps": cli.trainer.global_step}


def plot(runs: list[dict], path: Path, title: str) -> None:
    """FG-ARI against minutes, one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for run in runs:
        ax.plot([p["minutes"] for p in run["curve"]], [p.get("val/fg_ari", np.nan) for p in run["curve"]],
                label=f"seed {run['seed']}")
    ax.set(xlabel="wall-clock minutes", ylabel="validation FG-ARI", title=title, ylim=(0, 1))
    ax.legend()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def row(run: dict) -> dict:
    """One results row per seed: the final validation, test and best-checkpoint test metrics."""
    return {"seed": run["seed"], "steps": run["steps"], "threads": run.get("threads"),
            **{f"final {k}": run["final_val"].get(k) for k in METRICS},
            **{k: run["test"].get(k) for k in ("test/fg_ari", "test/class_acc", "test/tracking")},
            **{f"best {k}": run["best_test"].get(k) for k in ("test/fg_ari", "test/class_acc", "test/tracking")}}


def summary(values: list[float]) -> str:
    values = [v for v in values if v == v]
    return f"{np.mean(values):.3f} +- {np.std(values):.3f} (n={len(values)})" if values else "n/a"


#: unknown options are training overrides for the config (``--data.batch_size=16``)
EXTRA_OVERRIDES = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True)
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-clock training budget per seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--merge", nargs="+", metavar="RUNS_JSON",
                        help="train nothing: plot and summarise the runs of these runs.json files (seeds run apart)")


def run(args: argparse.Namespace) -> list[dict]:
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs_path = out_dir / "runs.json"  # the curves, which --merge reads back
    if args.merge:
        runs = [run for path in args.merge for run in json.loads(Path(path).read_text())["runs"]]
        runs_path.write_text(json.dumps({"config": args.config, "merged": args.merge, "runs": runs}, indent=1))
    else:
        runs = []
        for seed in args.seeds:
            print(f"seed {seed}: training {args.minutes} min with {args.config}", flush=True)
            runs.append({**run_seed(args.config, seed, args.minutes, out_dir, args.overrides), "threads": args.threads})
            runs_path.write_text(json.dumps({"config": args.config, "minutes": args.minutes, "runs": runs}, indent=1))
    threads = [run.get("threads") for run in runs]
    threads_label = f"threads per seed {'/'.join(map(str, threads))}" if None not in threads else "threads not recorded"
    plot(runs, out_dir / "fg_ari_vs_minutes.png", f"{Path(args.config).stem}, {threads_label}")
    print(f"\n{args.config}: {len(runs)} seed(s); steps {[r['steps'] for r in runs]}")
    for key in METRICS:
        print(f"  final {key:<16} {summary([r['final_val'].get(key, float('nan')) for r in runs])}")
    for label, part in (("", "test"), ("best checkpoint ", "best_test")):
        for key in ("test/fg_ari", "test/class_acc", "test/tracking"):
            print(f"  {label}{key:<22} {summary([r[part].get(key, float('nan')) for r in runs])}")
    print(f"wrote {runs_path} and {out_dir / 'fg_ari_vs_minutes.png'}")
    return [row(run) for run in runs]
