"""Tests of the MuJoCo Push & Switch scene ``daft/PushSwitch-v0``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import data  # noqa: F401  (registers the ids)
from data.envs import check_ground_truth
from data.envs.push_switch import CLASS_ATTRIBUTES, PushSwitchEnv
from data.envs.push_switch_tasks import SETTINGS, SPLITS, TRAINING_TASKS, scripted_action


def make(**kwargs) -> PushSwitchEnv:
    return gym.make("daft/PushSwitch-v0", **kwargs).unwrapped


def run(env: PushSwitchEnv, seed: int, actions=None, steps: int = 30):
    """Actions taken and infos seen; scripted actions unless ``actions`` are given."""
    _, info = env.reset(seed=seed)
    taken, infos = [], [info]
    for t in range(steps if actions is None else len(actions)):
        action = scripted_action(info["objects"], info["goals"], env.num_push) if actions is None else actions[t]
        _, _, terminated, _, info = env.step(action)
        taken.append(action)
        infos.append(info)
        if terminated and actions is None:
            break
    return taken, infos


@pytest.mark.parametrize("num_push, num_switch", [(p, s) for p in range(4) for s in range(4) if p + s])
def test_check_env_and_ground_truth_on_every_mix(num_push, num_switch):
    env = make(num_push=num_push, num_switch=num_switch, image_size=24)
    with pytest.warns(UserWarning, match="infinity"):  # the state rows are unbounded (velocities)
        check_env(env, skip_render_check=True)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(env.exploration_action(np.random.default_rng(0)))
    check_ground_truth(info, (24, 24))
    assert info["objects"].shape == (1 + num_push + num_switch, len(env.attribute_names))
    for c, name in enumerate(env.class_names):  # the columns a class lacks stay 0
        absent = [i for i, a in enumerate(env.attribute_names) if a not in CLASS_ATTRIBUTES[name]]
        assert not info["objects"][info["classes"] == c][:, absent].any()


def test_same_seed_same_trajectory_and_options_round_trip():
    env = make(num_push=2, num_switch=1, split="test", images=False)
    rng = np.random.default_rng(3)
    actions = [env.exploration_action(rng) for _ in range(15)]
    _, first = run(env, 7, actions)
    again = gym.make("daft/PushSwitch-v0", **env.options()).unwrapped
    _, second = run(again, 7, actions)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a["objects"], b["objects"])
        np.testing.assert_array_equal(a["contacts"], b["contacts"])
    _, other = run(again, 8, actions)
    assert not np.array_equal(first[0]["objects"], other[0]["objects"])


def test_scripted_controller_pushes_a_box_and_flips_a_switch():
    for kwargs in ({"num_push": 1, "num_switch": 0}, {"num_push": 0, "num_switch": 1}):
        env = make(images=False, **kwargs)
        solved = 0
        for seed in range(10):
            _, infos = run(env, seed)
            assert infos[0]["goal_distance"] > 1.0  # the goal is not met at the start
            solved += infos[-1]["is_success"]
            assert any(i["action_target"] == 1 for i in infos[1:])  # the effector touched the box or switch
        assert solved >= 8, (kwargs, solved)


@pytest.mark.parametrize("kind", ["push", "switch"])
def test_latent_parameters_change_what_the_same_actions_do(kind):
    counts = {"num_push": 1, "num_switch": 0} if kind == "push" else {"num_push": 0, "num_switch": 1}
    column = slice(0, 2) if kind == "push" else slice(7, 8)
    light = make(images=False, masses=[1.0], frictions=[0.1], **counts)
    actions, infos = run(light, 1)
    travel = [np.linalg.norm(i["objects"][1, column] - infos[0]["objects"][1, column]) for i in infos]
    actions = actions[:int(np.argmax(np.array(travel) >= travel[-1] / 2))]  # until the light one is halfway
    moved = {}
    for name, mass, friction in (("light", 1.0, 0.1), ("heavy", 13.0, 0.1), ("rough", 1.0, 1.3)):
        env = make(images=False, masses=[mass], frictions=[friction], **counts)
        _, infos = run(env, 1, actions)
        moved[name] = float(np.linalg.norm(infos[-1]["objects"][1, column] - infos[0]["objects"][1, column]))
    assert moved["heavy"] < 0.9 * moved["light"] and moved["rough"] < 0.9 * moved["light"], moved


def test_exploration_touches_boxes_and_switches_and_reports_contacts():
    env = make(num_push=2, num_switch=2, images=False)
    rng = np.random.default_rng(0)
    targets, contacts, start = [], np.zeros((5, 5), bool), None
    for episode in range(3):
        _, info = env.reset(seed=episode)
        start = info["objects"] if start is None else start
        for _ in range(120):
            _, _, _, _, info = env.step(env.exploration_action(rng))
            targets.append(info["action_target"])
            contacts |= info["contacts"]
            assert (info["contacts"] == info["contacts"].T).all() and not info["contacts"].diagonal().any()
    counts = np.bincount(np.array(targets) + 1, minlength=6)
    assert (counts[2:] > 0).all(), counts  # every box and switch was pushed at some point
    assert contacts[0, 1:].all()


def test_settings_and_parameter_sets_are_the_papers():
    assert SPLITS["train"] == ((4.0, 6.0, 8.0, 10.0), (0.4, 0.6, 0.8, 1.0))
    assert set(SPLITS["test"][0]) == {1.0, 2.0, 3.0, 11.0, 13.0} | {3.0, 5.0, 7.0, 9.0}
    assert set(SPLITS["test"][1]) == {0.1, 0.2, 1.1, 1.3} | {0.5, 0.7, 0.9}
    assert set(TRAINING_TASKS) == {(1, 0), (0, 1), (2, 0), (0, 2)}
    counts = {name: (p, s) for name, (p, s, _) in SETTINGS.items()}
    assert counts["2-Push + 2-Switch (S)"] == (2, 2) and counts["3-Push + 3-Switch (L+O+S)"] == (3, 3)
    assert counts["3-Push (L+O)"] == (3, 0) and counts["2-Switch (L)"] == (0, 2) and len(SETTINGS) == 8
    for name, (_, _, split) in SETTINGS.items():
        assert (split == "test") == ("L" in name.split("(")[1])
    env = make(num_push=3, num_switch=3, split="test", images=False)
    seen = np.concatenate([env.reset(seed=s)[1]["objects"][1:, 12:14] for s in range(40)])
    for column, values in enumerate(SPLITS["test"]):
        assert set(np.round(seen[:, column].astype(float), 3)) <= set(values)


@pytest.mark.parametrize("kwargs, message", [
    ({"num_push": 4}, "num_push"), ({"num_push": 0, "num_switch": 0}, "at least one"),
    ({"split": "val"}, "unknown split"), ({"masses": []}, "masses"), ({"frictions": [0.5, -1]}, "frictions"),
    ({"max_steps": 0}, "max_steps"), ({"images": False, "render_mode": "rgb_array"}, "images=True"),
])
def test_bad_options_are_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_bad_actions_are_rejected():
    env = make(images=False)
    env.reset(seed=0)
    for action in (np.zeros(3), np.array([0, 0, 2.0, 0]), np.array([np.nan, 0, 0, 0])):
        with pytest.raises(ValueError, match="action"):
            env.step(action)


def test_symbolic_mode_has_no_image_and_the_same_state():
    seen = [make(num_push=1, num_switch=1, images=i) for i in (True, False)]
    obs = [env.reset(seed=2)[0] for env in seen]
    assert "image" in obs[0] and "image" not in obs[1]
    np.testing.assert_array_equal(obs[0]["state"], obs[1]["state"])
