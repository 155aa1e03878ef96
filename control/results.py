"""Benchmark results from episode records: rows per (model, blocks), the printed table and the plot."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from control.evaluate import REFERENCE_MODELS, BenchmarkSettings
from data.output import writing

WILSON_Z = 1.959964  # 95% two-sided
STACKED_Z = 1.0  # block widths: a block resting higher than this came to rest on another block


def wilson_interval(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (the plain normal interval is wrong near 0 and 1)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _finite(values: Iterable[float]) -> list[float]:
    return [v for v in values if v is not None and np.isfinite(v)]


def _mean(values: Iterable[float]) -> float | None:
    values = _finite(values)
    return float(np.mean(values)) if values else None


def _median(values: Iterable[float]) -> float | None:
    values = _finite(values)
    return float(np.median(values)) if values else None


def summarise(records: list[dict[str, Any]], settings: BenchmarkSettings) -> list[dict[str, Any]]:
    """One row per (model, blocks) in the settings' order, from the episode records."""
    rows = []
    for model in settings.models:
        for blocks in settings.blocks:
            eps = sorted((r for r in records if r["model"] == model and r["blocks"] == blocks),
                         key=lambda r: r["episode"])
            successes = sum(r["success"] for r in eps)
            low, high = wilson_interval(successes, len(eps))
            steps = [s for r in eps for s in r["step_log"]]
            rows.append({
                "model": model, "blocks": blocks, "split": settings.split,
                "mode": settings.mode,
                "episodes": len(eps), "successes": successes, "success_rate": successes / max(len(eps), 1),
                "ci_low": low, "ci_high": high,
                "success_per_seed": [_mean(r["success"] for r in eps if r["eval_seed"] == seed)
                                     for seed in settings.seeds],
                "final_distance": _mean(r["final_distance"] for r in eps),
                "steps": _mean(r["steps"] for r in eps),
                "seconds_per_action": _mean(r["seconds_per_action"] for r in eps),
                # planners only: how far the model's expectation was from what happened
                "landing_error": _mean(s.get("landing_error") for s in steps),
                # where a model's stacking fails: the height of a block that lands on another one
                "stacked_landing_z_error": _median(abs(s["predicted_landing"][2] - s["real_landing"][2])
                                                   for s in steps if s.get("predicted_landing") is not None
                                                   and s["real_landing"][2] > STACKED_Z),
                "distance_gap": _mean(s["distance"] - s["predicted_distance"] for s in steps
                                      if s.get("predicted_distance") is not None),
            })
    return rows


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: success with its Wilson 95% interval, final distance, steps, seconds per action, the
    planner's landing error."""
    lines = ["| model | mode | blocks | success (95% CI) | final distance (bw) | steps | s / action | landing error (bw) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['mode']} | {r['blocks']} | {r['successes']}/{r['episodes']} = "
                     f"{r['success_rate']:.2f} "
                     f"({r['ci_low']:.2f}-{r['ci_high']:.2f}) | {_fmt(r['final_distance'], '.2f')} | "
                     f"{_fmt(r['steps'], '.1f')} | {_fmt(r['seconds_per_action'], '.3f')} | "
                     f"{_fmt(r['landing_error'], '.2f')} |")
    return "\n".join(lines)


def success_table(rows: list[dict[str, Any]], names: dict[str, str] | None = None) -> str:
    """Markdown table of success rates, one row per (model, mode) and one column per block count."""
    names = names or {}
    blocks = sorted({r["blocks"] for r in rows})
    lines = ["| model | mode | " + " | ".join(f"{b} blocks" for b in blocks) + " |",
             "|---|---|" + "---|" * len(blocks)]
    for model, mode in dict.fromkeys((r["model"], r["mode"]) for r in rows):
        cells = {r["blocks"]: r for r in rows if (r["model"], r["mode"]) == (model, mode)}
        lines.append(f"| {names.get(model, model)} | {mode} | " + " | ".join(
            f"{cells[b]['success_rate']:.2f} ({cells[b]['successes']}/{cells[b]['episodes']})" if b in cells else "-"
            for b in blocks) + " |")
    return "\n".join(lines)


def plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Success rate against the number of blocks, one line per model with its interval as a band; the random and
    scripted rows as dashed reference lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for model in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == model and r["episodes"]]
        if not mine:
            continue
        x = [r["blocks"] for r in mine]
        reference = model in REFERENCE_MODELS
        label = model if len(model) <= 40 else "..." + model[-37:]
        line, = ax.plot(x, [r["success_rate"] for r in mine], "--" if reference else "-o", label=label,
                        color="0.5" if model == "random" else ("0.2" if model == "scripted" else None))
        if not reference:
            ax.fill_between(x, [r["ci_low"] for r in mine], [r["ci_high"] for r in mine], alpha=0.15,
                            color=line.get_color())
    ax.set(xlabel="number of blocks", ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    ax.set_xticks(sorted({r["blocks"] for r in rows}))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    with writing(path, overwrite=True) as tmp:  # a file of the run's own folder
        fig.savefig(tmp)
    plt.close(fig)
