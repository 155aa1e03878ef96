"""daft/Sprites-v0: API, determinism, ground truth against pixels, tasks, physics and bad input."""

from __future__ import annotations

import inspect
import json
import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import data  # noqa: F401  (registers the ids)
from data.envs.base import check_ground_truth
from data.envs.sprites import ATTRIBUTE_NAMES, SpritesEnv
from data.envs.sprites_physics import AGENT_STEP, SpritesWorld
from data.envs.sprites_render import BACKGROUND_RGB, COLOUR_NAMES, GOAL_RGB, PALETTE_RGB
from data.envs.sprites_tasks import AGENT_LOOK, TASKS

UP, LEFT, DOWN, RIGHT = range(4)


def _rollout(env: gym.Env, seed: int, steps: int) -> list[tuple[np.ndarray, dict]]:
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(env.unwrapped.exploration_action(rng))
        out.append((obs, info))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs, info))
    return out


def _same(a: list[tuple[np.ndarray, dict]], b: list[tuple[np.ndarray, dict]]) -> bool:
    keys = ("masks", "objects", "classes", "contacts", "action_target", "target")
    return len(a) == len(b) and all(
        np.array_equal(oa, ob) and all(np.array_equal(ia[k], ib[k]) for k in keys) for (oa, ia), (ob, ib) in zip(a, b)
    )


