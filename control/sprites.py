"""Policies for the sprite tasks: PPO in a world model's imagination (the paper's step 3) or on the real scene,
and their evaluation on the real scene (``daft-control sprites train|eval``).

A run directory holds ``policy.pt`` (the weights and how to rebuild the policy, loaded with ``weights_only=True``),
``results.json`` (settings, real and imagined steps, the learning curve) and ``learning_curve.png``; ``eval``
adds ``eval.json``. Learning curves are measured on the real scene's train split, from episodes that no
training step sees.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import h5py
import numpy as np
import torch
from tqdm import tqdm

from control.ppo import IterationStats, PPOConfig, evaluate_policy, train_ppo
from control.results import wilson_interval
from control.set_policy import SetActorCritic
from control.sprite_envs import FEATURES, NUM_ACTIONS, ImaginedSprites, RealSprites, reset_pool
from control.sprite_rewards import fit_outcome_head, outcome_data
from control.sprite_tasks import SpriteTask, check_task
from data.envs.sprites import ATTRIBUTE_NAMES
from data.errors import UserError
from data.output import temporary_name
from worldmodel.api import DAFTWorldModel
from worldmodel.checkpoint import CheckpointError

POLICY_FILE, RESULTS_FILE, CURVE_FILE, EVAL_FILE = "policy.pt", "results.json", "learning_curve.png", "eval.json"
START_POOL = 4096  # scene resets imagination starts from (a reset is not a transition: it costs no real step)


@dataclass(frozen=True)
class TrainSettings:
    task: str
    model: str  # "real" or a world-model checkpoint
    seed: int = 0
    imagined_steps: int = 1_000_000
    real_steps: int = 50_000  # model-free PPO's budget of real transitions
    model_data: tuple[str, ...] = ()  # the world model's training files, whose transitions count as real steps
    num_envs: int = 256
    horizon: int = 32  # steps per PPO iteration: imagination's horizon before it bootstraps
    eval_every: int = 10  # iterations between learning-curve points
    eval_episodes: int = 100
    theta: bool = False  # the policy reads theta: imagination draws it from the prior, evaluation infers it
    dense: bool = False  # add the scene's dense reward (reward="dense"), on the real scene and in imagination
    reward: str = "analytic"  # imagination's judge: the task rule, or a head "learned" on reward_data
    reward_data: str | None = None  # real task episodes for the learned head; their transitions count as real
    ppo: dict = field(default_factory=dict)  # PPOConfig overrides
    perception: str | None = None  # pixel mode: real scenes seen through this perception checkpoint's slots
    image_size: int = 64  # pixel mode: the frame size the scenes render at

    @property
    def imagined(self) -> bool:
        return self.model != "real"

    def ppo_config(self) -> PPOConfig:
        total = self.imagined_steps if self.imagined else self.real_steps
        return PPOConfig(**{"total_steps": total, "num_envs": self.num_envs, "num_steps": self.horizon,
                            "restart": self.imagined, **self.ppo})


def load_world_model(path: str | Path) -> DAFTWorldModel:
    if not Path(path).is_file():
        raise UserError(f"no world-model checkpoint at {path}; give `real` or a `daft-worldmodel fit` checkpoint")
    try:
        return DAFTWorldModel.load(path)
    except (CheckpointError, KeyError, TypeError, ValueError, OSError) as error:
        raise UserError(f"{path}: not a world-model checkpoint ({error})") from None


def transitions_in(paths: tuple[str, ...]) -> int:
    """Real transitions in trajectory files (the world model's training data): every row but each episode's last,
    which holds its final frame."""
    total = 0
    for path in paths:
        try:
            with h5py.File(path, "r") as f:
                total += len(f["actions"]) - len(f["episode_ends"])
        except (OSError, KeyError) as error:
            raise UserError(f"--model-data {path}: not a trajectory file ({error})") from None
    return total


def real_success(policy: SetActorCritic, task: str, split: str, episodes: int, seed: int, num_envs: int = 50,
                 adapter: ThetaProbe | None = None, greedy: bool = False, scenes=RealSprites, **options) -> dict:
    """Run ``episodes`` real episodes with the policy (sampled actions, or the likeliest with ``greedy``); success
    rate with its Wilson interval. A policy on theta needs the ``adapter`` that finds it in each scene. ``scenes``
    makes the vector of scenes (``RealSprites``' arguments): e.g. seen through perception."""
    env = scenes(task, split, min(num_envs, episodes), seed, adapter, **options)
    successes = evaluate_policy(env, policy, episodes, greedy)
    low, high = wilson_interval(successes, episodes)
    return {"split": split, "episodes": episodes, "success": successes / episodes, "ci95": [low, high],
            "steps": env.steps, "actions": "greedy" if greedy else "sampled"}


def make_policy(theta_dim: int = 0) -> SetActorCritic:
    return SetActorCritic(FEATURES, NUM_ACTIONS, theta_dim)


@dataclass(frozen=True)
class ThetaProbe:
    """Step 4: the latent parameters of a new scene from ``trajectories`` runs of ``steps`` random actions in it,
    each from the episode's own start, by ``DAFTWorldModel.infer`` (no optimisation, no policy retraining).
    ``trajectories=0`` gives the prior mean and takes no step."""

    model: DAFTWorldModel
    trajectories: int = 3
    steps: int = 10

    def __call__(self, env, seed: int) -> tuple[torch.Tensor, int]:
        _, info = env.reset(seed=seed)
        if self.trajectories == 0:
            return torch.zeros(len(info["objects"]), self.model.core.theta_dim), 0
        columns = [ATTRIBUTE_NAMES.index(a) for a in self.model.spec.attribute_names]
        rng = np.random.default_rng(seed)
        runs, actions = [], []
        for _ in range(self.trajectories):
            _, info = env.reset(seed=seed)
            frames, taken = [info["objects"][:, columns]], rng.integers(NUM_ACTIONS, size=self.steps)
            for action in taken:  # a probe runs on past a touch: only the motion matters here
                frames.append(env.step(int(action))[4]["objects"][:, columns])
            runs.append(np.stack(frames))
            actions.append(taken)
        inference = self.model.infer(torch.from_numpy(np.stack(runs)), torch.from_numpy(info["classes"]),
                                     actions=torch.from_numpy(np.stack(actions)))
        return inference.theta, self.trajectories * self.steps


def train(settings: TrainSettings, out: Path, progress: bool = True, readout: dict | None = None) -> dict:
    """Train a policy as ``settings`` say; returns (and writes to ``out``) the results, with ``readout``, the
    pixel-mode read-out's scores, when given."""
    check_task(settings.task)
    torch.manual_seed(settings.seed)
    config = settings.ppo_config()
    scenes = RealSprites
    if settings.perception is not None:
        from control.sprites_pixel import perceived_pool, pixel_scenes

        scenes = pixel_scenes(settings.perception, settings.image_size)[0]
    if settings.imagined:
        model = load_world_model(settings.model)
        pool = reset_pool(settings.task, "train", START_POOL, settings.seed) if scenes is RealSprites else \
            perceived_pool(scenes, settings.task, "train", START_POOL, settings.seed)
        real_steps, outcome, report = transitions_in(settings.model_data), None, None
        if settings.reward == "learned":
            data = outcome_data(settings.reward_data)
            head, report = fit_outcome_head(data, seed=settings.seed)
            outcome, real_steps = head.outcome, real_steps + data.transitions
        try:
            env = ImaginedSprites(model, pool, SpriteTask(settings.task), settings.num_envs, settings.seed,
                                  sample_theta=settings.theta, outcome=outcome, dense=settings.dense)
        except ValueError as error:
            raise UserError(f"{settings.model}: {error}") from None
        probe = ThetaProbe(model, trajectories=0) if settings.theta else None  # learning curve: the prior mean
    else:
        if settings.theta:
            raise UserError("--theta needs a step-2.2 world model (--model CKPT): the real scene has no theta")
        env, probe, real_steps = scenes(settings.task, "train", settings.num_envs, settings.seed,
                                        reward="dense" if settings.dense else "sparse"), None, 0
    policy = make_policy(model.core.theta_dim if settings.theta else 0)
    curve: list[dict] = []
    bar = tqdm(total=config.iterations * config.batch_size, unit="step", desc=f"{settings.task} ppo",
               dynamic_ncols=True, disable=not progress)

    def measure() -> float:
        return real_success(policy, settings.task, "train", settings.eval_episodes, 10_000 + settings.seed,
                            adapter=probe, scenes=scenes)["success"]

    train_ppo(env, policy, config, curve_recorder(curve, bar, config, settings, real_steps, measure))
    bar.close()
    results = {"settings": asdict(settings), "ppo": asdict(config), "curve": curve,
               "reward_head": report if settings.imagined else None, "readout": readout,
               "real_steps": curve[-1]["real_steps"], "imagined_steps": curve[-1]["imagined_steps"]}
    model_name = "/".join(Path(settings.model).parts[-2:])
    where = f"imagination in {model_name}" if settings.imagined else "the real scene"
    if settings.perception is not None:
        where += f",\nreal scenes seen through the slots of {settings.perception}"
    saved = {"state_dict": policy.state_dict(), "theta_dim": policy.theta_dim, "task": settings.task,
             "model": settings.model}
    write_run(out, results, saved, curve, f"{settings.task}, PPO in {where}")
    return results


def write_run(out: Path, results: dict, policy: dict, curve: list[dict] | None = None, title: str = "") -> None:
    """A run's files in ``out``: ``results.json``, the policy checkpoint and, with ``curve``, the learning curve
    titled ``title``; each whole or not at all (a temporary name, then a rename)."""
    files = {} if curve is None else {CURVE_FILE: lambda p: plot_curve(curve, p, title)}
    files[RESULTS_FILE] = lambda p: p.write_text(json.dumps(results, indent=1))
    files[POLICY_FILE] = lambda p: torch.save(policy, p)
    out.mkdir(parents=True, exist_ok=True)
    for name, write in files.items():
        tmp = temporary_name(out / name)
        write(tmp)
        tmp.replace(out / name)


def curve_recorder(curve: list[dict], bar: tqdm, config: PPOConfig, settings, real_steps: int,
                   measure: Callable[[], float]) -> Callable[[IterationStats], None]:
    """PPO's per-iteration callback: advance ``bar``, and every ``settings.eval_every`` iterations (and after the
    last) append to ``curve`` the real success ``measure()`` against the real and imagined steps so far."""

    def on_iteration(stats: IterationStats) -> None:
        bar.update(config.batch_size)
        if stats.iteration % settings.eval_every and stats.iteration != config.iterations:
            return
        success = measure()
        steps = {"imagined_steps": stats.steps, "real_steps": real_steps} if settings.imagined else \
            {"imagined_steps": 0, "real_steps": stats.steps}
        curve.append({**steps, "success": success, "training_episodes": stats.episodes,
                      "training_success": stats.successes / max(1, stats.episodes), "entropy": stats.entropy})
        bar.set_postfix_str(f"real success {success:.2f}")

    return on_iteration


def load_policy(run: Path) -> tuple[SetActorCritic, str, str]:
    """``(policy, task, world model)`` of a training run (the model is ``real`` for model-free PPO; it is read
    only for a policy on theta)."""
    path = run / POLICY_FILE
    if not path.is_file():
        raise UserError(f"no {POLICY_FILE} in {run}: give the --out of `daft-control sprites train`")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        policy = make_policy(int(saved["theta_dim"]))
        policy.load_state_dict(saved["state_dict"])
    except (RuntimeError, KeyError, TypeError, EOFError) as error:
        raise UserError(f"{path}: not a sprite policy ({type(error).__name__}); train one again") from None
    model = saved.get("model")
    if policy.theta_dim and model is None:
        raise UserError(f"{path} reads theta but does not name its world model; train it again")
    return policy, str(saved["task"]), str(model)


def plot_curve(curve: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    imagined = any(c["imagined_steps"] for c in curve)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([c["imagined_steps" if imagined else "real_steps"] for c in curve], [c["success"] for c in curve], "o-")
    ax.set_xlabel("imagined steps" if imagined else "real steps")
    if imagined:
        ax.set_title(f"{title}\n({curve[-1]['real_steps']} real steps of world-model data)", fontsize=9)
    else:
        ax.set_title(title, fontsize=9)
    ax.set_ylabel("success on the real scene (train split)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
