"""PPO, the set policy, imagination and the task rule of the sprite tasks, and ``daft-control sprites``."""

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import torch

import data  # noqa: F401  registers the scenes
from control.cli import main
from control.ppo import PPOConfig, train_ppo
from control.set_policy import SetActorCritic
from control.sprite_envs import FEATURES, NUM_ACTIONS, ImaginedSprites, SetObservation, Transition, reset_pool
from control.sprite_tasks import GOAL_TASKS, SpriteTask
from data.envs.sprites import ATTRIBUTE_NAMES
from data.envs.sprites_physics import SHAPE_NAMES
from data.envs.sprites_tasks import progress_distance
from worldmodel import DataSpec
from worldmodel.nn.model import FactoredWorldModel

from helpers import assert_refused


@pytest.mark.parametrize("task", GOAL_TASKS)
def test_the_task_rule_agrees_with_the_scene_on_real_episodes(task):
    rule, rng = SpriteTask(task), np.random.default_rng(0)
    agree = steps = events = 0
    for split in ("train", "test"):
        env = gym.make("daft/Sprites-v0", task=task, split=split, image_size=16).unwrapped
        for episode in range(12):
            _, info = env.reset(seed=episode)
            classes = torch.as_tensor(info["classes"])[None]
            valid = torch.ones_like(classes, dtype=torch.bool)
            target = rule.target(torch.as_tensor(info["objects"][:, 5]).long()[None], classes, valid)
            assert target.item() == info["target"]
            done = False
            while not done:
                _, _, terminated, truncated, info = env.step(int(rng.integers(4)))
                states = torch.as_tensor(info["objects"][None, :, :4])
                success, failure = rule.outcome(states, classes, valid, target)
                scene_distance = progress_distance(task, info["objects"][:, :2], info["target"], rule.goal_region)
                assert rule.progress(states[..., :2], target).item() == pytest.approx(scene_distance, abs=1e-6)
                ended = terminated and not info["is_success"]
                agree += bool(success) == info["is_success"] and bool(failure) == ended
                steps, events, done = steps + 1, events + terminated, terminated or truncated
    assert agree / steps >= 0.99, (agree, steps)
    assert task == "object_interaction" or events > 0  # random play touches sprites, so the rule was exercised


