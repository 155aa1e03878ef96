"""The stacking benchmark's evaluation loop: episodes of one agent on seeded goals, in parallel and resumable.

Episode ``i`` with ``m`` blocks resets the scene with a seed drawn from ``(seed, m, i)`` alone, so every model
meets the same goals, and the planner's own randomness comes from the same triple. Each finished episode is
written to ``DIR/episodes/`` (a temporary name, then a rename), so a rerun after a kill skips it, and so does a
later run that asks for more models, block counts, seeds or episodes with the same planner settings; the results
are computed from those files only, and equal those of an uninterrupted run (up to the timing fields).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import data  # noqa: F401  (registers the scene ids in spawned workers)
from control.actions import ACTION_SPACES
from control.agents import Decision, MPCAgent, RandomAgent, ScriptedAgent
from control.cem import CEMConfig
from control.models import NoChangeModel, SimulatorModel, WorldModelPlanner
from control.observers import SymbolicObserver
from data.envs.stacking_goals import goal_errors
from data.errors import worker_pool
from data.output import writing

REFERENCE_MODELS = ("random", "scripted")  # policies that read the simulator, no planning model
RUN_LIST = ("models", "blocks", "episodes", "seeds", "fingerprints")
NAMED_MODELS = (*REFERENCE_MODELS, "oracle", "nochange")


@dataclass(frozen=True)
class BenchmarkSettings:
    """Everything that determines the benchmark's results; two runs with equal settings give equal episodes."""

    models: tuple[str, ...]
    blocks: tuple[int, ...]
    episodes: int
    split: str = "test"
    mode: str = "symbolic"
    seeds: tuple[int, ...] = (0,)
    samples: int = 200
    oracle_samples: int = 96  # the simulator costs ~15 ms per candidate step, a world model ~1 ms per batch row
    iterations: int = 4
    horizon: int = 2
    elite_frac: float = 0.1
    mppi_temperature: float | None = None
    action_space: str = "object"
    perception: str | None = None  # pixel mode: the perception checkpoint, as PATH#FINGERPRINT
    readout_data: str | None = None  # pixel mode: the file the slot read-out is fitted on, as PATH#FINGERPRINT
    image_size: int = 64
    fingerprints: dict[str, str] = field(default_factory=dict)  # checkpoint -> sha256 prefix: a retrained one differs

    def cem_config(self, model: str) -> CEMConfig:
        samples = self.oracle_samples if model == "oracle" else self.samples
        return CEMConfig(samples=samples, iterations=self.iterations, elite_frac=self.elite_frac,
                         mppi_temperature=self.mppi_temperature)

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}

    @property
    def perception_path(self) -> str:
        return self.perception.rpartition("#")[0]

    @property
    def readout_path(self) -> str:
        return self.readout_data.rpartition("#")[0]

    def how(self) -> dict[str, Any]:
        """The settings that decide an episode's outcome; what to run (models, blocks, seeds, episodes) is not
        among them, so a later run may add to a directory's episodes."""
        return {k: v for k, v in self.to_json().items() if k not in RUN_LIST}


def episode_seed(seed: int, blocks: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, blocks, index]).generate_state(1)[0])


def model_key(model: str, fingerprint: str | None = None) -> str:
    """A file-name-safe name of a model: its own for the named ones; for a checkpoint, its parent and stem (and
    the fingerprint of its contents, so that episodes of a retrained checkpoint are never mistaken for its own)."""
    if model in NAMED_MODELS:
        return model
    path = Path(model)
    return "-".join(p for p in (path.parent.name, path.stem, fingerprint) if p).replace(" ", "_")


def episode_path(out: Path, settings: BenchmarkSettings, model: str, seed: int, blocks: int, index: int) -> Path:
    key = model_key(model, settings.fingerprints.get(model))
    return out / "episodes" / key / f"seed{seed}_blocks{blocks}_episode{index:03d}.json"


