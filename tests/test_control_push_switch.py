"""Push & Switch control: the analytic reward against the scene, the continuous set policy, imagination, the CLI."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from control.cli import main
from control.push_switch_envs import FEATURES, ImaginedPushSwitch, RealPushSwitch, pad_scenes, reset_pool, score
from control.set_policy import SetGaussianActorCritic
from data.envs.push_switch_tasks import scripted_action
from worldmodel import DAFTWorldModel, DataSpec
from worldmodel.nn.model import FactoredWorldModel


def test_success_and_reward_from_attributes_agree_with_the_scene():
    env = gym.make("daft/PushSwitch-v0", num_push=2, num_switch=1, images=False).unwrapped
    rng = np.random.default_rng(0)
    agree, steps, successes = 0, 0, 0
    for episode in range(6):
        _, info = env.reset(seed=episode)
        for _ in range(90):
            action = scripted_action(info["objects"], info["goals"], 2) if episode % 2 else env.exploration_action(rng)
            _, reward, terminated, _, info = env.step(action)
            potential, success = score(pad_scenes([(info["objects"], info["classes"], info["goals"])], 4), reach=0.0)
            assert potential.item() == pytest.approx(-reward, abs=1e-4)
            agree += bool(success.item()) == info["is_success"]
            steps, successes = steps + 1, successes + info["is_success"]
            if terminated:
                break
    assert agree == steps and successes > 0


def test_gaussian_set_policy_shapes_greedy_and_deepsets_invariance():
    torch.manual_seed(0)
    features, valid = torch.randn(5, 4, FEATURES), torch.ones(5, 4, dtype=torch.bool)
    valid[0, 3] = False
    for pooling in ("attention", "deepsets"):
        policy = SetGaussianActorCritic(FEATURES, 4, pooling=pooling)
        action, logprob, entropy, value = policy.act(features, valid)
        assert action.shape == (5, 4) and logprob.shape == entropy.shape == value.shape == (5,)
        _, again, _, _ = policy.act(features, valid, action=action)
        assert torch.allclose(again, logprob)
        assert torch.equal(policy.choose(features, valid, greedy=True), policy(features, valid)[0])
        order = torch.tensor([0, 2, 1, 3])  # the effector stays in slot 0
        assert torch.allclose(policy(features[:, order], valid[:, order])[0], policy(features, valid)[0], atol=1e-5)


def tiny_model() -> DAFTWorldModel:
    from data.envs.push_switch import CLASS_ATTRIBUTES, CLASS_NAMES

    names = ("x", "y", "z", "angle")
    per_class = tuple(tuple(a for a in names if a in CLASS_ATTRIBUTES[c]) for c in CLASS_NAMES)
    spec = DataSpec(names, CLASS_NAMES, 1, "continuous", 4, [0.0] * 4, [1.0] * 4, 0.0, 1.0, per_class).to_dict()
    torch.manual_seed(0)
    core = FactoredWorldModel(spec, mlp_hidden=8, gru_hidden=8, binding_hidden=8, key_dim=4).eval()
    return DAFTWorldModel(core)


def test_imagination_keeps_looks_and_goals_and_ends_episodes():
    pool = reset_pool([(1, 0), (0, 2)], "train", 8, seed=0)
    assert pool.valid.shape == (8, 3) and pool.goals.shape == (8, 3, 3)
    env = ImaginedPushSwitch(tiny_model(), pool, num_envs=4, seed=0)
    obs = env.reset()
    first = obs.objects.clone()
    ended = torch.zeros(4, dtype=torch.bool)
    for _ in range(61):  # the longest training scene (2 switches) lasts 60 steps
        out = env.step(torch.rand(4, 4) * 2 - 1)
        ended |= out.done
        kept = ~out.done
        assert torch.equal(out.observation.objects[kept][..., 10:], first[kept][..., 10:])  # looks, mass, friction
        first = torch.where(out.done[:, None, None], out.observation.objects, first)
    assert ended.all() and env.steps == 4 * 61
    sprite_spec = DataSpec(("x", "y"), ("circle", "square"), 1, "discrete", 4, [0.0] * 2, [1.0] * 2, 0.0, 1.0)
    with pytest.raises(ValueError, match="Push & Switch world model"):
        ImaginedPushSwitch(DAFTWorldModel(FactoredWorldModel(sprite_spec.to_dict(), mlp_hidden=8, gru_hidden=8)),
                           pool, num_envs=2, seed=0)


def test_real_scenes_count_steps_and_reset_ended_episodes():
    env = RealPushSwitch([(1, 0), (0, 1)], "train", num_envs=2, seed=0)
    obs = env.reset()
    assert obs.objects.shape == (2, 2, 14) and obs.valid.all()
    for _ in range(30):
        out = env.step(torch.zeros(2, 4))
    assert env.steps == 60 and env.episodes == 2 and out.done.all()  # the 30-step limit of one object


def test_train_eval_and_table_commands(tmp_path, capsys):
    out = tmp_path / "real"
    args = ["push-switch", "train", "--model", "real", "--real-steps", "256", "--envs", "4", "--horizon", "32",
            "--eval-every", "1", "--eval-episodes", "2", "--out", str(out)]
    assert main(args) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["real_steps"] == 256 and len(results["curve"]) == 2 and (out / "learning_curve.png").is_file()
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err  # a finished run is not replaced
    assert main(["push-switch", "eval", "--policy", str(out), "--settings", "2-Push (L)", "--episodes", "2"]) == 0
    rows = json.loads((out / "eval.json").read_text())
    assert rows[0]["setting"] == "2-Push (L)" and rows[0]["split"] == "test" and rows[0]["episodes"] == 2
    assert main(["push-switch", "eval", "--policy", str(out), "--settings", "9-Push", "--episodes", "2"]) == 2
    assert "unknown setting" in capsys.readouterr().err
    assert main(["push-switch", "table", str(out)]) == 0
    assert "| 2-Push (L) |" in capsys.readouterr().out


@pytest.mark.slow
def test_ppo_learns_to_flip_one_switch_on_a_small_real_budget():
    from control.ppo import PPOConfig, evaluate_policy, train_ppo

    torch.manual_seed(0)
    policy = SetGaussianActorCritic(FEATURES, 4)
    before = evaluate_policy(RealPushSwitch([(0, 1)], "train", 20, seed=1), policy, 20)
    config = PPOConfig(total_steps=40_960, num_envs=16, num_steps=64, ent_coef=0.0)
    train_ppo(RealPushSwitch([(0, 1)], "train", 16, seed=0), policy, config)
    after = evaluate_policy(RealPushSwitch([(0, 1)], "train", 20, seed=1), policy, 20)
    assert after >= 6 and after > before, (before, after)


def test_evaluation_counts_each_scenes_share_not_the_first_episodes_to_end():
    from types import SimpleNamespace

    from control.ppo import evaluate_policy
    from control.sprite_envs import Transition

    class Scenes:  # scene 0: one-step successes; scene 1: five-step failures
        num_envs = 2

        def __init__(self):
            self.age = torch.zeros(2, dtype=torch.long)

        def observation(self):
            return SimpleNamespace(features=lambda: torch.zeros(2, 1, 1), valid=torch.ones(2, 1, dtype=torch.bool),
                                   theta=None)

        def reset(self):
            return self.observation()

        def step(self, actions):
            self.age += 1
            done = self.age >= torch.tensor([1, 5])
            self.age[done] = 0
            return Transition(self.observation(), torch.zeros(2), done, done & torch.tensor([True, False]))

    policy = SimpleNamespace(decide=lambda *args: torch.zeros(2), eval=lambda: None, train=lambda: None)
    assert evaluate_policy(Scenes(), policy, 10) == 5  # half the episodes succeed, though 5x as many end first


def test_the_scripted_controller_is_a_run_like_any_other(tmp_path, capsys):
    out = tmp_path / "scripted"
    assert main(["push-switch", "train", "--model", "scripted", "--out", str(out)]) == 0
    assert main(["push-switch", "eval", "--policy", str(out), "--settings", "1-Switch", "--episodes", "4"]) == 0
    row = json.loads((out / "eval.json").read_text())[0]
    assert row["setting"] == "1-Switch" and row["success"] >= 0.75  # it flips a lone switch almost always
    assert main(["push-switch", "table", str(out)]) == 0 and "| 1-Switch |" in capsys.readouterr().out
