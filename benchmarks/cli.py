"""``daft-bench``: every speed and quality benchmark as one command, ``daft-bench GROUP NAME [options]``.

Each benchmark is a module of this package with ``add_arguments(parser)`` and ``run(args) -> rows`` (a list of flat
dicts, one per measured cell). This command adds the options every benchmark shares (``--threads``, ``--out``,
``--overwrite``), prints the rows as a markdown table and writes ``OUT/results.json``:

    {"benchmark": "GROUP NAME", "argv": [...], "settings": {option: value}, "rows": [{...}, ...],
     "seconds": wall time, "finished": ISO time, "torch": version, "threads": N}

``daft-bench table RESULTS.json ...`` prints the table of earlier runs again. Modules are imported only when their
benchmark runs, so ``--help`` is fast.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from data.errors import Parser, UserError, run_command
from data.output import writing

#: group -> name -> (module, one-line description).
BENCHMARKS: dict[str, dict[str, tuple[str, str]]] = {
    "speed": {
        "env": ("benchmarks.env_speed", "scene steps/s (sprites against Spriteworld, stacking, Push & Switch), dataset-writing throughput"),
        "stacking": ("benchmarks.stacking_speed", "stacking transitions/s, lean against default MuJoCo rendering"),
        "perception": ("benchmarks.perception_speed", "Slot Attention and AIR training throughput and peak memory"),
        "worldmodel": ("benchmarks.worldmodel_speed", "world-model training steps/s, rollout and infer time"),
    },
    "perception": {
        "quality": ("benchmarks.perception_quality", "FG-ARI, class accuracy, tracking against wall-clock minutes"),
        "classes": ("benchmarks.perception_classes", "classifier accuracy on clean, merged and partial slots"),
        "segments": ("benchmarks.perception_segments", "where FG-ARI is lost: merged, split, background pixels"),
        "tracking": ("benchmarks.perception_tracking", "slot tracking of encode_sequence against its settings"),
        "air": ("benchmarks.air_quality", "AIR counting accuracy, position error, FG-ARI"),
    },
    "worldmodel": {
        "recovery": ("benchmarks.worldmodel_recovery", "synthetic graph recovery of steps 1 and 2.1 (SHD, F1)"),
        "interactions": ("benchmarks.worldmodel_interactions", "synthetic step 2.2: edges, patterns, theta"),
        "comparison": ("benchmarks.worldmodel_comparison", "open-loop error of DAFT, ablations and baselines"),
        "scenes": ("benchmarks.worldmodel_scene_interactions", "every model on sprite or stacking scene files"),
        "landing": ("benchmarks.worldmodel_landing", "stacking: where a model puts the moved block, one step ahead"),
    },
    "control": {
        "planning-cost": ("benchmarks.control_planning_cost", "seconds per planned action against blocks and B"),
        "imagination": ("benchmarks.imagination_speed", "sprites: imagined against real transitions per second"),
        "ppo-anchor": ("benchmarks.ppo_anchor", "sprites: our PPO against stable-baselines3's at an equal budget"),
    },
}


class BenchmarkError(UserError):
    """A results file or folder the user can fix; printed as one line."""


def _top_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="daft-bench", description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(f"  {f'daft-bench {g} {n}':34s} {d}" for g, names in BENCHMARKS.items() for n, (_, d) in names.items())
        + f"\n  {'daft-bench table RESULTS.json ...':34s} the table of earlier runs")
    groups = parser.add_subparsers(dest="group", required=True, metavar="GROUP")
    for group, names in BENCHMARKS.items():
        sub = groups.add_parser(group, help=", ".join(names), formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(f"  {n:14s} {d}" for n, (_, d) in names.items()))
        sub.add_argument("name", choices=list(names), metavar="NAME", help=" | ".join(names))
    groups.add_parser("table", help="print the rows of results files as a table", add_help=False)
    return parser


def _bench_parser(group: str, name: str, module) -> argparse.ArgumentParser:
    parser = Parser(prog=f"daft-bench {group} {name}", description=module.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    shared = parser.add_argument_group("shared by every benchmark")
    shared.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    shared.add_argument("--out", type=Path, default=Path("outputs/bench") / f"{group}_{name.replace('-', '_')}",
                        help="folder for results.json and any figure (default outputs/bench/GROUP_NAME)")
    shared.add_argument("--overwrite", action="store_true", help="replace an existing OUT/results.json")
    module.add_arguments(parser)
    return parser


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table, columns in first-seen order; floats to 4 significant digits."""
    columns = list(dict.fromkeys(key for row in rows for key in row))

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.4g}"
        return "-" if value is None else str(value)
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(row.get(c)) for c in columns) + " |" for row in rows]
    return "\n".join(lines)


def _table(paths: list[str]) -> None:
    if not paths or paths[0] in ("-h", "--help"):
        print("usage: daft-bench table RESULTS.json [RESULTS.json ...]\n\nPrints each file's rows as a markdown table.")
        return
    for path in paths:
        try:
            record = json.loads(Path(path).read_text())
            rows = record["rows"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise BenchmarkError(f"{path}: not a daft-bench results file ({error}); make one with daft-bench GROUP NAME") from None
        print(f"{record.get('benchmark', path)} ({path})\n\n{markdown_table(rows)}\n")


def run_benchmark(group: str, name: str, argv: list[str]) -> dict[str, Any]:
    module = importlib.import_module(BENCHMARKS[group][name][0])
    parser = _bench_parser(group, name, module)
    if getattr(module, "EXTRA_OVERRIDES", False):  # the rest of the command line goes to a training config
        args, args.overrides = parser.parse_known_args(argv)
    else:
        args = parser.parse_args(argv)
    if args.threads < 1:
        raise BenchmarkError(f"--threads must be at least 1, got {args.threads}")
    if args.out.is_file():
        raise BenchmarkError(f"--out {args.out} is a file; give the folder for results.json")
    out = args.out / "results.json"
    import torch

    # held for the whole run: the folder is this run's (a second one is refused), results.json appears at the end
    with writing(out, overwrite=args.overwrite) as tmp:
        torch.set_num_threads(args.threads)
        start = time.perf_counter()
        rows = module.run(args)
        record = {"benchmark": f"{group} {name}", "argv": argv,
                  "settings": {k: v for k, v in vars(args).items() if k != "overwrite"}, "rows": rows,
                  "seconds": round(time.perf_counter() - start, 1),
                  "finished": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  "torch": torch.__version__, "threads": args.threads}
        tmp.write_text(json.dumps(record, indent=1, default=str))
    if rows:
        print("\n" + markdown_table(rows))
    print(f"wrote {out}")
    return record


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)

    def body() -> None:
        if argv[:1] == ["table"]:
            _table(argv[1:])
        else:
            top = _top_parser().parse_args(argv[:2])  # GROUP NAME; the benchmark's own parser takes the rest
            run_benchmark(top.group, top.name, argv[2:])

    return run_command("daft-bench", body)


if __name__ == "__main__":
    sys.exit(main())
