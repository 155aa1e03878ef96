"""Policies for Push & Switch: PPO on the paper's training tasks {1-Push, 1-Switch, 2-Push, 2-Switch}, in a world
model's imagination or on the real scenes, and their success on its eight test settings (``daft-control
push-switch train|eval|table``).

A run directory holds ``policy.pt`` (loaded with ``weights_only=True``), ``results.json`` (settings, real and
imagined steps, the learning curve on the training tasks) and ``learning_curve.png``; ``eval`` adds ``eval.json``
with one row per test setting.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from control.ppo import PPOConfig, evaluate_policy, train_ppo
from control.push_switch_envs import COL, FEATURES, ImaginedPushSwitch, RealPushSwitch, reset_pool
from control.results import wilson_interval
from control.set_policy import POOLINGS, SetGaussianActorCritic
from control.sprites import (
    POLICY_FILE,
    START_POOL,
    curve_recorder,
    load_world_model,
    transitions_in,
    write_run,
)
from data.envs.push_switch_tasks import SETTINGS, TRAINING_SETTINGS, TRAINING_TASKS, scripted_action
from data.errors import UserError
from worldmodel.api import DAFTWorldModel

ACTION_DIM = 4
EVAL_FILE = "eval.json"
EVAL_SEED = 20_000  # evaluation episodes' seeds start here (training and its curve use others)


@dataclass(frozen=True)
class PushSwitchSettings:
    model: str  # "real" or a world-model checkpoint
    seed: int = 0
    imagined_steps: int = 1_000_000
    real_steps: int = 200_000  # model-free PPO's budget of real transitions
    model_data: tuple[str, ...] = ()  # the world model's training files, whose transitions count as real steps
    num_envs: int = 64
    horizon: int = 32  # steps per PPO iteration: imagination's horizon before it bootstraps
    eval_every: int = 10  # iterations between learning-curve points
    eval_episodes: int = 40  # real episodes per learning-curve point, over the training tasks
    theta: bool = False  # the policy reads theta: imagination draws it from the prior, evaluation infers it
    pooling: str = "attention"  # the set policy's pooling: self-attention, or "deepsets"
    ppo: dict = field(default_factory=dict)  # PPOConfig overrides

    @property
    def imagined(self) -> bool:
        return self.model != "real"

    def ppo_config(self) -> PPOConfig:
        total = self.imagined_steps if self.imagined else self.real_steps
        return PPOConfig(**{"total_steps": total, "num_envs": self.num_envs, "num_steps": self.horizon,
                            "restart": self.imagined, "ent_coef": 0.0, **self.ppo})


def make_policy(theta_dim: int = 0, pooling: str = "attention") -> SetGaussianActorCritic:
    return SetGaussianActorCritic(FEATURES, ACTION_DIM, theta_dim, pooling=pooling)


@dataclass(frozen=True)
class ThetaProbe:
    """Step 4 in a new scene: theta from ``trajectories`` runs of ``steps`` random actions, each from the episode's
    own start, by ``DAFTWorldModel.infer``; ``trajectories=0`` gives the prior mean and takes no step."""

    model: DAFTWorldModel
    trajectories: int = 3
    steps: int = 10

    def __call__(self, env, seed: int) -> tuple[torch.Tensor, int]:
        _, info = env.reset(seed=seed)
        if self.trajectories == 0:
            return torch.zeros(len(info["objects"]), self.model.core.theta_dim), 0
        columns = [COL[a] for a in self.model.spec.attribute_names]
        rng = np.random.default_rng(seed)
        runs, actions = [], []
        for _ in range(self.trajectories):
            _, info = env.reset(seed=seed)
            frames, taken = [info["objects"][:, columns]], []
            for _ in range(self.steps):  # the scene's exploration policy: it pushes the objects the probe is about
                taken.append(env.exploration_action(rng))
                frames.append(env.step(taken[-1])[4]["objects"][:, columns])
            runs.append(np.stack(frames))
            actions.append(np.stack(taken))
        inference = self.model.infer(torch.from_numpy(np.stack(runs)), torch.from_numpy(info["classes"]),
                                     actions=torch.from_numpy(np.stack(actions)))
        return inference.theta, self.trajectories * self.steps


def real_success(policy: SetGaussianActorCritic, num_push: int, num_switch: int, split: str, episodes: int,
                 seed: int, adapter: ThetaProbe | None = None, greedy: bool = False, num_envs: int = 50,
                 mix: tuple[tuple[int, int], ...] | None = None, **options) -> dict:
    """Success over ``episodes`` real episodes of one setting (or of the scenes of ``mix`` in turn), with its
    Wilson interval."""
    env = RealPushSwitch(mix or [(num_push, num_switch)], split, min(num_envs, episodes), seed, adapter, **options)
    successes = evaluate_policy(env, policy, episodes, greedy)
    low, high = wilson_interval(successes, episodes)
    return {"split": split, "episodes": episodes, "success": successes / episodes, "ci95": [low, high],
            "steps": env.steps, "actions": "greedy" if greedy else "sampled"}


def train(settings: PushSwitchSettings, out: Path, progress: bool = True) -> dict:
    """Train a policy on the training tasks as ``settings`` say; returns (and writes to ``out``) the results."""
    if settings.pooling not in POOLINGS:
        raise UserError(f"--pooling must be one of {POOLINGS}, got {settings.pooling!r}")
    if settings.model == "scripted":  # nothing to train: the run records the reference controller
        results = {"settings": asdict(settings), "curve": [], "real_steps": 0, "imagined_steps": 0}
        write_run(out, results, {"model": "scripted"})
        return results
    torch.manual_seed(settings.seed)
    config = settings.ppo_config()
    model = None
    if settings.imagined:
        model = load_world_model(settings.model)
        pool = reset_pool(TRAINING_TASKS, "train", START_POOL, settings.seed)
        try:
            env = ImaginedPushSwitch(model, pool, settings.num_envs, settings.seed, sample_theta=settings.theta)
        except ValueError as error:
            raise UserError(f"{settings.model}: {error}") from None
        real_steps = transitions_in(settings.model_data)
        probe = ThetaProbe(model, trajectories=0) if settings.theta else None  # learning curve: the prior mean
    else:
        if settings.theta:
            raise UserError("--theta needs a step-2.2 world model (--model CKPT): the real scene has no theta")
        env, probe, real_steps = RealPushSwitch(TRAINING_TASKS, "train", settings.num_envs, settings.seed), None, 0
    policy = make_policy(model.core.theta_dim if settings.theta else 0, settings.pooling)
    curve: list[dict] = []
    bar = tqdm(total=config.iterations * config.batch_size, unit="step", desc="push-switch ppo", dynamic_ncols=True,
               disable=not progress)

    def measure() -> float:
        return real_success(policy, 0, 0, "train", settings.eval_episodes, 10_000 + settings.seed, probe,
                            mix=TRAINING_TASKS)["success"]

    train_ppo(env, policy, config, curve_recorder(curve, bar, config, settings, real_steps, measure))
    bar.close()
    results = {"settings": asdict(settings), "ppo": asdict(config), "curve": curve,
               "real_steps": curve[-1]["real_steps"], "imagined_steps": curve[-1]["imagined_steps"]}
    where = f"imagination in {'/'.join(Path(settings.model).parts[-2:])}" if settings.imagined else "the real scenes"
    saved = {"state_dict": policy.state_dict(), "theta_dim": policy.theta_dim, "pooling": settings.pooling,
             "model": settings.model}
    write_run(out, results, saved, curve, f"Push & Switch training tasks, PPO in {where}")
    return results


class ScriptedPolicy:
    """The goal-aware reference controller (``push_switch_tasks.scripted_action``) behind the policy interface of
    ``control.ppo.evaluate_policy``: ``train --model scripted`` writes it as a run, so ``eval`` and ``table`` treat it
    as any other."""

    theta_dim = 0

    def decide(self, obs, greedy: bool = False) -> torch.Tensor:
        actions = []
        for objects, classes, goals, valid in zip(obs.objects, obs.classes, obs.goals, obs.valid, strict=True):
            m = int(valid.sum())
            actions.append(scripted_action(objects[:m].numpy(), goals[:m].numpy(), int((classes == 1).sum())))
        return torch.from_numpy(np.stack(actions))

    def eval(self) -> None:
        pass

    def train(self) -> None:
        pass


def load_policy(run: Path) -> tuple[SetGaussianActorCritic | ScriptedPolicy, str]:
    """``(policy, world model)`` of a training run (``real`` for model-free PPO)."""
    path = run / POLICY_FILE
    if not path.is_file():
        raise UserError(f"no {POLICY_FILE} in {run}: give the --out of `daft-control push-switch train`")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        if saved.get("model") == "scripted":
            return ScriptedPolicy(), "scripted"
        policy = make_policy(int(saved["theta_dim"]), str(saved["pooling"]))
        policy.load_state_dict(saved["state_dict"])
    except (RuntimeError, KeyError, TypeError, ValueError, EOFError) as error:
        raise UserError(f"{path}: not a Push & Switch policy ({type(error).__name__}); train one again") from None
    return policy, str(saved["model"])


def evaluate(run: Path, names: list[str], episodes: int, seed: int, adapt: int | None = None,
             greedy: bool = False, progress: bool = True) -> list[dict]:
    """One row per setting of ``names`` (keys of ``SETTINGS`` or ``TRAINING_SETTINGS``): success with its interval."""
    known = {**TRAINING_SETTINGS, **SETTINGS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UserError(f"unknown setting {unknown[0]!r}; choose from {list(known)}")
    policy, model = load_policy(run)
    adapter = None
    if policy.theta_dim:
        if adapt is not None and adapt < 0:
            raise UserError(f"--adapt must be >= 0 trajectories, got {adapt}")
        adapter = ThetaProbe(load_world_model(model), trajectories=adapt or 0)
    elif adapt is not None:
        raise UserError(f"--adapt: the policy in {run} does not read theta (train it with --theta)")
    rows = []
    for name in tqdm(names, desc="settings", disable=not progress):
        num_push, num_switch, split = known[name]
        row = real_success(policy, num_push, num_switch, split, episodes, EVAL_SEED + seed, adapter, greedy)
        rows.append({"setting": name, **row, "adapt": adapt or 0})
    return rows