class Runner:
    """Builds an agent and observer per model (once per process) and runs episodes with them."""

    def __init__(self, settings: BenchmarkSettings, recorder: Any = None, readout: Path | None = None) -> None:
        self.settings, self.recorder, self.readout = settings, recorder, readout
        self._checkpoints: dict[str, WorldModelPlanner] = {}
        self._perception = None

    def observer(self, attribute_names: tuple[str, ...]):
        """What a world model or ``nochange`` sees: the simulator's attributes, or the read-out of the slots."""
        if self.settings.mode == "symbolic":
            return SymbolicObserver(attribute_names)
        from control.pixel import PixelObserver, SlotReadout, load_perception

        if self._perception is None:
            self._perception = (*load_perception(self.settings.perception_path), SlotReadout.load(self.readout))
        model, resize, readout = self._perception
        return PixelObserver(model, readout, resize, attribute_names)

    def agent_and_observer(self, model: str, env) -> tuple[Any, Any]:
        if model == "random":
            return RandomAgent(), SymbolicObserver(("x", "y", "z"))
        if model == "scripted":
            return ScriptedAgent(), SymbolicObserver(("x", "y", "z"))
        if model == "oracle":  # the simulator plans on its own true state, in either mode
            planning = SimulatorModel(env.unwrapped)
            return self._mpc(model, planning), SymbolicObserver(planning.attribute_names)
        if model == "nochange":
            planning = NoChangeModel()
        else:
            if model not in self._checkpoints:
                self._checkpoints[model] = WorldModelPlanner.load(model)
            planning = self._checkpoints[model]
        return self._mpc(model, planning), self.observer(planning.attribute_names)

    def _mpc(self, model: str, planning) -> MPCAgent:
        s = self.settings
        return MPCAgent(planning, ACTION_SPACES[s.action_space](), s.cem_config(model), s.horizon)

    def run_episode(self, model: str, eval_seed: int, blocks: int, index: int) -> dict[str, Any]:
        """One episode; returns its record (success, steps, final distance, per-step planner diagnostics)."""
        s = self.settings
        seed = episode_seed(eval_seed, blocks, index)
        env = gym.make("daft/Stacking-v0", num_blocks=blocks, split=s.split, image_size=s.image_size)
        try:
            agent, observer = self.agent_and_observer(model, env)
            obs, info = env.reset(seed=seed)
            agent.reset(seed)
            observer.reset(obs, info)
            steps, seconds, terminated, truncated = [], [], False, False
            while not (terminated or truncated):
                ob = observer.observe(obs, info)
                start = time.perf_counter()
                decision = agent.act(ob)
                seconds.append(time.perf_counter() - start)
                obs, _, terminated, truncated, info = env.step(decision.action)
                landing = agent.landing(decision, ob, info["action_target"]) if hasattr(agent, "landing") else None
                steps.append(_step_record(decision, info, landing))
                if self.recorder is not None:
                    self.recorder.log_step(model, eval_seed, blocks, index, len(steps), obs, ob, decision, info,
                                           landing)
            if self.recorder is not None:
                self.recorder.log_final(model, eval_seed, blocks, index, len(steps), observer.observe(obs, info))
        finally:
            env.close()
        return {"model": model, "eval_seed": eval_seed, "blocks": blocks, "episode": index, "reset_seed": seed,
                "success": bool(info["is_success"]),
                "steps": len(steps), "final_distance": float(info["goal_distance"]),
                "seconds_per_action": float(np.mean(seconds)), "step_log": steps}


def _step_record(decision: Decision, info: dict[str, Any], landing: np.ndarray | None) -> dict[str, Any]:
    """Per real step: the action, and for a planner its predicted against the real outcome."""
    record: dict[str, Any] = {"action": [round(float(a), 6) for a in decision.action],
                              "moved": int(info["action_target"]), "distance": float(info["goal_distance"])}
    if decision.predicted_distance is not None:
        record["predicted_distance"] = decision.predicted_distance
        record["planned_cost"] = decision.planned_cost
    if landing is not None:
        real = info["objects"][info["action_target"], :3]
        record["predicted_landing"] = [round(float(v), 6) for v in landing]
        record["real_landing"] = [round(float(v), 6) for v in real]
        record["landing_error"] = float(goal_errors(landing[None], real[None])[0])
    return record


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write a file of the run's own folder (locked by the command) through a temporary name and a rename."""
    with writing(path, overwrite=True) as tmp:
        tmp.write_text(json.dumps(payload, indent=1, sort_keys=True))


# --- parallel, resumable runs ---------------------------------------------------------------------------------

_WORKER: Runner | None = None


def _init_worker(settings: BenchmarkSettings, threads: int, readout: Path | None) -> None:
    global _WORKER
    torch.set_num_threads(threads)
    _WORKER = Runner(settings, readout=readout)


def _run_one(job: tuple[str, int, int, int, str]) -> dict[str, Any]:
    model, seed, blocks, index, out = job
    record = _WORKER.run_episode(model, seed, blocks, index)
    write_json(episode_path(Path(out), _WORKER.settings, model, seed, blocks, index), record)
    return record


def pending_jobs(settings: BenchmarkSettings, out: Path,
                 include_done: bool = False) -> tuple[list[dict], list[tuple[str, int, int, int, str]]]:
    """The records already on disk and the (model, seed, blocks, episode, out) jobs still to run (all of them
    with ``include_done``)."""
    done, todo = [], []
    for model in settings.models:
        for blocks in settings.blocks:
            for seed in settings.seeds:
                for index in range(settings.episodes):
                    path = episode_path(out, settings, model, seed, blocks, index)
                    if path.is_file() and not include_done:
                        done.append(json.loads(path.read_text()))
                    else:
                        todo.append((model, seed, blocks, index, str(out)))
    return done, todo


def run_jobs(settings: BenchmarkSettings, jobs: list, out: Path, workers: int, threads: int,
             recorder: Any = None, readout: Path | None = None) -> Iterator[dict[str, Any]]:
    """Run the jobs, yielding each finished episode's record (in completion order)."""
    if workers <= 1 or recorder is not None:  # a recording is one stream: episodes run in this process
        torch.set_num_threads(threads)
        runner = Runner(settings, recorder, readout)
        for model, seed, blocks, index, _ in jobs:
            record = runner.run_episode(model, seed, blocks, index)
            write_json(episode_path(out, settings, model, seed, blocks, index), record)
            yield record
        return
    with worker_pool(workers, _init_worker, (settings, threads, readout)) as pool:
        yield from pool.imap_unordered(_run_one, jobs)