@dataclass
class Reach:
    """A batched toy: the agent (slot 0) walks on a grid to a marker (slot 1); success on reaching it."""

    num_envs: int
    seed: int = 0
    size: int = 5

    def __post_init__(self) -> None:
        self.rng = torch.Generator().manual_seed(self.seed)

    def _draw(self, n: int) -> torch.Tensor:
        return torch.randint(self.size, (n, 2, 2), generator=self.rng).float()

    def reset(self) -> SetObservation:
        self.cells, self.age = self._draw(self.num_envs), torch.zeros(self.num_envs)
        return self._observe()

    def _observe(self) -> SetObservation:
        objects = torch.zeros(self.num_envs, 2, len(ATTRIBUTE_NAMES))
        objects[..., :2] = self.cells / self.size
        classes = torch.tensor([0, 1]).expand(self.num_envs, 2)
        return SetObservation(objects, classes, torch.ones(self.num_envs, 2, dtype=torch.bool))

    def step(self, actions: torch.Tensor) -> Transition:
        moves = torch.tensor([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
        self.cells[:, 0] = (self.cells[:, 0] + moves[actions]).clamp(0, self.size - 1)
        self.age += 1
        success = (self.cells[:, 0] == self.cells[:, 1]).all(-1)
        done = success | (self.age >= 12)
        self.cells[done], self.age[done] = self._draw(int(done.sum())), 0
        return Transition(self._observe(), success.float(), done, success)


def _reach_policy(seed: int) -> SetActorCritic:
    torch.manual_seed(seed)
    policy = SetActorCritic(FEATURES, NUM_ACTIONS, embed=16, hidden=(32, 32))
    config = PPOConfig(total_steps=12_000, num_envs=32, num_steps=16, learning_rate=3e-3, ent_coef=0.01, gamma=0.9)
    return train_ppo(Reach(32, seed), policy, config)


def _reach_success(policy: SetActorCritic) -> float:
    env, successes, ended = Reach(64, seed=99), 0, 0
    obs = env.reset()
    for _ in range(60):
        with torch.no_grad():
            action, *_ = policy.act(obs.features(), obs.valid)
        out = env.step(action)
        obs, successes, ended = out.observation, successes + int(out.success.sum()), ended + int(out.done.sum())
    return successes / ended


def test_ppo_solves_a_tiny_batched_reach_task_and_replays_under_a_seed():
    untrained = SetActorCritic(FEATURES, NUM_ACTIONS, embed=16, hidden=(32, 32))
    policy = _reach_policy(0)
    assert _reach_success(policy) > 0.9 > _reach_success(untrained) + 0.3
    again = _reach_policy(0)
    assert all(torch.equal(a, b) for a, b in zip(policy.state_dict().values(), again.state_dict().values()))


@pytest.mark.parametrize("count", [2, 8])
def test_the_policy_takes_any_number_of_objects_in_any_order(count):
    torch.manual_seed(0)
    policy = SetActorCritic(FEATURES, NUM_ACTIONS).eval()
    features, valid = torch.randn(3, count + 1, FEATURES), torch.ones(3, count + 1, dtype=torch.bool)
    logits, value = policy(features, valid)
    assert logits.shape == (3, NUM_ACTIONS) and value.shape == (3,)
    order = torch.cat([torch.zeros(1, dtype=torch.long), torch.randperm(count) + 1])  # the agent stays first
    shuffled = policy(features[:, order], valid)
    padded = policy(torch.cat([features, torch.randn(3, 2, FEATURES)], 1),
                    torch.cat([valid, torch.zeros(3, 2, dtype=torch.bool)], 1))
    for other in (shuffled, padded):
        assert torch.allclose(other[0], logits, atol=1e-5) and torch.allclose(other[1], value, atol=1e-5)


def _sprite_model(attributes=("x", "y", "vx", "vy")) -> FactoredWorldModel:
    n = len(attributes)
    spec = DataSpec(attributes, SHAPE_NAMES, 1, "discrete", NUM_ACTIONS, [0.5] * n, [0.3] * n, 0.0, 1.0).to_dict()
    torch.manual_seed(0)
    return FactoredWorldModel(spec, mlp_hidden=8, gru_hidden=8).eval()


def test_imagined_scenes_follow_the_model_and_restart_when_they_end():
    from worldmodel import DAFTWorldModel

    model = DAFTWorldModel(_sprite_model())
    pool = reset_pool("object_goal", "train", 16, seed=0)
    env = ImaginedSprites(model, pool, SpriteTask("object_goal"), num_envs=6, seed=0, max_steps=3)
    start = env.reset()
    actions = torch.tensor([0, 1, 2, 3, 0, 1])
    out = env.step(actions)
    imagination = model.begin(start.objects[..., :4], start.classes, start.valid)
    _, predicted, _ = model.step(imagination, actions)
    going = ~out.done
    assert torch.allclose(out.observation.objects[going][..., :4], predicted[going], atol=1e-5)
    assert torch.equal(out.observation.objects[going][..., 4:], start.objects[going][..., 4:])  # colours stay
    for _ in range(2):
        out = env.step(actions)
    assert out.done.all() and env.steps == 18  # the step limit ends every scene; each restarts from the pool
    with pytest.raises(ValueError, match="with x and y"):
        ImaginedSprites(DAFTWorldModel(_sprite_model(("vx", "vy"))), pool, SpriteTask("object_goal"), 2, 0)


def test_sprites_commands_train_evaluate_and_refuse_bad_input(tmp_path, capfd):
    run = tmp_path / "run"
    assert main(["sprites", "train", "--task", "object_goal", "--model", "real", "--real-steps", "256", "--envs", "8",
                 "--eval-episodes", "4", "--out", str(run)]) == 0
    recording = tmp_path / "episodes.rrd"
    assert main(["sprites", "eval", "--policy", str(run), "--episodes", "4", "--split", "test", "--greedy",
                 "--rerun", str(recording), "--record-episodes", "1"]) == 0
    assert recording.stat().st_size > 0
    assert {p.name for p in run.iterdir()} >= {"policy.pt", "results.json", "learning_curve.png", "eval.json"}
    capfd.readouterr()
    assert main(["sprites", "table", str(run)]) == 0
    assert "| run | object_goal | model-free (real scene) | sparse | 256 | 0 | test | scene's | 0 | greedy | attributes |" in capfd.readouterr().out
    ckpt = tmp_path / "vxvy.ckpt"
    core = _sprite_model(("vx", "vy"))
    torch.save({"daft_core": {"spec": core.spec.to_dict(), "mlp_hidden": 8, "gru_hidden": 8},
                "state_dict": {f"core.{k}": v for k, v in core.state_dict().items()}}, ckpt)
    from worldmodel.nn.baselines import MLPWorldModel

    spec = _sprite_model().spec.to_dict()
    mlp = MLPWorldModel(spec, max_objects=3, hidden=8)
    torch.save({"daft_core": {"spec": spec, "max_objects": 3, "hidden": 8},
                "daft_core_class": "MLPWorldModel",
                "state_dict": {f"core.{k}": v for k, v in mlp.state_dict().items()}}, tmp_path / "mlp.ckpt")
    train = ["sprites", "train", "--task", "object_goal", "--out", str(tmp_path / "new"), "--model"]
    assert_refused(main, [*train, str(tmp_path / "mlp.ckpt")], capfd, match="at most 3 objects")
    assert_refused(main, [*train, "control/checkpoints/stacking_daft.ckpt"], capfd, match="discrete actions")
    assert_refused(main, [*train, str(ckpt)], capfd, match="with x and y")
    assert_refused(main, [*train, str(tmp_path / "none.ckpt")], capfd, match="no world-model checkpoint")
    assert_refused(main, [*train, str(ckpt), "--reward", "learned"], capfd, match="needs --reward-data")
    assert_refused(main, ["sprites", "eval", "--policy", str(run), "--adapt", "3"], capfd, match="does not read theta",
                   inputs=[run])
    assert_refused(main, [*train[:-1], "--model", "real", "--out", str(run)], capfd, match="holds a trained policy",
                   inputs=[run / "policy.pt"])
    with pytest.raises(SystemExit):
        main(["sprites", "train", "--task", "juggle", "--model", "real", "--out", str(tmp_path / "x")])
    assert "invalid choice: 'juggle'" in capfd.readouterr().err


def test_a_policy_on_theta_meets_prior_draws_in_imagination_and_inferred_theta_in_new_scenes():
    from control.sprites import ThetaProbe, make_policy, real_success
    from worldmodel import DAFTWorldModel
    from worldmodel.nn.interaction_model import InteractionWorldModel

    spec = _sprite_model().spec.to_dict()
    torch.manual_seed(0)
    model = DAFTWorldModel(InteractionWorldModel(spec, theta_dim=2, mlp_hidden=8, gru_hidden=8).eval())
    pool = reset_pool("object_goal", "train", 8, seed=0)
    env = ImaginedSprites(model, pool, SpriteTask("object_goal"), num_envs=4, seed=0, sample_theta=True)
    obs = env.reset()
    assert obs.theta.shape == (4, pool.valid.shape[1], 2) and (obs.theta[~obs.valid] == 0).all()
    out = env.step(torch.zeros(4, dtype=torch.long))
    assert torch.equal(out.observation.theta[~out.done], obs.theta[~out.done])  # theta stays with its scene
    with pytest.raises(ValueError, match="latent parameters"):
        ImaginedSprites(DAFTWorldModel(_sprite_model()), pool, SpriteTask("object_goal"), 2, 0, sample_theta=True)
    policy = make_policy(theta_dim=2)
    probe, paid = ThetaProbe(model, 2, 5), []

    def adapter(env, seed):
        theta, steps = probe(env, seed)
        paid.append(steps)
        return theta, steps

    probed = real_success(policy, "object_goal", "test", 2, seed=0, num_envs=2, adapter=adapter)
    prior = real_success(policy, "object_goal", "test", 2, seed=0, num_envs=2, adapter=ThetaProbe(model, 0))
    assert paid and all(p == 2 * 5 for p in paid)  # each episode's probe is paid for in real steps
    acted = probed["steps"] - sum(paid)
    assert acted > 0 and acted % 2 == 0 and prior["steps"] % 2 == 0  # and the rest are steps of both scenes


def test_a_learned_outcome_head_learns_touches_from_real_task_episodes(tmp_path):
    from control.sprite_rewards import FAILURE, GOES_ON, SUCCESS, fit_outcome_head, outcome_data, outcome_report
    from data.cli import main as data_main

    path = tmp_path / "goal.h5"
    assert data_main(["generate", "sprites", "--task", "object_goal", "--image-size", "16", "--steps", "40",
                      "--episodes", "80", "--seed", "3", "--out", str(path)]) == 0
    examples = outcome_data(path)
    from control.sprites import transitions_in

    assert transitions_in((str(path),)) == examples.transitions  # what a run reports as real steps
    assert examples.transitions == len(examples.labels) and set(examples.labels.tolist()) == {GOES_ON, SUCCESS, FAILURE}
    assert 0 < examples.held_out.float().mean() < 0.5
    head, report = fit_outcome_head(examples, steps=800)
    assert report["steps"] == int(examples.held_out.sum())  # the report is on the held-out episodes
    seen = ~examples.held_out  # too few episodes here to generalise (300 do: README); it must fit what it saw
    fitted = outcome_report(head, examples.after.take(seen), examples.labels[seen])
    assert fitted["failure"]["recall"] > 0.8 and fitted["success"]["recall"] > 0.8, fitted
