"""``daft-perception``: fit, resume from ``last``, validate/test, encode and show (its refusals are in
test_refusals_perception.py)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import torch
import yaml
from rerun.chunk import RrdReader

from data.datasets.features import FEATURES_FORMAT as FORMAT
from perception import load_model
from perception.checkpoint import read_checkpoint, training_interpolation
from perception.cli import cli_main, main
from worldmodel.training import SymbolicTrajectoryData

from helpers import SLOT_ATTENTION_MODEL, tiny_fit, write_squares


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 6-step fit with Rerun views on (under ``RERUN=off``, which a file still honours); returns (config path,
    data path, work dir)."""
    root = tmp_path_factory.mktemp("cli")
    with pytest.MonkeyPatch.context() as env:
        env.setenv("RERUN", "off")
        return tiny_fit(root, SLOT_ATTENTION_MODEL, "--rerun.path", str(root / "train.rrd"))


def entities(path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts


def test_fit_keeps_last_and_resumes(run):
    config, _, root = run
    assert (root / "ckpt" / "last.ckpt").is_file()
    assert torch.load(root / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 6
    main(["fit", "--config", str(config), "--ckpt_path", "last", "--trainer.max_steps", "9"])
    resumed = torch.load(root / "ckpt" / "last.ckpt", weights_only=True)
    assert resumed["global_step"] == 9  # 3 more steps, not 9 from scratch


def test_last_checkpoint_follows_training_when_a_best_one_is_monitored(tmp_path):
    # "max" MSE: the first validation stays the best, so stock Lightning would leave last.ckpt at step 3
    tiny_fit(tmp_path, SLOT_ATTENTION_MODEL, "--checkpoint.monitor", "val/mse", "--checkpoint.mode", "max",
             "--checkpoint.filename", "best-{step}")
    assert torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 6
    assert (tmp_path / "ckpt" / "best-step=3.ckpt").is_file()


def test_fit_prints_a_line_per_validation(tmp_path, capsys):
    tiny_fit(tmp_path, SLOT_ATTENTION_MODEL, "--threads", "1")
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("step ")]
    assert [line.split(":")[0] for line in lines] == ["step 3", "step 6"]  # the sanity check prints none
    assert lines[0].startswith("step 3: val/fg_ari ") and "val/mse" in lines[0]


def test_validate_and_test_report_metrics(run, capsys):
    config, _, root = run
    main(["validate", "--config", str(config), "--ckpt_path", str(root / "ckpt" / "last.ckpt")])
    main(["test", "--config", str(config), "--ckpt_path", str(root / "ckpt" / "last.ckpt")])
    printed = capsys.readouterr().out
    for name in ("val/fg_ari", "val/mse", "val/class_acc", "val/tracking", "test/fg_ari", "test/tracking"):
        assert name in printed


def test_rerun_callback_logs_views_and_curves(run):
    _, _, root = run
    counts = entities(root / "train.rrd")
    for path in ("/val/image_0/image", "/val/image_0/recon", "/val/image_0/slots", "/val/image_0/objects",
                 "/val/image_0/labels", "/val/image_0/slot_2/recon", "/val/image_0/slot_2/region",
                 "/val/image_0/slot_2/attention", "/metrics/val/fg_ari", "/val/image_0"):
        assert path in counts, path
    assert counts["/val/image_0/recon"] == 2  # validations at steps 3 and 6 (the sanity check is not logged)
    assert [entry.kind for entry in RrdReader(str(root / "train.rrd")).blueprints()] == ["blueprint"]


def test_encode_writes_the_promised_file(run):
    _, data, root = run
    out = root / "features" / "features.h5"  # a folder that does not exist yet
    main(["encode", "--ckpt", str(root / "ckpt" / "last.ckpt"), "--data", data, "--out", str(out)])
    with h5py.File(out, "r") as f, h5py.File(data, "r") as src:
        n = src["images"].shape[0]
        assert f["slots"].shape == (n, 3, 16) and f["slots"].dtype == np.float32
        assert f["slot_masks"].shape == (n, 3, 16, 16) and f["slot_masks"].dtype == np.float16
        assert np.all(np.abs(f["slot_masks"][()].astype(np.float32).sum(1) - 1) <= 3e-3)
        assert f["slot_classes"].dtype == np.int64 and set(np.unique(f["slot_classes"])) <= {-1, 0, 1, 2}
        matched = f["matched_objects"][()]
        assert matched.shape == (n, 3) and matched.min() >= -1 and matched.max() <= 1
        for key in src:  # the frames and every ground truth, as they were
            np.testing.assert_array_equal(f[key][()], src[key][()])
        assert f.attrs["format"] == FORMAT and json.loads(f.attrs["class_names"]) == ["red", "green", "blue"]
        assert f.attrs["model_class"] == "perception.slot_attention.autoencoder.SlotAttentionAutoEncoder"
        assert f.attrs["schema_version"] == src.attrs["schema_version"]
        slot_classes = f["slot_classes"][()]
    pixels = SymbolicTrajectoryData(str(out), features_key="slots", attribute_dim=4, window=2)  # pixel mode reads it
    assert pixels.spec.attribute_names == ("f0", "f1", "f2", "f3")
    np.testing.assert_array_equal(pixels.arrays["valid"].numpy(), slot_classes >= 0)  # a slot is present where it has a class


def test_show_records_whole_episodes(run, monkeypatch, capsys):
    _, data, root = run
    out = root / "slots.rrd"
    monkeypatch.setenv("RERUN", "off")  # no viewer, but the file asked for
    assert main(["show", "--ckpt", str(root / "ckpt" / "last.ckpt"), "--data", data, "--episodes", "0:2", "--out",
                 str(out)]) == 0
    assert capsys.readouterr().out.endswith(f"wrote {out}\n")
    counts = entities(out)
    assert counts["/episode_0/image"] == 9 and counts["/episode_1/slots"] == 9  # every frame of both episodes
    assert "/episode_2/image" not in counts
    assert counts["/episode_0"] == 9 and counts["/episode_0/labels"] == 9  # the per-frame class labels
    assert [entry.kind for entry in RrdReader(str(out)).blueprints()] == ["blueprint"]
    assert sorted(p.name for p in root.iterdir() if p.name.startswith(".")) == []  # no temporary or lock file left


def test_encode_resizes_to_the_model_unless_told_not_to(run, tmp_path, capsys):
    _, _, root = run
    bigger = write_squares(tmp_path / "big.h5", episodes=3, size=20)
    ckpt = str(root / "ckpt" / "last.ckpt")
    main(["encode", "--ckpt", ckpt, "--data", bigger, "--out", str(tmp_path / "f.h5")])
    assert "20x20 frames to the model's 16x16 (area, as in training)" in capsys.readouterr().out
    assert h5py.File(tmp_path / "f.h5", "r")["slot_masks"].shape[-2:] == (16, 16)
    checkpoint = torch.load(ckpt, weights_only=True)
    assert checkpoint["datamodule_hyper_parameters"]["image_interpolation"] == "area"
    checkpoint["datamodule_hyper_parameters"]["image_interpolation"] = "nearest-exact"
    torch.save(checkpoint, tmp_path / "nearest.ckpt")
    assert training_interpolation(read_checkpoint(tmp_path / "nearest.ckpt")) == "nearest-exact"  # resized as in training
    assert load_model(ckpt).image_shape == (3, 16, 16)


def test_encode_replaces_an_output_only_when_told(run, tmp_path):
    _, data, root = run
    out = tmp_path / "features.h5"
    out.write_bytes(b"an earlier result")
    argv = ["encode", "--ckpt", str(root / "ckpt" / "last.ckpt"), "--data", data, "--out", str(out)]
    assert main(argv) == 2 and out.read_bytes() == b"an earlier result"
    assert main([*argv, "--overwrite"]) == 0
    assert h5py.File(out, "r")["slots"].shape[1:] == (3, 16)


def test_a_checkpoint_records_its_data_and_one_without_it_still_works(run, tmp_path):
    config, data, root = run
    checkpoint = torch.load(root / "ckpt" / "last.ckpt", weights_only=True)
    assert checkpoint["data_kind"] == {"env_id": "test/Squares-v0", "class_names": ["red", "green", "blue"],
                                       "attribute_names": ["x", "y"]}
    del checkpoint["data_kind"]  # as a checkpoint written before it was recorded
    torch.save(checkpoint, tmp_path / "older.ckpt")
    assert main(["test", "--config", str(config), "--ckpt_path", str(tmp_path / "older.ckpt")]) == 0
    assert main(["encode", "--ckpt", str(tmp_path / "older.ckpt"), "--data", data, "--out", str(tmp_path / "f.h5")]) == 0


def test_frames_follow_the_models_resolution(run, tmp_path):
    config, _, _ = run
    bigger = write_squares(tmp_path / "big.h5", episodes=3, size=20)
    cli = cli_main(["--config", str(config), "--data.train_path", bigger], run=False)
    assert cli.datamodule.resolution == (16, 16) == cli.model.image_shape[1:]


def test_help_lists_every_subcommand(capsys):
    assert main(["--help"]) == 0
    printed = capsys.readouterr().out
    for name in ("fit", "validate", "test", "encode", "show"):
        assert f"\n  {name} " in printed


def test_print_config(run, capsys):
    config, _, _ = run
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(config), "--print_config"])
    assert exit_info.value.code in (0, None)
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["model"]["init_args"]["num_slots"] == 3 and printed["checkpoint"]["save_last"] is True