def test_check_env_passes() -> None:
    env = gym.make("daft/Sprites-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert np.array_equal(env.render(), obs)


@pytest.mark.parametrize("task", TASKS)
def test_ground_truth_contract_and_determinism(task: str) -> None:
    env = gym.make("daft/Sprites-v0", task=task, image_size=(48, 40))
    first = _rollout(env, seed=3, steps=60)
    for obs, info in first:
        assert obs.shape == (48, 40, 3) and obs.dtype == np.uint8
        check_ground_truth(info, (48, 40))
        m = len(info["classes"])
        assert info["objects"].shape == (m, len(ATTRIBUTE_NAMES)) and m <= env.unwrapped.max_objects
        assert np.array_equal(info["contacts"], info["contacts"].T) and not info["contacts"].diagonal().any()
    assert first[0][1]["action_target"] == -1 and first[1][1]["action_target"] == 0
    assert _same(first, _rollout(gym.make("daft/Sprites-v0", task=task, image_size=(48, 40)), seed=3, steps=60))
    assert not _same(first, _rollout(env, seed=4, steps=60))
    assert not np.shares_memory(first[1][0], first[2][0])
    assert not np.shares_memory(first[1][1]["masks"], first[2][1]["masks"])


def test_options_round_trip_through_json() -> None:
    env = SpritesEnv(task="property_comparison", split="test", scale=0.12, image_size=(32, 48), reward="dense")
    options = json.loads(json.dumps(env.options()))
    rebuilt = gym.make("daft/Sprites-v0", **options).unwrapped
    assert rebuilt.options() == env.options()
    assert _same(_rollout(env, seed=5, steps=20), _rollout(rebuilt, seed=5, steps=20))


def test_docstring_documents_every_argument_and_action() -> None:
    doc = SpritesEnv.__doc__
    arguments = doc[doc.index("## Arguments") :]
    documented = re.findall(r"^\s*\| (\w+) \|", arguments, flags=re.MULTILINE)
    assert documented[1:] == list(inspect.signature(SpritesEnv.__init__).parameters)[1:]
    actions = re.findall(r"^\s*\| (\d) +\| (\w+) +\|", doc, flags=re.MULTILINE)
    assert [name for _, name in actions] == list(SpritesEnv.action_names)


def test_presets_and_counts() -> None:
    train, test = SpritesEnv(split="train"), SpritesEnv(split="test")
    assert set(train.colours) == {"green", "red", "yellow"} and set(train.shapes) == {"circle", "square"}
    assert train.num_objects == (3, 5, 7) and train.max_objects == 8
    assert set(test.colours) == set(COLOUR_NAMES) and "triangle" in test.shapes and test.num_objects == (2, 4, 6, 8)
    assert SpritesEnv(task="object_comparison", split="test").num_objects == (4, 6, 8)
    single = SpritesEnv(task="free", num_objects=1, split="test", agent_position=None)
    classes = set()
    for seed in range(30):
        _, info = single.reset(seed=seed)
        assert len(info["classes"]) == 2 and single.max_objects == 2
        classes.add(int(info["classes"][1]))
    assert classes == {0, 1, 2}


def test_no_sprite_looks_like_the_agent() -> None:
    for task in ("free", "object_goal", "object_comparison", "property_comparison"):
        env = SpritesEnv(task=task, split="train")
        for seed in range(20):
            _, info = env.reset(seed=seed)
            colours, classes = info["objects"][:, ATTRIBUTE_NAMES.index("colour")], info["classes"]
            looks = [(COLOUR_NAMES[int(c)], env.class_names[k]) for c, k in zip(colours, classes)]
            assert looks[0] == AGENT_LOOK and AGENT_LOOK not in looks[1:]


def test_comparison_targets_are_unique() -> None:
    for task in ("object_comparison", "property_comparison"):
        env = SpritesEnv(task=task, split="test", num_objects=(3, 5, 8))
        for seed in range(25):
            _, info = env.reset(seed=seed)
            colours = info["objects"][1:, ATTRIBUTE_NAMES.index("colour")].astype(int)
            looks = list(zip(colours, info["classes"][1:]))
            target = info["target"] - 1
            others = [look for i, look in enumerate(looks) if i != target]
            if task == "object_comparison":
                assert len(set(others)) == 1 and looks[target] != others[0]
            unique = [any(sum(other[p] == look[p] for other in looks) == 1 for p in (0, 1)) for look in looks]
            assert unique[target] and sum(unique) == 1


def test_masks_agree_with_pixels() -> None:
    env = SpritesEnv(task="object_interaction", split="test", num_objects=6, image_size=(64, 80))
    env.reset(seed=11)
    for _ in range(3):
        obs, *_, info = env.step(UP)
    masks, colours = info["masks"], info["objects"][:, ATTRIBUTE_NAMES.index("colour")].astype(int)
    assert set(np.unique(masks)) == set(range(len(colours) + 1))
    padded = np.pad(masks, 1, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3))  # (H, W, 3, 3)
    interior = (windows == masks[..., None, None]).all(axis=(2, 3))  # (H, W)
    near = [(windows == i + 1).any(axis=(2, 3)) for i in range(len(colours))]  # (H, W) each
    background = np.array(BACKGROUND_RGB, dtype=float)
    for i, colour_index in enumerate(colours):
        colour = np.array(PALETTE_RGB[COLOUR_NAMES[colour_index]], dtype=float)
        own = masks == i + 1
        assert (own & interior).sum() > 10 and (obs[own & interior] == colour).all()
        # Anti-aliased coverage around the sprite: its sum is the sprite's area, and the mask holds the pixels
        # the sprite mostly covers.
        region = (near[i] | own) & ((masks == 0) | own)
        coverage = np.zeros(masks.shape)
        direction = colour - background
        coverage[region] = (obs[region] - background) @ direction / np.dot(direction, direction)
        coverage = np.clip(coverage, 0.0, 1.0)
        shape = env.class_names[info["classes"][i]]
        true_area = {"circle": np.pi / 4, "square": 1.0, "triangle": 0.5}[shape] * (env.scale**2 * 64 * 80)  # pixels
        assert abs(coverage.sum() - true_area) <= 0.05 * true_area
        assert abs(own.sum() - true_area) <= 0.15 * true_area
        assert (own & (coverage < 0.25)).sum() <= 1 and (~own & region & (coverage > 0.75)).sum() <= 1
    far = (masks == 0) & interior & ~np.any(near, axis=0)
    plain = (obs[far] == BACKGROUND_RGB).all(axis=1) | (obs[far] == GOAL_RGB).all(axis=1)
    assert plain.mean() > 0.98


