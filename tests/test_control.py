"""Control: the CEM planner, the goal matching, the oracle planner, and the ``daft-control stacking`` command."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import data  # noqa: F401  (registers the scenes)
from control import CEM, CEMConfig, MPCAgent, ObjectPickPlace, SimulatorModel, SymbolicObserver, match_goal
from control.actions import BoxPickPlace
from control.cli import DEMO_MODEL, main
from control.evaluate import episode_seed
from control.export import main as export_main
from control.models import WorldModelPlanner
from data.output import OutputLock
from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY
from worldmodel.nn.baselines import MLPWorldModel
from worldmodel.nn.model import FactoredWorldModel

from helpers import assert_refused

TIMING = ("seconds_per_action",)


def untrained_checkpoint(path: Path, attributes: tuple[str, ...], mlp_slots: int | None = None) -> Path:
    """A world-model checkpoint in the format of `daft-worldmodel fit` (untrained: for plumbing, not for skill);
    an MLP baseline with ``mlp_slots`` object slots when given."""
    n = len(attributes)
    spec = {"attribute_names": list(attributes), "class_names": ["cube", "cylinder"], "attribute_dim": 1,
            "action_kind": "continuous", "action_size": 4, "state_mean": [0.0] * n, "state_std": [1.0] * n,
            "reward_mean": 0.0, "reward_std": 1.0}
    if mlp_slots is None:
        config, core_class = {"spec": spec, "mlp_hidden": 8, "gru_hidden": 8}, FactoredWorldModel
    else:
        config, core_class = {"spec": spec, "max_objects": mlp_slots, "hidden": 8}, MLPWorldModel
    core = core_class(**config)
    torch.save({CORE_KEY: config, CORE_CLASS_KEY: core_class.__name__,
                "state_dict": {f"core.{k}": v for k, v in core.state_dict().items()}}, path)
    return path


def without_timing(results: dict) -> dict:
    return {**results, "rows": [{k: v for k, v in row.items() if k not in TIMING} for row in results["rows"]]}


# --- the planner ----------------------------------------------------------------------------------------------

def test_cem_finds_the_optimum_of_a_quadratic():
    target = torch.tensor([[0.3, -0.6, 0.1, 0.8], [-0.2, 0.4, -0.5, 0.0]], dtype=torch.float64)  # (H, 4)
    one = torch.ones(1, dtype=torch.bool)
    start = BoxPickPlace().initial(2, one, torch.zeros(1, 3), one, torch.zeros(1, 3))
    cem = CEM(CEMConfig(samples=300, iterations=8, min_std=0.001))
    result = cem.plan(lambda c: ((c - target) ** 2).sum((-1, -2)), start, torch.Generator().manual_seed(0))
    assert torch.allclose(result.best, target, atol=0.05)
    assert result.iteration_costs[-1, 0] <= result.iteration_costs[0, 0]  # the best never gets worse
    assert result.best_cost == pytest.approx(float(((result.best - target) ** 2).sum()))


def test_cem_learns_the_choice_and_its_own_place_per_choice():
    space = ObjectPickPlace()
    valid = torch.ones(3, dtype=torch.bool)
    goals = torch.tensor([[0.5, 0.5, 0.5], [-0.5, 0.0, 0.5], [0.0, -0.5, 0.5]], dtype=torch.float64)
    start = space.initial(1, valid, goals, valid, -goals)
    wanted = torch.tensor([-0.2, 0.2], dtype=torch.float64)  # object 1, placed 1.4 block widths from its goal

    def cost(c):
        return (c[:, 0, 0] != 1).double() * 10 + ((c[:, 0, 1:] - wanted) ** 2).sum(-1)

    result = CEM(CEMConfig(samples=200, iterations=10)).plan(cost, start, torch.Generator().manual_seed(1))
    assert int(result.best[0, 0]) == 1
    assert torch.allclose(result.best[0, 1:], wanted, atol=0.05)
    assert result.distribution.probs[0].argmax() == 1
    # the other objects' place distributions were not dragged to object 1's place
    assert torch.allclose(result.distribution.mean[0, 0], goals[0, :2], atol=0.2)


def test_an_empty_slot_is_never_picked_even_after_a_warm_start():
    space = ObjectPickPlace()
    goals = torch.zeros(3, 3, dtype=torch.float64)
    positions = torch.tensor([[0.5, 0.0, 0.5], [0.0, 0.5, 0.5], [-0.5, 0.0, 0.5]], dtype=torch.float64)
    first = space.initial(2, torch.ones(3, dtype=torch.bool), goals, torch.ones(3, dtype=torch.bool), positions)
    result = CEM(CEMConfig(samples=50, iterations=2)).plan(lambda c: c[:, :, 1].sum(-1), first,
                                                           torch.Generator().manual_seed(0))
    valid = torch.tensor([True, False, True])  # slot 1 no longer holds an object
    start = result.distribution.shifted(space.initial(2, valid, goals, valid, positions))
    assert (start.probs[:, [1, 4]] == 0).all()  # neither towards its goal nor aside
    later = CEM(CEMConfig(samples=50, iterations=3)).plan(lambda c: c[:, :, 1].sum(-1), start,
                                                          torch.Generator().manual_seed(1))
    assert (later.distribution.probs[:, [1, 4]] == 0).all()
    assert (space.picked(later.elites, 3) != 1).all()


def test_cem_config_rejects_bad_values():
    for bad in ({"samples": 1}, {"iterations": 0}, {"elite_frac": 0.0}, {"momentum": 1.0}, {"mppi_temperature": 0.0}):
        with pytest.raises(ValueError):
            CEMConfig(**bad)


def test_mppi_weighting_plans_too():
    target = torch.tensor([[0.2, 0.2, -0.4, 0.4]], dtype=torch.float64)
    one = torch.ones(1, dtype=torch.bool)
    start = BoxPickPlace().initial(1, one, torch.zeros(1, 3), one, torch.zeros(1, 3))
    result = CEM(CEMConfig(samples=200, iterations=8, mppi_temperature=0.05, min_std=0.001)).plan(
        lambda c: ((c - target) ** 2).sum((-1, -2)), start, torch.Generator().manual_seed(0))
    assert torch.allclose(result.best, target, atol=0.1)


def test_a_later_pick_of_a_moved_object_aims_where_the_plan_put_it():
    positions = torch.tensor([[0.1, 0.2, 0.5], [-0.3, 0.4, 0.5]], dtype=torch.float64)
    # choices 0, 1 place objects 0, 1 towards their goals, choices 2, 3 set them aside
    candidates = torch.tensor([[[0, 0.5, 0.6], [2, -0.7, 0.1]], [[0, 0.5, 0.6], [1, 0.0, 0.0]]], dtype=torch.float64)
    actions = ObjectPickPlace().to_env(candidates, positions)  # (2, 2, 4)
    assert actions[0, 0].tolist() == [0.1, 0.2, 0.5, 0.6]
    assert actions[0, 1].tolist() == [0.5, 0.6, -0.7, 0.1]  # object 0 again: picked where step 1 placed it
    assert actions[1, 1].tolist() == [-0.3, 0.4, 0.0, 0.0]


def test_setting_aside_starts_near_the_goal_clear_of_every_block_and_goal_place():
    from control.actions import ASIDE_CLEARANCE
    from control.goals import BW

    positions = torch.tensor([[0.0, 0.0, 0.5], [0.3, 0.0, 0.5], [0.6, 0.6, 0.5]], dtype=torch.float64)
    goals = torch.tensor([[-0.5, 0.5, 0.5], [-0.5, 0.5, 1.5], [0.5, -0.5, 0.5]], dtype=torch.float64)
    valid = torch.tensor([True, True, False])  # the third slot is empty: neither it nor its goal counts
    start = ObjectPickPlace().initial(2, valid, goals, valid, positions)
    assert start.probs[0, :2].sum() == pytest.approx(0.75) and start.probs[0, 3:5].sum() == pytest.approx(0.25)
    assert (start.probs[:, [2, 5]] == 0).all()
    assert torch.equal(start.mean[0, 0], goals[0, :2])
    aside = start.mean[0, 3:5]  # (2, 2) the aside place points of objects 0 and 1 (same goal place)
    obstacles = torch.cat([positions[:2, :2], goals[:1, :2]])  # (3, 2)
    assert (torch.cdist(aside, obstacles) >= ASIDE_CLEARANCE - 1e-9).all()
    assert (aside - goals[:2, :2]).norm(dim=-1).max() < ASIDE_CLEARANCE + 0.25 * BW  # no farther than it must


# --- goals ----------------------------------------------------------------------------------------------------

def test_goal_matching_is_invariant_to_a_permutation_of_the_slots():
    rng = np.random.default_rng(0)
    identity = rng.uniform(size=(6, 3))  # e.g. mean slot colours
    valid = np.array([1, 1, 0, 1, 1, 1], bool)
    goal_identity = identity[[3, 0, 5, 1, 4, 2]] + rng.normal(0, 0.01, (6, 3))
    goal_valid = np.array([1, 1, 1, 1, 1, 0], bool)  # goal slot 5 shows object 2, which is not present
    match = match_goal(identity, valid, goal_identity, goal_valid)
    assert match.tolist() == [1, 3, -1, 0, 4, 2]
    for seed in range(3):
        order = np.random.default_rng(seed).permutation(6)
        assert (match_goal(identity[order], valid[order], goal_identity, goal_valid) == match[order]).all()
        goal_order = np.random.default_rng(seed + 10).permutation(6)  # new goal slot j is old slot goal_order[j]
        regoal = match_goal(identity, valid, goal_identity[goal_order], goal_valid[goal_order])
        assert (np.where(regoal >= 0, goal_order[np.maximum(regoal, 0)], -1) == match).all()


def test_the_cost_weighs_a_tower_bottom_by_what_it_carries_and_rewards_each_placed_block():
    from control.goals import BW, goal_cost, support_weights

    # a goal tower of blocks 0 (bottom), 1, 2 at (0.4, 0.4), and block 3 alone; a read-out's goal is only near
    goal = torch.tensor([[0.4, 0.4, 0.5], [0.41, 0.4, 1.5], [0.4, 0.39, 2.5], [-0.4, -0.4, 0.5]], dtype=torch.float64)
    valid = torch.ones(4, dtype=torch.bool)
    assert support_weights(goal, valid).tolist() == [3, 2, 1, 1]
    assert support_weights(goal, torch.tensor([True, True, False, True])).tolist() == [2, 1, 0, 1]
    # the same error (0.9 block widths, outside the tolerance) costs more at the tower's bottom than on top of it
    bottom_off, top_off = goal.clone()[None].repeat(2, 1, 1), goal.clone()[None].repeat(2, 1, 1)
    bottom_off[0, 0, 0] += 0.9 * BW
    top_off[0, 2, 0] += 0.9 * BW
    assert goal_cost(bottom_off[:1], goal, valid) > goal_cost(top_off[:1], goal, valid)
    # inside the tolerance a block costs its distance only: 0.6 -> 0.4 gains more than 0.4 -> 0.2
    costs = [goal_cost((goal + torch.tensor([d * BW, 0, 0]) * torch.tensor([[0], [0], [0], [1]]))[None], goal, valid)
             for d in (0.6, 0.4, 0.2)]
    assert costs[0] - costs[1] > costs[1] - costs[2] + 0.1

def test_the_rows_give_the_landing_height_error_where_a_block_lands_on_another():
    from control.evaluate import BenchmarkSettings
    from control.results import summarise

    def step(predicted_z, real_z):
        return {"action": [0.0] * 4, "moved": 0, "distance": 1.0, "predicted_distance": 1.0,
                "predicted_landing": [0.0, 0.0, predicted_z], "real_landing": [0.0, 0.0, real_z], "landing_error": 0.0}

    record = {"model": "m", "blocks": 2, "episode": 0, "eval_seed": 0, "success": False, "steps": 3,
              "final_distance": 1.0, "seconds_per_action": 0.1,
              "step_log": [step(0.5, 1.5), step(0.5, 0.5), step(2.0, 2.5)]}  # on a block, on the table, on a block
    rows = summarise([record], BenchmarkSettings(models=("m",), blocks=(2,), episodes=1))
    assert rows[0]["stacked_landing_z_error"] == pytest.approx(0.75)  # median of 1.0 and 0.5; the table move left out
    no_landing = {**record, "step_log": [{"action": [0.0] * 4, "moved": 0, "distance": 1.0}]}
    assert summarise([no_landing], BenchmarkSettings(models=("m",), blocks=(2,), episodes=1))[0][
        "stacked_landing_z_error"] is None


# --- the oracle planner ---------------------------------------------------------------------------------------

def test_the_simulator_model_predicts_the_real_step_and_restores_the_scene():
    env = gym.make("daft/Stacking-v0", num_blocks=2, split="test", image_size=16)
    _, info = env.reset(seed=3)
    model = SimulatorModel(env.unwrapped)
    before = info["objects"][:, :3].copy()
    action = np.array([*before[0, :2], 0.3, -0.4])
    states = torch.from_numpy(info["objects"]).double()
    predicted = model.predict(states, None, None, torch.tensor(action)[None, None])  # (1, 1, 2, 12)
    assert np.allclose(env.unwrapped.block_positions(), before, atol=1e-6)  # restored
    _, _, _, _, info = env.step(action.astype(np.float32))
    assert np.allclose(predicted[0, 0, :, :3].numpy(), info["objects"][:, :3], atol=1e-3)


def test_the_oracle_planner_solves_a_two_block_goal():
    env = gym.make("daft/Stacking-v0", num_blocks=2, split="train", image_size=16)
    model = SimulatorModel(env.unwrapped)
    agent = MPCAgent(model, ObjectPickPlace(), CEMConfig(samples=64, iterations=3), horizon=2)
    observer = SymbolicObserver(model.attribute_names)
    seed = episode_seed(0, 2, 1)
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(observer.observe(obs, info)).action)
        done = terminated or truncated
    assert info["is_success"], info["goal_distance"]


def test_the_oracle_planner_first_clears_a_block_standing_by_a_goal_place():
    from control.goals import BW
    from control.observers import Observation

    env = gym.make("daft/Stacking-v0", num_blocks=2, split="test", image_size=16)
    env.reset(seed=0)
    scene = env.unwrapped
    # goal: block 0 at the table's centre, block 1 on it; block 1 stands 0.6 block widths from that place, so block 0
    # cannot be put down there; block 0 waits at a corner
    scene._set_blocks(np.array([[0.6, -0.6, 0.5], [0.6 * BW, 0.0, 0.5]]), np.zeros(2))
    goal = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.5]])
    positions = scene.block_positions()
    ob = Observation(states=np.zeros((2, 12), np.float32), positions=positions, classes=np.zeros(2, np.int64),
                     valid=np.ones(2, bool), goal=goal, has_goal=np.ones(2, bool))
    model = SimulatorModel(scene)
    agent = MPCAgent(model, ObjectPickPlace(), CEMConfig(samples=64, iterations=3), horizon=2)
    agent.reset(0)
    decision = agent.act(ob)
    assert decision.picked == 1
    assert np.linalg.norm(decision.action[2:]) > BW  # set aside, clear of block 0's place


# --- the command ----------------------------------------------------------------------------------------------

def run(args, capsys):
    code = main(["stacking", *map(str, args)])
    return code, capsys.readouterr()


QUICK = ["--blocks", 2, "--episodes", 2, "--samples", 16, "--iterations", 2]
QUICK_TEXT = [str(a) for a in QUICK]


def test_same_seed_same_results_and_a_resumed_run_equals_an_uninterrupted_one(tmp_path, capsys):
    model = untrained_checkpoint(tmp_path / "wm.ckpt", ("x", "y", "z", "colour", "mass"))
    args = ["--model", "random", "scripted", "nochange", model, *QUICK]
    assert run([*args, "--out", tmp_path / "a"], capsys)[0] == 0
    assert run([*args, "--out", tmp_path / "b", "--workers", 2], capsys)[0] == 0
    a = json.loads((tmp_path / "a" / "results.json").read_text())
    b = json.loads((tmp_path / "b" / "results.json").read_text())
    assert without_timing(a) == without_timing(b)
    assert {r["model"] for r in a["rows"]} == {"random", "scripted", "nochange", str(model)}
    row = a["rows"][-1]
    assert row["episodes"] == 2 and 0 <= row["ci_low"] <= row["success_rate"] <= row["ci_high"] <= 1
    assert (tmp_path / "a" / "success_vs_blocks.png").stat().st_size > 0
    # a kill after some episodes: remove the results and half of the episode files, then run again
    episodes = sorted((tmp_path / "a" / "episodes").rglob("*.json"))
    for path in episodes[::2]:
        path.unlink()
    (tmp_path / "a" / "results.json").unlink()
    code, out = run([*args, "--out", tmp_path / "a"], capsys)
    assert code == 0
    assert without_timing(json.loads((tmp_path / "a" / "results.json").read_text())) == without_timing(a)
    assert "| scripted | symbolic | 2 |" in out.out
    assert main(["table", str(tmp_path / "a"), str(tmp_path / "b" / "results.json")]) == 0
    assert capsys.readouterr().out.count("| scripted | symbolic | 2 |") == 2
    assert main(["table", str(tmp_path / "missing")]) == 2
    assert main(["table", "--by-blocks", "--name", "scripted=rules", str(tmp_path / "a")]) == 0
    assert "| rules | symbolic | " in capsys.readouterr().out


def test_a_recording_holds_the_views_of_every_step(tmp_path, capsys):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "plans.rrd"
    code, out = run(["--model", "nochange", "--blocks", 2, "--episodes", 1, "--samples", 8, "--iterations", 1,
                     "--out", tmp_path / "out", "--rerun", rrd], capsys)
    assert code == 0, out.err
    paths = set()
    for chunk in RrdReader(str(rrd)).stream():
        paths.add(str(chunk.entity_path))
    base = "/nochange/seed0/blocks2/episode0"
    for view in ("frame/image", "frame/masks", "goal", "top/blocks", "top/goal", "top/action", "top/elite_places",
                 "cem/best_cost", "cost/goal_distance", "top/predicted_landing"):
        assert f"{base}/{view}" in paths, sorted(paths)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("control_inputs")
    corrupt = root / "corrupt.ckpt"
    corrupt.write_bytes(b"PK\x03\x04 not a checkpoint")
    perception = root / "perception.ckpt"
    torch.save({"model_class": "perception.slot_attention.autoencoder.SlotAttentionAutoEncoder", "state_dict": {}}, perception)
    existing = root / "existing.rrd"
    existing.write_bytes(b"an earlier recording")
    return {"corrupt": corrupt, "perception": perception, "existing": existing, "results": root / "nowhere.json",
            "model": untrained_checkpoint(root / "wm.ckpt", ("x", "y", "z")),
            "no_xyz": untrained_checkpoint(root / "no_xyz.ckpt", ("colour", "mass")),
            "mlp": untrained_checkpoint(root / "mlp.ckpt", ("x", "y", "z"), 2)}


REFUSED = {
    "no blocks": (["--model", "random", "--blocks", "0"], "the stacking scene holds 1 to 8 blocks"),
    "too many blocks": (["--model", "random", "--blocks", "9"], "the stacking scene holds 1 to 8 blocks"),
    "unknown model": (["--model", "randum"], "unknown model 'randum'"),
    "missing checkpoint": (["--model", "{results}.ckpt"], "no world-model checkpoint at"),
    "corrupt checkpoint": (["--model", "{corrupt}"], "is the file complete?"),
    "perception checkpoint as model": (["--model", "{perception}"], "is a daft-perception checkpoint"),
    "model without x, y, z": (["--model", "{no_xyz}"], "lack x, y, z"),
    "no episodes": (["--model", "random", "--episodes", "0"], "--episodes must be >= 1"),
    "an MLP baseline with too few slots": (["--model", "{mlp}", "--blocks", "2", "3"], "takes at most 2 objects"),
    "pixel mode without perception": (["--model", "nochange", "--mode", "pixel"], "--mode pixel needs --perception"),
    "a world model as perception": (["--model", "nochange", "--mode", "pixel", "--perception", "{no_xyz}",
                                     "--readout-data", "{corrupt}"], "--perception:"),
    "an unknown option": (["--model", "random", "--samplez", "3"], "unrecognized arguments: --samplez"),
    "--out onto a model": (["--model", "{model}", "--out", "{model}"], "is a file; give the folder of the run"),
    "--rerun onto a model": (["--model", "{model}", "--rerun", "{model}"], "--rerun {model} is one of the command's inputs"),
    "--rerun onto an existing file": (["--model", "random", "--rerun", "{existing}"], "exists; choose another --rerun, or pass --overwrite"),
}


@pytest.mark.parametrize("case", REFUSED)
def test_bad_inputs_get_one_line_errors_and_write_nothing(case, inputs, tmp_path, capfd):
    args, match = REFUSED[case]
    args = [a.format(**inputs) for a in args]
    out = [] if "--out" in args else ["--out", str(tmp_path / "out")]
    assert_refused(main, ["stacking", *QUICK_TEXT, *args, *out], capfd, inputs=[*inputs.values(), tmp_path / "out"],
                   match=match.format(**inputs))


def test_a_run_folder_in_use_is_refused_naming_the_other_run(inputs, tmp_path, capfd):
    with OutputLock(tmp_path / "out"):
        assert_refused(main, ["stacking", "--model", "random", *QUICK_TEXT, "--out", str(tmp_path / "out")], capfd,
                       inputs=inputs.values(), match="is being written by another run (pid")
    assert_refused(main, ["table", str(inputs["results"])], capfd, match="not a daft-control results file")


def test_the_export_of_a_shipped_model_refuses_to_replace_files(inputs, tmp_path, capfd):
    source = inputs["model"]
    assert_refused(export_main, [str(source), str(source)], capfd, inputs=[source], match="one of the command's inputs")
    assert_refused(export_main, [str(inputs["corrupt"]), str(tmp_path / "x.ckpt")], capfd, inputs=inputs.values())
    assert export_main([str(source), str(tmp_path / "x.ckpt")]) == 0
    assert_refused(export_main, [str(source), str(tmp_path / "x.ckpt")], capfd, inputs=[source, tmp_path / "x.ckpt"],
                   match="exists; choose another target, or pass --overwrite")


def test_an_existing_out_with_other_settings_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(["--model", "random", "--blocks", 2, "--episodes", 1, "--out", out], capsys)[0] == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, printed = run(["--model", "random", "--blocks", 2, "--episodes", 1, "--split", "train", "--out", out], capsys)
    assert code == 2 and "other settings (split)" in printed.err and len(printed.err.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert run(["--model", "random", "--blocks", 2, "--episodes", 1, "--split", "train", "--out", out, "--overwrite"],
               capsys)[0] == 0
    assert json.loads((out / "results.json").read_text())["settings"]["split"] == "train"


def test_a_later_run_adds_to_the_episodes_already_there(tmp_path, capsys):
    out = tmp_path / "out"
    assert run(["--model", "scripted", "--blocks", 2, "--episodes", 1, "--out", out], capsys)[0] == 0
    first = (out / "episodes" / "scripted" / "seed0_blocks2_episode000.json").read_bytes()
    assert run(["--model", "scripted", "random", "--blocks", 2, "3", "--episodes", 2, "--out", out], capsys)[0] == 0
    assert (out / "episodes" / "scripted" / "seed0_blocks2_episode000.json").read_bytes() == first  # reused
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [(r["model"], r["blocks"], r["episodes"]) for r in rows] == [
        ("scripted", 2, 2), ("scripted", 3, 2), ("random", 2, 2), ("random", 3, 2)]


@pytest.mark.parametrize("shipped", [DEMO_MODEL, Path("control/checkpoints/stacking_gnn.ckpt")], ids=["daft", "gnn"])
def test_the_shipped_stacking_models_are_small_load_and_plan(shipped):
    assert shipped.stat().st_size < 5e6  # made by `make demo-models`
    planner = WorldModelPlanner.load(shipped)
    assert {"x", "y", "z"} <= set(planner.attribute_names)
    states = torch.zeros(3, len(planner.attribute_names))
    predicted = planner.predict(states, torch.zeros(3, dtype=torch.long), torch.ones(3, dtype=torch.bool),
                                torch.zeros(5, 2, 4))
    assert predicted.shape == (5, 2, 3, len(planner.attribute_names)) and torch.isfinite(predicted).all()


def test_pixel_mode_runs_end_to_end_on_a_tiny_perception_model(tmp_path, capsys):
    from data.datasets.generate import GenerationSettings, generate_dataset

    from helpers import tiny_fit

    frames = tmp_path / "stacking.h5"
    generate_dataset(GenerationSettings("daft/Stacking-v0", {"num_blocks": 2, "image_size": 16, "max_steps": 4}, 4, 4, 0),
                     frames)
    model = {"class_path": "perception.SlotAttentionAutoEncoder",
             "init_args": {"resolution": [16, 16], "num_slots": 3, "slot_dim": 16, "slot_mlp_dim": 32,
                           "feature_dim": 16, "encoder_channels": [16, 16], "encoder_kernel": 3,
                           "decoder_channels": [16], "decoder_kernel": 3, "warmup_steps": 5, "num_classes": 2,
                           "classifier_hidden": 16}}
    tiny_fit(tmp_path, model, "--data.train_path", str(frames), "--data.test_path", str(frames))
    perception = tmp_path / "ckpt" / "last.ckpt"
    world = untrained_checkpoint(tmp_path / "wm.ckpt", ("x", "y", "z", "colour"))
    out = tmp_path / "pixel"
    code, printed = run(["--model", "nochange", world, "--mode", "pixel", "--perception", perception,
                         "--readout-data", frames, "--blocks", 2, "--episodes", 1, "--samples", 8, "--iterations", 1,
                         "--out", out, "--rerun", tmp_path / "pixel.rrd"], capsys)
    assert code == 0, printed.err
    results = json.loads((out / "results.json").read_text())
    assert {r["mode"] for r in results["rows"]} == {"pixel"} and all(r["episodes"] == 1 for r in results["rows"])
    assert np.isfinite(results["readout"]["position_error"]) and results["readout"]["frames"] > 0
    assert 0.0 <= results["readout"]["identity_accuracy"] <= 1.0
    assert "slot read-out: position error" in printed.out
