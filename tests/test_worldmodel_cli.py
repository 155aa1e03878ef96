"""The ``daft-worldmodel`` chain: fit step 1, resume it, fit step 2.1 from it, load, test, show."""

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml
from rerun.chunk import RrdReader

from worldmodel import DAFTWorldModel, SyntheticWorld
from worldmodel.cli import main
from worldmodel.synthetic import write_hdf5

from helpers import assert_refused


def config(tmp_path, name, model, data, max_steps):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "seed_everything": 0,
        "trainer": {
            "max_steps": max_steps, "enable_progress_bar": False, "enable_model_summary": False,
            "limit_val_batches": 2, "val_check_interval": 2, "check_val_every_n_epoch": None,
            "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(tmp_path / "logs"), "name": name}},
            "callbacks": [{
                "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {"dirpath": str(tmp_path / name), "save_last": True},
            }],
        },
        "model": model,
        "data": {"window": 4, "batch_size": 8, **data},
    }))
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("wm_cli")
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    single, multi = root / "single.h5", root / "multi.h5"
    write_hdf5(single, world, world.generate(6, 10, 1, seed=0), 0)
    write_hdf5(multi, world, world.generate(6, 10, (2, 3), seed=1), 1)
    return single, multi


def test_the_training_recording_keeps_its_layout_under_rerun_off(tmp_path, files, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    step1 = config(tmp_path, "step1", {"class_path": "worldmodel.training.modules.ClassLearning", "init_args": {"mlp_hidden": 8, "gru_hidden": 8}},
                   {"train_path": str(files[0])}, max_steps=2)
    recording = tmp_path / "step1.rrd"
    assert main(["fit", "--config", step1, "--rerun.path", str(recording), "--rerun.every_n_steps", "1"]) == 0
    assert [entry.kind for entry in RrdReader(str(recording)).blueprints()] == ["blueprint"]


def test_fit_resume_bind_load_and_test(tmp_path, files):
    single, multi = files
    step1 = config(tmp_path, "step1", {"class_path": "worldmodel.training.modules.ClassLearning", "init_args": {"mlp_hidden": 8, "gru_hidden": 8}},
                   {"train_path": str(single)}, max_steps=4)
    recording = tmp_path / "step1.rrd"
    main(["fit", "--config", step1, "--rerun.path", str(recording), "--rerun.every_n_steps", "1"])
    last = tmp_path / "step1" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 4
    main(["fit", "--config", step1, "--trainer.max_steps", "8", "--ckpt_path", "last"])
    assert torch.load(last, weights_only=True)["global_step"] == 8  # resumed, not restarted
    logged = {}
    for chunk in RrdReader(str(recording)).stream():
        logged.setdefault(str(chunk.entity_path), set()).update(chunk.timeline_names)
    for path in ("/metrics/train/loss", "/metrics/train/sparsity", "/metrics/val/loss", "/metrics/graph/edges_class0"):
        assert "step" in logged.get(path, set()), sorted(logged)
    assert "step" in logged["/graphs/class0"]  # the class template graphs as they were at each validation

    step2 = config(tmp_path, "step2", {"class_path": "worldmodel.training.modules.ActionBindingLearning", "init_args": {"init_from": str(last)}},
                   {"train_path": str(multi), "test_path": str(multi)}, max_steps=4)
    main(["fit", "--config", step2])
    main(["test", "--config", step2, "--ckpt_path", str(tmp_path / "step2" / "last.ckpt")])

    first, second = DAFTWorldModel.load(last), DAFTWorldModel.load(tmp_path / "step2" / "last.ckpt")
    for a, b in zip(first.graphs().class_templates, second.graphs().class_templates):
        assert np.array_equal(a.vector(), b.vector())  # step 2.1 keeps the class templates
    assert bool(second.core.binding_enabled) and not bool(first.core.binding_enabled)
    states, rewards = second.rollout(torch.zeros(3, 3), torch.tensor([0, 1, 0]), torch.rand(5, 4, 4))
    assert states.shape == (5, 4, 3, 3) and torch.isfinite(rewards).all()


def test_step2_rejects_a_bad_start(tmp_path, files, capfd):
    single, multi = files
    bogus = tmp_path / "bogus.ckpt"
    torch.save({"state_dict": {}}, bogus)
    step2 = config(tmp_path, "bad", {"class_path": "worldmodel.training.modules.ActionBindingLearning", "init_args": {"init_from": str(bogus)}},
                   {"train_path": str(multi)}, max_steps=1)
    assert_refused(main, ["fit", "--config", step2], capfd, inputs=[bogus, multi],
                   match="not a world-model checkpoint (no 'daft_core' entry); make it first with the earlier step")
    with pytest.raises(ValueError, match="no world-model checkpoint at .*train one with"):
        DAFTWorldModel.load(tmp_path / "missing.ckpt")


def test_rerun_training_log_rejects_a_bad_interval():
    from worldmodel.views.rerun_training import RerunTraining

    with pytest.raises(ValueError, match="every_n_steps"):
        RerunTraining("x.rrd", every_n_steps=0)


def test_synthetic_writes_scenes_of_several_episodes_and_rejects_a_bad_count(tmp_path, capfd):
    out = tmp_path / "datasets" / "few.h5"  # a folder that does not exist yet
    main(["synthetic", "--out", str(out), "--objects", "2:3", "--episodes", "4", "--steps", "3", "--theta",
          "--interactions", "--episodes-per-scene", "2"])
    with h5py.File(out, "r") as f:
        theta = f["theta"][()][::4]  # (4, K) each episode's first frame
    assert np.array_equal(theta[0], theta[1]) and np.array_equal(theta[2], theta[3]) and not np.array_equal(theta[0], theta[2])
    assert_refused(main, ["synthetic", "--out", str(tmp_path / "bad.h5"), "--episodes", "5", "--episodes-per-scene", "2"],
                   capfd, inputs=[tmp_path / "bad.h5"], match="multiple of episodes_per_scene")


@pytest.mark.parametrize("path", sorted(p for p in Path(__file__).parents[1].glob("worldmodel/configs/*.yaml") if p.name != "base.yaml"),
                         ids=lambda p: p.stem)
def test_every_shipped_config_parses(path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(path), "--print_config"])
    assert exit_info.value.code in (0, None)
    printed, written = yaml.safe_load(capsys.readouterr().out), yaml.safe_load(path.read_text())
    assert printed["model"]["class_path"] == written["model"]["class_path"]
    assert {k: printed["model"]["init_args"][k] for k in written["model"].get("init_args", {})} == written["model"].get("init_args", {})
