"""Synthetic ground truth, its trajectory files, and the world-model data module with its input checks."""

import json
import warnings

import h5py
import numpy as np
import pytest
import torch

from data import TrajectoryDataset
from data.datasets import DatasetError
from worldmodel import SyntheticWorld
from worldmodel.checkpoint import CORE_KEY
from worldmodel.synthetic import write_hdf5
from worldmodel.training import ActionBindingLearning, ClassLearning, SymbolicTrajectoryData
from worldmodel.training.datamodule import slot_space


def write_file(path, objects=(2, 3), episodes=6, steps=12, seed=0, world_seed=0):
    world = SyntheticWorld.sample(world_seed, num_classes=2, num_attributes=4)
    arrays = world.generate(episodes, steps, objects, seed, max_objects=3)
    write_hdf5(path, world, arrays, seed)
    return world, arrays


def copy_with(src, dst, drop=(), replace=None):
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        for key in f:
            if key not in drop:
                g.create_dataset(key, data=(replace or {}).get(key, f[key][()]))
        g.attrs.update(dict(f.attrs))


def test_theta_range_draws_unseen_magnitudes_and_keeps_the_default_draws():
    world = SyntheticWorld.sample(2, theta=True)
    default = world.generate(30, 3, (2, 3), seed=4)
    assert np.abs(default["theta"]).max() <= 1.0
    unseen = world.generate(30, 3, (2, 3), seed=4, theta_range=(1.0, 1.5))
    magnitude = np.abs(unseen["theta"][unseen["valid"]])
    assert magnitude.min() >= 1.0 and magnitude.max() <= 1.5
    assert (unseen["theta"][unseen["valid"]] < 0).any() and (unseen["theta"][unseen["valid"]] > 0).any()
    assert np.array_equal(default["objects"][0], unseen["objects"][0])  # same first scene, drawn before theta
    with pytest.raises(ValueError, match="theta_range"):
        world.generate(1, 3, 2, seed=0, theta_range=(1.5, 1.0))


def test_a_scene_of_several_episodes_keeps_its_objects_and_starts_anew():
    world = SyntheticWorld.sample(2, theta=True)
    arrays = world.generate(6, 4, (1, 3), seed=3, episodes_per_scene=3)
    starts = arrays["episode_ends"] - 5  # (6,) first row of each episode
    for key in ("valid", "classes", "theta"):
        first = arrays[key][starts]
        assert np.array_equal(first[0], first[1]) and np.array_equal(first[0], first[2]), key
        assert np.array_equal(first[3], first[5]), key
    assert not np.array_equal(arrays["theta"][starts[0]], arrays["theta"][starts[3]])  # a new scene
    assert not np.array_equal(arrays["objects"][starts[0]], arrays["objects"][starts[1]])  # new start states
    with pytest.raises(ValueError, match="multiple of episodes_per_scene"):
        world.generate(5, 4, 2, seed=0, episodes_per_scene=3)


def test_theta_context_gives_each_window_another_whole_episode_of_its_scene(tmp_path):
    world = SyntheticWorld.sample(2, num_classes=2, num_attributes=4, theta=True)
    path = tmp_path / "scenes.h5"
    arrays = world.generate(6, 5, (1, 3), seed=3, max_objects=3, episodes_per_scene=3)
    write_hdf5(path, world, arrays, 3)
    with h5py.File(path, "r") as f:
        assert json.loads(f.attrs["generator"])["episodes_per_scene"] == 3
    data = SymbolicTrajectoryData(str(path), window=2, batch_size=4, val_fraction=0.0, theta_context=True)
    dataset = data.train_dataloader().dataset
    episodes = torch.from_numpy(arrays["objects"]).reshape(6, 6, 3, 4)  # (E, T + 1, K, n)
    torch.manual_seed(0)
    for i, start in enumerate(dataset.starts.tolist()):
        own = start // 6
        drawn = set()
        for _ in range(8):
            item = dataset[i]
            assert item["context_objects"].shape == (6, 3, 4) and item["context_valid"].shape == (6, 3)
            matches = [e for e in range(6) if torch.equal(item["context_objects"], episodes[e])]
            assert len(matches) == 1 and matches[0] != own and matches[0] // 3 == own // 3
            drawn.add(matches[0])
        assert len(drawn) == 2  # both other episodes of the scene
    batch = next(iter(data.train_dataloader()))
    assert batch.context_objects.shape == (4, 6, 3, 4) and batch.context_valid.dtype == torch.bool