def test_agent_moves_one_step_per_action_and_row_zero_is_the_top() -> None:
    env = SpritesEnv(task="free", num_objects=1, agent_position=(0.5, 0.5))
    _, info = env.reset(seed=0)
    start = info["objects"][0, :2].copy()
    moves = {UP: (0, 1), LEFT: (-1, 0), DOWN: (0, -1), RIGHT: (1, 0)}
    for action, direction in moves.items():
        _, info = env.reset(seed=0)
        if np.linalg.norm(info["objects"][1, :2] - start - AGENT_STEP * np.array(direction)) < 0.3:
            continue  # the sprite is in the way; the free moves are checked in the other directions
        _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["objects"][0, :2], start + AGENT_STEP * np.array(direction), atol=1e-6)
        np.testing.assert_allclose(info["objects"][0, 2:4], AGENT_STEP * np.array(direction), atol=1e-6)
    for _ in range(12):
        _, _, _, _, info = env.step(UP)
    rows = np.flatnonzero((info["masks"] == 1).any(axis=1))
    assert rows.min() == 0 and info["objects"][0, 1] > 0.9


def test_contacts_include_every_pair_touching_after_the_step() -> None:
    positions = np.array([[0.5, 0.5], [0.5, 0.72], [0.72, 0.5], [0.5, 0.28], [0.28, 0.5], [0.8, 0.8]])
    shapes = ["circle", "square", "triangle", "circle", "square", "triangle"]
    world = SpritesWorld(shapes, 0.15, positions, np.full(6, 4.0), np.full(6, 0.4), 0.7)
    index = {next(iter(body.shapes)): i for i, body in enumerate(world._bodies)}
    seen = np.zeros((6, 6), dtype=bool)
    for direction in [(0.0, 1.0)] * 3 + [(1.0, 0.0)] * 4 + [(0.0, -1.0)] * 8 + [(-1.0, 0.0)] * 8:
        world.step(direction)
        contacts = world.contacts()
        for shape, i in index.items():
            for hit in world._space.shape_query(shape):
                if hit.shape in index and min(p.distance for p in hit.contact_point_set.points) < 0:
                    assert contacts[i, index[hit.shape]]
        seen |= contacts
    assert seen[0, 1:5].sum() >= 3 and not seen.diagonal().any() and np.array_equal(seen, seen.T)


def _push_distance(mass: float, friction: float, pushes: int) -> float:
    """How far a sprite 0.02 ahead of the agent ends up after ``pushes`` steps into it and a retreat."""
    positions = np.array([[0.3, 0.5], [0.47, 0.5]])
    world = SpritesWorld(["circle", "square"], 0.15, positions, np.array([1.0, mass]), np.array([0.0, friction]), 0.7)
    for direction in [(1.0, 0.0)] * pushes + [(-1.0, 0.0)] * 12:
        world.step(direction)
    assert np.allclose(world.state()[1, 2:], 0.0)
    return float(world.state()[1, 0] - positions[1, 0])


def test_pushing_depends_on_mass_and_friction() -> None:
    # One step: the agent's momentum and its limited drive send a lighter or smoother sprite much further.
    assert _push_distance(4.0, 0.6, 1) > 2 * _push_distance(10.0, 0.6, 1) > 0.02
    assert _push_distance(6.0, 0.4, 1) > 1.3 * _push_distance(6.0, 1.0, 1)
    # A sustained push brings any sprite up to the agent's speed; the light one gets there sooner.
    light, heavy = _push_distance(4.0, 0.6, 4), _push_distance(10.0, 0.6, 4)
    smooth, rough = _push_distance(6.0, 0.4, 4), _push_distance(6.0, 1.0, 4)
    assert light > heavy + 0.015 and smooth > rough + 0.03 and heavy > 0.1


