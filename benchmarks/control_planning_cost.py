"""Planning cost of the stacking MPC agent: seconds per real action against the number of blocks and the population.

    daft-bench control planning-cost --models STEP21.ckpt STEP22.ckpt [--blocks 2 4 8] \\
        [--samples 50 100 200 400] [--horizon 2] [--iterations 4] [--actions 5] [--threads 2] [--out DIR]

For each model and block count, a scene of the test split is reset and the agent plans ``--actions`` times from
its first state (each a full CEM run: one model call per iteration on all ``B x H`` candidate steps); the median
seconds per action is reported at the default population (the first of ``--samples`` that equals 200, else the
largest) for every block count, and at every population for the largest block count.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym

import data  # noqa: F401  (registers the scenes)
from control import CEMConfig, MPCAgent, ObjectPickPlace, SymbolicObserver, WorldModelPlanner


def seconds_per_action(planner: WorldModelPlanner, blocks: int, samples: int, args: argparse.Namespace) -> float:
    env = gym.make("daft/Stacking-v0", num_blocks=blocks, split="test", image_size=16)
    obs, info = env.reset(seed=0)
    ob = SymbolicObserver(planner.attribute_names).observe(obs, info)
    agent = MPCAgent(planner, ObjectPickPlace(), CEMConfig(samples=samples, iterations=args.iterations), args.horizon)
    agent.reset(0)
    agent.act(ob)  # warm-up
    times = []
    for _ in range(args.actions):
        start = time.perf_counter()
        agent.act(ob)
        times.append(time.perf_counter() - start)
    env.close()
    return statistics.median(times)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models", nargs="+", required=True, help="world-model checkpoints")
    parser.add_argument("--blocks", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--samples", type=int, nargs="+", default=[50, 100, 200, 400])
    parser.add_argument("--horizon", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--actions", type=int, default=5, help="timed plans per cell (median)")


def run(args: argparse.Namespace) -> list[dict]:
    default = 200 if 200 in args.samples else max(args.samples)
    rows = []
    for path in args.models:
        planner = WorldModelPlanner.load(path)
        kind = type(planner.model.core).__name__
        cells = [(b, default) for b in args.blocks] + [(max(args.blocks), s) for s in args.samples if s != default]
        for blocks, samples in cells:
            seconds = seconds_per_action(planner, blocks, samples, args)
            rows.append({"model": path, "core": kind, "blocks": blocks, "samples": samples, "horizon": args.horizon,
                         "iterations": args.iterations, "seconds_per_action": seconds})
            print(f"{kind:22s} blocks {blocks}  B {samples:4d}  {seconds:.3f} s / action", flush=True)
    return rows
