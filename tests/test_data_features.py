"""Perception feature files: round trip, refusal of other versions and kinds, mask precision, symbolic datasets."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from rerun.chunk import RrdReader

from data.datasets import DatasetError, TrajectoryDataset, generate_dataset, write_dataset
from data.datasets.features import (
    FEATURE_KEYS,
    FEATURES_VERSION,
    SLOT_MASKS,
    FeatureLayout,
    FeatureWriter,
    argmax_safe,
    open_features,
    read_layout,
    slot_ids,
)
from data.datasets.rerun_view import log_dataset
from data.datasets.schema import SCHEMA_VERSION
from perception.metrics import fg_ari

from helpers import toy_settings

K, D = 4, 8


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return generate_dataset(toy_settings(episodes=3), tmp_path_factory.mktemp("features") / "toy.h5", progress=False)


def near_uniform_masks(rows: int, seed: int = 0) -> np.ndarray:
    """(rows, K, 16, 16) masks as an untrained model makes them: every slot close to 1 / K everywhere."""
    logits = torch.randn(rows, K, 16, 16, generator=torch.Generator().manual_seed(seed)) * 0.02
    return torch.softmax(logits, 1).numpy()


def encode(source, out, encoding="sequence", masks=None) -> tuple[FeatureLayout, dict[str, np.ndarray]]:
    rows = int(TrajectoryDataset(source).episode_ends[-1])
    rng = np.random.default_rng(1)
    written = {"slots": rng.normal(size=(rows, K, D)).astype(np.float32),
               "masks": near_uniform_masks(rows) if masks is None else masks,
               "classes": rng.integers(-1, 1, size=(rows, K)), "matched": rng.integers(-1, 3, size=(rows, K))}
    layout = FeatureLayout(K, D, 2, (16, 16), encoding, "tests.Encoder", "model.ckpt", str(source), True)
    with FeatureWriter(out, source, layout) as writer:
        for start in range(0, rows, 5):  # in runs of rows, as an encoder writes episodes
            writer.write(start, *(v[start : start + 5] for v in written.values()))
    return layout, written


def test_round_trip_keeps_the_source_and_the_layout(source, tmp_path):
    out = tmp_path / "sub" / "features.h5"
    layout, written = encode(source, out)
    assert read_layout(out) == layout and layout.num_attributes == 4
    f, found = open_features(out, encoding="sequence")
    with f, h5py.File(source, "r") as src:
        assert set(f) == set(src) | set(FEATURE_KEYS)
        for key in src:
            np.testing.assert_array_equal(f[key][()], src[key][()], err_msg=key)
        np.testing.assert_array_equal(f["slots"][()], written["slots"])
        np.testing.assert_array_equal(f["slot_classes"][()], written["classes"])
        np.testing.assert_array_equal(f["matched_objects"][()], written["matched"])
        np.testing.assert_allclose(f[SLOT_MASKS][()].astype(np.float32), written["masks"], atol=1e-3)
        assert f.attrs["schema_version"] == SCHEMA_VERSION and f.attrs["format_version"] == FEATURES_VERSION
    assert len(TrajectoryDataset(out, keys=("slots",))) == len(TrajectoryDataset(source))  # still a trajectory file


def test_a_failed_write_leaves_nothing(source, tmp_path):
    out = tmp_path / "features.h5"
    with pytest.raises(RuntimeError):
        with FeatureWriter(out, source, FeatureLayout(K, D, 2, (16, 16), "frame", "m")):
            raise RuntimeError("encoder failed")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_masks_score_as_the_model_s(source, tmp_path):
    masks = near_uniform_masks(int(TrajectoryDataset(source).episode_ends[-1]), seed=2)
    encode(source, tmp_path / "f.h5", masks=masks)
    with h5py.File(tmp_path / "f.h5", "r") as f:
        stored, truth = f[SLOT_MASKS][()], torch.from_numpy(f["masks"][()].astype(np.int64))
    model_ids = torch.from_numpy(masks.argmax(1))
    np.testing.assert_array_equal(slot_ids(stored), model_ids.numpy())
    assert torch.equal(fg_ari(truth, torch.from_numpy(slot_ids(stored))), fg_ari(truth, model_ids))
    # the 8-bit masks of format version 2 scored another segmentation on these masks
    as_bytes = torch.from_numpy(slot_ids(np.round(masks * 255).astype(np.uint8)))
    assert not torch.equal(fg_ari(truth, as_bytes), fg_ari(truth, model_ids))


def test_argmax_safe_on_exact_ties_and_near_ties():
    masks = np.array([[0.5, 0.5, 0.4], [0.5 + 1e-6, 0.5, 0.2], [0.0, 0.0, 0.4]], np.float32)[:, :, None]  # (K=3, 3 pixels, 1)
    stored = argmax_safe(masks)
    assert stored.dtype == np.float16 and slot_ids(stored).ravel().tolist() == masks.argmax(0).ravel().tolist()
    assert np.abs(stored.astype(np.float32) - masks).max() < 1e-3


def test_other_versions_and_kinds_are_one_line_errors(source, tmp_path):
    out = tmp_path / "f.h5"
    encode(source, out)
    old = tmp_path / "old.h5"
    old.write_bytes(out.read_bytes())
    with h5py.File(old, "r+") as f:
        f.attrs["format_version"] = 2
    with pytest.raises(DatasetError, match=r"feature format version 2, this daft-rl reads version 3; encode it again") as error:
        read_layout(old)
    assert "\n" not in str(error.value)
    other = tmp_path / "other.h5"
    other.write_bytes(out.read_bytes())
    with h5py.File(other, "r+") as f:
        f.attrs["format"] = "daft-graphs"
    with pytest.raises(DatasetError, match="a 'daft-graphs' file, not a 'daft-perception-features' one"):
        read_layout(other)
    with pytest.raises(DatasetError, match="trajectory file without features"):
        read_layout(source)
    with pytest.raises(DatasetError, match="encoded each episode as a sequence.*this needs each frame alone"):
        open_features(out, encoding="frame")
    with h5py.File(other, "r+") as f:
        f.attrs["format"] = "daft-perception-features"
        del f[SLOT_MASKS]
        f[SLOT_MASKS] = np.zeros((len(f["rewards"]), K, 16, 16), np.uint8)
    with pytest.raises(DatasetError, match=r"slot_masks should be .* float16, found .*uint8"):
        read_layout(other)


def test_layout_checks_its_attribute_split():
    with pytest.raises(DatasetError, match="do not split into attributes of 3; pick an attribute_dim that divides 8"):
        FeatureLayout(K, 8, 3, (16, 16), "frame", "m")
    with pytest.raises(DatasetError, match="encoding 'tracked'"):
        FeatureLayout(K, 8, 2, (16, 16), "tracked", "m")


def test_a_symbolic_dataset_needs_no_images(tmp_path):
    rows = 6
    episode = {"objects": np.zeros((rows, 2, 3), np.float32), "valid": np.ones((rows, 2), bool),
               "classes": np.zeros((rows, 2), np.int64), "actions": np.zeros(rows, np.int64),
               "rewards": np.zeros(rows, np.float32), "terminated": np.zeros(rows, bool), "truncated": np.zeros(rows, bool),
               "contacts": np.zeros((rows, 2, 2), bool), "action_targets": np.full(rows, -1, np.int64)}
    attrs = {"schema_version": SCHEMA_VERSION, "env_id": "converted", "env_options": "{}", "seed": 0,
             "attribute_names": '["x", "y", "mass"]', "class_names": '["ball"]'}
    path = tmp_path / "symbolic.h5"
    write_dataset(path, [episode, episode], attrs)
    frames = TrajectoryDataset(path)
    assert frames.image_shape is None and "image" not in frames[0] and frames[0]["objects"].shape == (2, 3)
    windows = TrajectoryDataset(path, window=3)
    assert windows[0]["objects"].shape == (4, 2, 3) and windows[0]["actions"].shape == (3,)
    with pytest.raises(DatasetError, match=r"no datasets \['images'\]"):
        TrajectoryDataset(path, keys=("images",))
    recording = tmp_path / "symbolic.rrd"
    log_dataset(path, slice(0, 1), recording)  # nodes placed from x, y alone
    entities = {str(chunk.entity_path) for chunk in RrdReader(str(recording)).stream()}
    assert "/episode_0/scene/objects" in entities and "/episode_0/scene/frame" not in entities
    assert not any(e.startswith("/episode_0/attributes") for e in entities)  # every attribute is constant here


def test_the_world_model_reads_the_recorded_attribute_split(source, tmp_path):
    from worldmodel.training import SymbolicTrajectoryData

    out = tmp_path / "f.h5"
    encode(source, out)
    pixels = SymbolicTrajectoryData(str(out), features_key="slots", window=2)
    assert pixels.spec.attribute_dim == 2 and pixels.spec.attribute_names == ("f0", "f1", "f2", "f3")
    assert SymbolicTrajectoryData(str(out), features_key="slots", attribute_dim=4, window=2).spec.attribute_dim == 4