def test_theta_context_needs_whole_scenes(tmp_path):
    world = SyntheticWorld.sample(2, num_classes=2, num_attributes=4, theta=True)
    write_hdf5(tmp_path / "one.h5", world, world.generate(4, 5, 2, seed=0), 0)
    with pytest.raises(ValueError, match="at least 2 episodes.*episodes-per-scene"):
        SymbolicTrajectoryData(str(tmp_path / "one.h5"), window=2, val_fraction=0.0, theta_context=True)
    write_hdf5(tmp_path / "two.h5", world, world.generate(6, 5, 2, seed=0, episodes_per_scene=2), 0)
    with pytest.raises(ValueError, match="episode 4 has no other episode of its scene"):
        SymbolicTrajectoryData(str(tmp_path / "two.h5"), window=2, val_fraction=0.2, theta_context=True)
    val = SymbolicTrajectoryData(str(tmp_path / "two.h5"), window=2, val_fraction=0.34, theta_context=True)
    assert next(iter(val.val_dataloader())).context_objects is None  # evaluation infers theta from the window


def test_generator_is_deterministic_and_binds_the_nearest_object():
    world = SyntheticWorld.sample(1)
    a, b = world.generate(3, 10, (2, 4), seed=5), world.generate(3, 10, (2, 4), seed=5)
    assert all(np.array_equal(a[key], b[key]) for key in a)
    assert not np.array_equal(a["objects"], world.generate(3, 10, (2, 4), seed=6)["objects"])
    steps = a["action_targets"] >= 0
    distance = np.linalg.norm(a["objects"][..., :2] - a["actions"][:, None, :2], axis=-1)
    nearest = np.where(a["valid"], distance, np.inf).argmin(-1)
    assert steps.sum() == 3 * 10 and np.array_equal(nearest[steps], a["action_targets"][steps])
    assert np.array_equal(SyntheticWorld.sample(1).kinds, world.kinds)


def test_true_graphs_match_the_dynamics():
    world = SyntheticWorld.sample(2, num_attributes=5)
    rng = np.random.default_rng(0)
    states = rng.normal(size=(1, 5)).astype(np.float32)
    classes, valid, theta = np.array([0]), np.array([True]), np.zeros(1, np.float32)
    action = np.array([0, 0, 0.5, -0.5], np.float32)
    graph = world.graphs().class_templates[0]
    base, _, _, _ = world.step(states, classes, valid, theta, action, np.random.default_rng(1))
    for source in range(5):
        moved = states.copy()
        moved[0, source] += 1.0
        out, _, _, _ = world.step(moved, classes, valid, theta, action, np.random.default_rng(1))
        assert np.array_equal(np.abs(out - base)[0] > 1e-6, graph.state[:, source]), source


def test_synthetic_file_follows_the_schema(tmp_path):
    path = tmp_path / "syn.h5"
    write_file(path)
    ds = TrajectoryDataset(path, window=4)
    item = ds[0]
    assert item["image"].shape == (5, 3, 32, 32) and item["objects"].shape == (5, 3, 4)
    assert item["actions"].dtype == torch.float32 and ds.attribute_names == ("px", "py", "s2", "s3")


def test_data_module_windows_split_and_spec(tmp_path):
    path = tmp_path / "syn.h5"
    write_file(path, episodes=10)
    dm = SymbolicTrajectoryData(str(path), window=5, batch_size=4, attributes=["px", "s3"], val_fraction=0.2)
    batch = next(iter(dm.train_dataloader()))
    assert batch.objects.shape == (4, 6, 3, 2) and batch.valid.shape == (4, 6, 3)
    assert batch.actions.shape == (4, 5, 4) and batch.classes.shape == (4, 3)
    spec = dm.spec
    assert spec.attribute_names == ("px", "s3") and spec.action_kind == "continuous" and spec.action_size == 4
    assert len(dm.val_dataloader().dataset) == 2 * (12 + 1 - 5)  # last two episodes of 13 rows, 8 windows each
    assert dm.true_graphs is None  # a subset of attributes has no known graph
    full = SymbolicTrajectoryData(str(path), window=5)
    assert full.true_graphs is not None and full.spec.class_names == ("class0", "class1")


