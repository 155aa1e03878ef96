"""Trajectory datasets: round trip, determinism across workers, resume after a kill, refusal to overwrite, bad files."""

from __future__ import annotations

import gymnasium as gym
import h5py
import numpy as np
import pytest
import torch

import data.datasets.generate as generate_module
from data.datasets import DatasetError, TrajectoryDataset, generate_dataset, read_attrs
from data.datasets.episode import collect_episode, episode_seeds
from data.errors import UserError

from helpers import TOY, toy_settings


def read_all(path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in f}


@pytest.fixture(scope="module")
def toy_file(tmp_path_factory):
    return generate_dataset(toy_settings(), tmp_path_factory.mktemp("toy") / "toy.h5", progress=False)


def test_file_matches_direct_rollouts(toy_file):
    arrays = read_all(toy_file)
    settings = toy_settings()
    starts = np.concatenate([[0], arrays["episode_ends"][:-1]])
    for e in range(settings.episodes):
        scene_seed, policy_rng, _ = episode_seeds(settings.seed, e)
        env = gym.make(TOY, **settings.options_of(e))
        rows = collect_episode(env, scene_seed, policy_rng, settings.steps, max_objects=3)
        for key, value in rows.items():
            np.testing.assert_array_equal(arrays[key][starts[e] : arrays["episode_ends"][e]], value, err_msg=key)
    assert {2, 3} == {int(v) for v in arrays["valid"].sum(1)}  # both option choices were drawn
    assert arrays["images"].dtype == np.uint8 and arrays["masks"].dtype == np.uint8


def test_attributes_record_the_settings(toy_file):
    attrs = read_attrs(toy_file)
    assert attrs["schema_version"] == 1 and attrs["env_id"] == TOY and attrs["seed"] == 3
    assert '"num_objects": 3' in attrs["env_options"]  # the largest variant


def test_frames_and_windows(toy_file):
    frames = TrajectoryDataset(toy_file)
    item = frames[0]
    assert item["image"].shape == (3, 16, 16) and item["image"].dtype == torch.float32
    assert 0 <= item["image"].min() and item["image"].max() <= 1
    assert item["masks"].shape == (16, 16) and item["masks"].dtype == torch.int64
    assert item["objects"].shape == (3, 2) and item["valid"].dtype == torch.bool
    assert "actions" not in item and len(frames) == frames.episode_ends[-1]

    windows = TrajectoryDataset(toy_file, window=4, keys=("objects", "actions", "contacts"))
    w = windows[0]
    assert set(w) == {"objects", "actions", "contacts"}
    assert w["objects"].shape == (5, 3, 2) and w["actions"].shape == (4,) and w["contacts"].shape == (4, 3, 3)
    # every window stays inside one episode: no window crosses an episode end
    ends = set(windows.episode_ends.tolist())
    for start in windows.index:
        assert not any(start < end <= start + 4 for end in ends)
    assert windows.attribute_names == ("x", "y") and windows.class_names == ("square",)


def test_episode_selection_and_bad_arguments(toy_file):
    one = TrajectoryDataset(toy_file, episodes=[1])
    assert len(one) == one.episode_ends[1] - one.episode_ends[0]
    with pytest.raises(ValueError, match="episode indices"):
        TrajectoryDataset(toy_file, episodes=[99])
    with pytest.raises(DatasetError, match="no datasets"):
        TrajectoryDataset(toy_file, keys=("depth",))


def test_workers_give_the_same_file(toy_file, tmp_path):
    parallel = generate_dataset(toy_settings(), tmp_path / "parallel.h5", workers=2, progress=False)
    a, b = read_all(toy_file), read_all(parallel)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_resume_after_kill_equals_uninterrupted(toy_file, tmp_path, monkeypatch):
    out = tmp_path / "resumed.h5"
    real = generate_module._write_episode
    calls = {"n": 0}

    def dies_after_three(job):
        if calls["n"] == 3:
            raise KeyboardInterrupt  # the kill
        calls["n"] += 1
        return real(job)

    monkeypatch.setattr(generate_module, "_write_episode", dies_after_three)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(toy_settings(), out, progress=False)
    parts = tmp_path / "resumed.h5.parts"
    assert len(list(parts.glob("episode_*.npz"))) == 3 and not out.exists()
    # a kill mid-write leaves a temporary file and, at worst, a damaged part: both are redone
    (parts / "episode_0000004.tmp123.npz").write_bytes(b"half an episode")
    (parts / "episode_0000001.npz").write_bytes(b"PK\x03\x04 damaged")
    monkeypatch.setattr(generate_module, "_write_episode", real)
    generate_dataset(toy_settings(), out, progress=False)
    assert not parts.exists()
    a, b = read_all(toy_file), read_all(out)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_never_overwrites_silently(toy_file, tmp_path, capsys):
    out = tmp_path / "kept.h5"
    generate_dataset(toy_settings(), out, progress=False)
    before = out.read_bytes()
    generate_dataset(toy_settings(), out, progress=False)  # same settings: nothing to do
    assert "already complete" in capsys.readouterr().out
    with pytest.raises(DatasetError, match="other settings.*--overwrite"):
        generate_dataset(toy_settings(seed=4), out, progress=False)
    assert out.read_bytes() == before
    generate_dataset(toy_settings(seed=4), out, overwrite=True, progress=False)
    assert read_attrs(out)["seed"] == 4


def test_interrupted_run_with_other_settings_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "x.h5"
    monkeypatch.setattr(generate_module, "_write_episode", lambda job: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(toy_settings(), out, progress=False)
    with pytest.raises(DatasetError, match="interrupted run with other settings"):
        generate_dataset(toy_settings(steps=5), out, progress=False)


def test_bad_files_get_clear_errors(toy_file, tmp_path):
    with pytest.raises(DatasetError, match="no such dataset"):
        TrajectoryDataset(tmp_path / "missing.h5")
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(toy_file.read_bytes()[: toy_file.stat().st_size // 2])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        TrajectoryDataset(truncated)
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(DatasetError, match="not a readable HDF5"):
        TrajectoryDataset(garbage)
    other = tmp_path / "other_schema.h5"
    other.write_bytes(toy_file.read_bytes())
    with h5py.File(other, "r+") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(DatasetError, match="schema version 99"):
        TrajectoryDataset(other)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DatasetError, match="not a daft-rl trajectory file"):
        TrajectoryDataset(foreign)


def test_bad_settings():
    with pytest.raises(UserError, match="--episodes and --steps must be at least 1"):
        toy_settings(episodes=0)


def test_a_file_without_masks_still_reads(toy_file, tmp_path):
    bare = tmp_path / "no_masks.h5"
    bare.write_bytes(toy_file.read_bytes())
    with h5py.File(bare, "r+") as f:
        del f["masks"]
    item = TrajectoryDataset(bare)[0]
    assert "masks" not in item and item["image"].shape == (3, 16, 16)


def test_holdout_keeps_the_last_episodes_for_validation():
    from data.datasets import holdout_episodes

    train, val = holdout_episodes(10, 0.2)
    assert train.tolist() == list(range(8)) and val.tolist() == [8, 9]
    assert holdout_episodes(10, 0.01)[1].tolist() == [9]  # a positive fraction holds out at least one episode
    assert holdout_episodes(3, 0.0)[1].size == 0
    with pytest.raises(ValueError, match="too few"):
        holdout_episodes(1, 0.5)
    with pytest.raises(ValueError, match="val_fraction"):
        holdout_episodes(5, 1.0)