def test_env_pushing_lighter_sprite_slides_further() -> None:
    def displacement(mass: float) -> float:
        env = SpritesEnv(task="free", num_objects=1, masses=(mass,), frictions=(0.6,), agent_position=(0.2, 0.5))
        seed = next(s for s in range(200) if _sprite_ahead(env.reset(seed=s)[1]))
        _, info = env.reset(seed=seed)
        start = info["objects"][1, 0]
        approach = int(np.ceil((start - 0.2 - env.scale) / AGENT_STEP))
        touched = False
        for action in [RIGHT] * (approach + 3) + [LEFT] * 10:
            _, _, _, _, info = env.step(action)
            touched |= bool(info["contacts"][0, 1])
        assert touched
        return float(info["objects"][1, 0] - start)

    assert displacement(4.0) > displacement(10.0) + 0.02


def _sprite_ahead(info: dict) -> bool:
    x, y = info["objects"][1, :2]
    return 0.45 < x < 0.6 and abs(y - 0.5) < 0.03


def _greedy(env: SpritesEnv, seed: int, goal_index: int, max_steps: int = 100) -> tuple[float, bool, dict]:
    """From the scene of ``seed``, walk the agent straight at object ``goal_index``, larger axis gap first."""
    _, info = env.reset(seed=seed)
    for _ in range(max_steps):
        gap = info["objects"][goal_index, :2] - info["objects"][0, :2]
        axis = int(abs(gap[1]) > abs(gap[0]))
        action = (RIGHT if gap[0] > 0 else LEFT) if axis == 0 else (UP if gap[1] > 0 else DOWN)
        _, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return reward, terminated, info
    return 0.0, False, info


@pytest.mark.parametrize("task", ["object_goal", "object_comparison", "property_comparison"])
def test_touch_tasks_succeed_on_the_target_and_fail_on_others(task: str) -> None:
    env = SpritesEnv(task=task, split="train", num_objects=3)
    wins = losses = 0
    for seed in range(12):
        _, info = env.reset(seed=seed)
        target = info["target"]
        reward, terminated, info = _greedy(env, seed, target)
        assert terminated and info["is_success"] == (reward == 1.0)
        wins += reward == 1.0
        distractor = 1 if target != 1 else 2
        reward, terminated, info = _greedy(env, seed, distractor)
        assert terminated and reward in (0.0, 1.0) and info["is_success"] == (reward == 1.0)
        losses += reward == 0.0
    assert wins >= 8 and losses >= 8


def _step_along(axis: int, sign: float) -> int:
    return (RIGHT if sign > 0 else LEFT) if axis == 0 else (UP if sign > 0 else DOWN)


def _pushing_action(agent: np.ndarray, box: np.ndarray, axis: int) -> int:
    """Get behind ``box`` on its +``axis`` side without touching it, line up, then push it towards -``axis``."""
    side = 1 - axis
    ahead = agent[axis] - box[axis]
    offset = agent[side] - box[side]
    if ahead >= 0.155:  # clear of the box: line up on it, then close in
        return _step_along(side, -offset) if abs(offset) > 0.03 else _step_along(axis, -1)
    if ahead >= 0.1 and abs(offset) <= 0.03:  # lined up against it: push
        return _step_along(axis, -1)
    if ahead >= 0.1:  # beside it: back off before lining up
        return _step_along(axis, 1)
    lane = box[side] + (0.2 if box[side] < 0.6 else -0.2)  # a lane that passes the box at a safe distance
    if abs(offset) < 0.2:
        return _step_along(side, lane - agent[side])
    return _step_along(axis, 1)


def _push_episode(env: SpritesEnv, seed: int, index: int) -> tuple[float, bool]:
    """Push object ``index`` left, then down into the bottom-left goal; the final reward and termination."""
    _, info = env.reset(seed=seed)
    while True:
        agent, box = info["objects"][0, :2], info["objects"][index, :2]
        action = _pushing_action(agent, box, axis=0 if box[0] > 0.2 else 1)
        _, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return reward, terminated


def _pushable(position: np.ndarray) -> bool:
    """Whether a sprite can be pushed left and down from behind without a wall in the way."""
    return bool(((position > 0.3) & (position < 0.75)).all())