def test_bad_inputs_get_clear_errors(tmp_path):
    path = tmp_path / "syn.h5"
    write_file(path)
    with pytest.raises(ValueError, match="unknown attributes.*valid choices"):
        SymbolicTrajectoryData(str(path), attributes=["px", "colour"])
    no_actions = tmp_path / "no_actions.h5"
    copy_with(path, no_actions, drop=("actions",))
    with pytest.raises(DatasetError, match="actions"):
        SymbolicTrajectoryData(str(no_actions))
    with h5py.File(path, "r") as f:
        classes = f["classes"][()]
    bad_classes = tmp_path / "bad_classes.h5"
    copy_with(path, bad_classes, replace={"classes": np.where(classes >= 0, 7, -1)})
    with pytest.raises(ValueError, match="class id out of range"):
        SymbolicTrajectoryData(str(bad_classes))
    features = tmp_path / "features.h5"
    with h5py.File(path, "r") as f:
        n = f["objects"].shape[0]
    copy_with(path, features, replace={})
    with h5py.File(features, "a") as f:
        f.create_dataset("slots", data=np.zeros((n, 3, 10), np.float32))
    with pytest.raises(ValueError, match="not divisible into attributes of 4"):
        SymbolicTrajectoryData(str(features), features_key="slots", attribute_dim=4)
    dm = SymbolicTrajectoryData(str(features), features_key="slots", attribute_dim=5, window=3)
    assert dm.spec.attribute_names == ("f0", "f1") and dm.spec.state_size == 10
    with pytest.raises(ValueError, match="window"):
        SymbolicTrajectoryData(str(path), window=0)
    with pytest.raises(ValueError, match="no window of 40 steps"):
        SymbolicTrajectoryData(str(path), window=40)


def test_slot_space_follows_the_slots():
    # two rows, three slots, two objects; row 0: slot 2 holds object 0, slot 0 object 1, slot 1 is empty
    matched = torch.tensor([[1, -1, 0], [0, 1, -1]])
    slot_classes = torch.tensor([[2, -1, 1], [1, 2, -1]])
    contacts = torch.zeros(2, 2, 2, dtype=torch.bool)
    contacts[0, 0, 1] = contacts[0, 1, 0] = True  # objects 0 and 1 touch in row 0
    arrays = {"objects": torch.zeros(2, 3, 4), "valid": torch.ones(2, 2, dtype=torch.bool),
              "classes": torch.zeros(2, 2, dtype=torch.int64), "action_targets": torch.tensor([0, -1]), "contacts": contacts}
    out = slot_space(arrays, slot_classes, matched)
    assert out["valid"].tolist() == [[True, False, True], [True, True, False]]
    assert out["classes"].tolist() == [[2, 0, 1], [1, 2, 0]]
    assert out["action_targets"].tolist() == [2, -1]  # object 0 was moved in row 0: slot 2 holds it
    assert out["contacts"][0].nonzero().tolist() == [[0, 2], [2, 0]] and not out["contacts"][1].any()
    unmatched = slot_space({**arrays, "action_targets": torch.tensor([1, 1])}, slot_classes, torch.full((2, 3), -1))
    assert unmatched["action_targets"].tolist() == [-1, -1]  # the moved object has no slot
    in_empty = slot_space(arrays, slot_classes, torch.tensor([[1, 0, -1], [0, 1, -1]]))
    assert in_empty["action_targets"].tolist() == [-1, -1]  # object 0's slot (1) was classed empty in row 0


def test_step2_warns_about_attributes_that_step1_never_saw_vary(tmp_path):
    world = SyntheticWorld.sample(0, num_classes=1, num_attributes=3)
    single, multi = world.generate(4, 5, 1, seed=0), world.generate(4, 5, 2, seed=1)
    single["objects"][..., 2] = 0.5 + 0.02 * single["objects"][..., 2]  # s2 varies 50x less in step-1 data
    write_hdf5(tmp_path / "single.h5", world, single, 0)
    write_hdf5(tmp_path / "multi.h5", world, multi, 1)
    step1 = ClassLearning(SymbolicTrajectoryData(str(tmp_path / "single.h5"), window=1).data_spec, mlp_hidden=8, gru_hidden=8)
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, tmp_path / "step1.ckpt")
    spec2 = SymbolicTrajectoryData(str(tmp_path / "multi.h5"), window=1).data_spec
    with pytest.warns(UserWarning, match="attributes s2 vary"):
        ActionBindingLearning(spec2, str(tmp_path / "step1.ckpt"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        ActionBindingLearning(SymbolicTrajectoryData(str(tmp_path / "single.h5"), window=1).data_spec, str(tmp_path / "step1.ckpt"))