def test_interaction_succeeds_with_the_target_and_fails_with_a_distractor() -> None:
    alone = SpritesEnv(task="object_interaction", num_objects=1, frictions=(1.0,))
    seeds = [seed for seed in range(100) if _pushable(alone.reset(seed=seed)[1]["objects"][1, :2])]
    wins = [_push_episode(alone, seed, 1) for seed in seeds]
    assert len(wins) >= 4 and all(end == (1.0, True) for end in wins)
    pair = SpritesEnv(task="object_interaction", num_objects=2, frictions=(1.0,))
    losses = []
    for seed in range(400):
        objects, target = (info := pair.reset(seed=seed)[1])["objects"], info["target"]
        distractor = 3 - target
        if _pushable(objects[distractor, :2]) and (objects[target, :2] > 0.7).all():  # the target stays out of the way
            losses.append(_push_episode(pair, seed, distractor))
    assert len(losses) >= 4 and all(end == (0.0, True) for end in losses)


def test_dense_reward_is_the_sum_of_its_terms() -> None:
    env = SpritesEnv(task="object_goal", reward="dense", num_objects=3)
    _, info = env.reset(seed=2)
    target = info["target"]
    total = 0.0
    for _ in range(30):
        gap = info["objects"][target, :2] - info["objects"][0, :2]
        action = (RIGHT if gap[0] > 0 else LEFT) if abs(gap[0]) > abs(gap[1]) else (UP if gap[1] > 0 else DOWN)
        _, reward, terminated, truncated, info = env.step(action)
        assert reward == info["reward_success"] + info["reward_shaping"]
        total += info["reward_shaping"]
        if terminated or truncated:
            break
    assert total > 0.1


def test_truncates_at_the_step_limit() -> None:
    env = SpritesEnv(task="free", max_steps=7)
    env.reset(seed=0)
    ends = [env.step(UP if k % 2 else DOWN)[3] for k in range(7)]
    assert ends == [False] * 6 + [True]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"task": "fetch"}, "unknown task 'fetch'; valid: 'object_goal'"),
        ({"split": "val"}, "unknown split 'val'; valid: 'train', 'test'"),
        ({"colours": ["red", "purple"]}, "unknown colour 'purple'; valid: 'red', 'green', 'yellow', 'blue'"),
        ({"shapes": ["star"]}, "unknown shape 'star'; valid: 'circle', 'square', 'triangle'"),
        ({"target": ("red", "circle")}, "looks like the agent"),
        ({"target": ("blue", "hexagon")}, "unknown target shape 'hexagon'"),
        ({"num_objects": 40}, "do not fit in the arena"),
        ({"num_objects": 12, "scale": 0.2}, "at most"),
        ({"num_objects": 0}, "num_objects must be an integer >= 1"),
        ({"num_objects": []}, "num_objects must be a non-empty sequence"),
        ({"task": "object_comparison", "num_objects": 2}, "needs num_objects >= 3"),
        ({"colours": ["red"], "shapes": ["circle"]}, "leave no look besides the agent"),
        ({"scale": 0.0}, "scale must be a finite number"),
        ({"masses": (4.0, -1.0)}, "mass must be a finite number"),
        ({"image_size": (64,)}, "image_size must be an int or (H, W)"),
        ({"reward": "shaped"}, "unknown reward 'shaped'; valid: 'sparse', 'dense'"),
        ({"goal_region": (0.5, 0.0, 0.2, 0.3)}, "goal_region"),
        ({"render_mode": "human"}, "unknown render_mode 'human'"),
    ],
)
def test_bad_options_raise_clear_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")) as error:
        SpritesEnv(**kwargs)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("action", [4, -1, 1.5, "up", True, np.array([1, 2])])
def test_bad_actions_raise_clear_errors(action: object) -> None:
    env = SpritesEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in 0\.\.3 \(up, left, down, right\)"):
        env.step(action)
    assert env.step(np.int64(2))[4]["action_target"] == 0 and env.step(np.array(3))[4]["action_target"] == 0


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        SpritesEnv().step(0)
