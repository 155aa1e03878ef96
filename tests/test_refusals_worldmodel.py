"""Every ``daft-worldmodel`` command on bad input: a non-zero exit, one line on stderr naming the problem, no
traceback, and every file it was given byte-identical afterwards.

Each row is (command line, the files it must leave as they were, a part of the line). The data are tiny synthetic
worlds and the checkpoint a 4-step fit of a tiny step-1 model, made once for the module.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from test_worldmodel_cli import config

from data.output import OutputLock
from worldmodel import SyntheticWorld
from worldmodel.cli import main
from worldmodel.synthetic import write_hdf5
from worldmodel.training.modules import WorldModelModule
from worldmodel.training.pipeline import CONFIGS

from helpers import assert_refused, write_squares

TINY = {"mlp_hidden": 8, "gru_hidden": 8}
STEP1 = {"class_path": "worldmodel.training.modules.ClassLearning", "init_args": TINY}
MLP = {"class_path": "worldmodel.training.modules.BaselineLearning", "init_args": {"architecture": "mlp", "max_objects": 2}}


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """Data files, configs and a trained step-1 checkpoint (``step1/last.ckpt``), made once for every row."""
    root = tmp_path_factory.mktemp("wm_refusals")
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    write_hdf5(root / "single.h5", world, world.generate(6, 10, 1, seed=0), 0)
    write_hdf5(root / "multi.h5", world, world.generate(6, 10, (2, 3), seed=1), 1)
    other = SyntheticWorld.sample(1, num_classes=3, num_attributes=4)  # px, py, s2 and one more; three classes
    write_hdf5(root / "other.h5", other, other.generate(6, 10, 1, seed=2), 2)
    write_squares(root / "squares.h5", episodes=2, steps=4)  # a perception dataset: attributes x and y
    (root / "corrupt.ckpt").write_bytes(b"not a checkpoint")
    torch.save({"state_dict": {}, "hyper_parameters": {}}, root / "foreign.ckpt")
    (root / "notes.txt").write_text("a file that is not a folder")
    for name, model, data in (("step1", STEP1, "single.h5"), ("empty", STEP1, "single.h5"), ("mlp", MLP, "multi.h5"),
                              ("other", STEP1, "other.h5")):
        config(root, name, model, {"train_path": str(root / data), "test_path": str(root / data)}, max_steps=4)
    main(["fit", "--config", str(root / "step1.yaml")])
    main(["chain", "--single", str(root / "single.h5"), "--multi", str(root / "multi.h5"), "--test",
          str(root / "multi.h5"), "--out", str(root / "chain"), "--steps1", "2", "--steps2", "2", "--eval-window", "3"])
    return root


LAST = "step1/last.ckpt"
SHOW = ["show", "--ckpt", LAST, "--data", "multi.h5"]
CHAIN = ["chain", "--single", "single.h5", "--multi", "multi.h5", "--test", "multi.h5", "--steps1", "2", "--steps2", "2"]
ROWS = {
    # (arguments, inputs that must stay as they were, part of the one line); paths are relative to the module's root
    "synthetic --out existing": (["synthetic", "--out", "multi.h5"], ["multi.h5"], "exists; choose another --out, or pass --overwrite"),
    "synthetic --out a folder": (["synthetic", "--out", "step1"], ["step1"], "is a folder"),
    "synthetic --episodes 0": (["synthetic", "--out", "new.h5", "--episodes", "0"], ["new.h5"], "--episodes: must be at least 1, got 0"),
    "synthetic --episodes -3": (["synthetic", "--out", "new.h5", "--episodes=-3"], ["new.h5"], "must be at least 1, got -3"),
    "synthetic --steps 0": (["synthetic", "--out", "new.h5", "--steps", "0"], ["new.h5"], "--steps: must be at least 1"),
    "synthetic --objects abc": (["synthetic", "--out", "new.h5", "--objects", "abc"], ["new.h5"], "expected a number or a range"),
    "synthetic --objects 0": (["synthetic", "--out", "new.h5", "--objects", "0"], ["new.h5"], "a count of at least 1"),
    "synthetic --objects 3:2": (["synthetic", "--out", "new.h5", "--objects", "3:2"], ["new.h5"], "1 <= low <= high"),
    "synthetic --objects 2:": (["synthetic", "--out", "new.h5", "--objects", "2:"], ["new.h5"], "a range needs both ends"),
    "synthetic --max-objects below --objects": (["synthetic", "--out", "new.h5", "--objects", "2:3", "--max-objects", "2"],
                                                ["new.h5"], "below the largest object count 3"),
    "synthetic --attributes 2": (["synthetic", "--out", "new.h5", "--attributes", "2"], ["new.h5"], "must be at least 3"),
    "synthetic --classes abc": (["synthetic", "--out", "new.h5", "--classes", "abc"], ["new.h5"], "expected a whole number"),
    "show --out onto --data": ([*SHOW, "--out", "multi.h5"], ["multi.h5", LAST], "--out multi.h5 is one of the command's inputs"),
    "show --out onto --ckpt": ([*SHOW, "--out", LAST], ["multi.h5", LAST], "is one of the command's inputs"),
    "show --out onto --data with --overwrite": ([*SHOW, "--out", "multi.h5", "--overwrite"], ["multi.h5", LAST], "inputs"),
    "show --out existing": ([*SHOW, "--out", "single.h5"], ["multi.h5", LAST, "single.h5"], "exists; choose another --out"),
    "show missing --ckpt": (["show", "--ckpt", "none.ckpt", "--data", "multi.h5", "--out", "x.rrd"], ["multi.h5", "x.rrd"],
                            "no world-model checkpoint at none.ckpt (no such file); train one with"),
    "show corrupt --ckpt": (["show", "--ckpt", "corrupt.ckpt", "--data", "multi.h5", "--out", "x.rrd"],
                            ["corrupt.ckpt", "x.rrd"], "cannot read world-model checkpoint corrupt.ckpt"),
    "show missing --data": (["show", "--ckpt", LAST, "--data", "none.h5", "--out", "x.rrd"], [LAST, "x.rrd"], "no such dataset file"),
    "show --episodes abc": ([*SHOW, "--episodes", "abc", "--out", "x.rrd"], ["x.rrd"], "expected a number or a range"),
    "show --episodes past the end": ([*SHOW, "--episodes", "5:9", "--out", "x.rrd"], ["x.rrd"], "past the 6 in multi.h5"),
    "show --features-key on a symbolic model": ([*SHOW, "--features-key", "slots", "--out", "x.rrd"], ["x.rrd"],
                                                "trained on symbolic attributes; drop --features-key"),
    "show data of other classes": (["show", "--ckpt", LAST, "--data", "other.h5", "--out", "x.rrd"], ["other.h5", LAST, "x.rrd"],
                                   "other.h5 has attributes ['px', 'py', 's2'] and classes ['class0', 'class1', 'class2']"),
    "show data without the attributes": (["show", "--ckpt", LAST, "--data", "squares.h5", "--out", "x.rrd"],
                                         ["squares.h5", "x.rrd"], "lacks the attributes ['px', 'py', 's2']"),
    "fit missing data file": (["fit", "--config", "step1.yaml", "--data.train_path", "none.h5"], [LAST],
                              "none.h5: no such dataset file; make it first with `daft-worldmodel synthetic`"),
    "fit a shipped config before its data": (["fit", "--config", str(CONFIGS / "synthetic_step1.yaml")], [],
                                             "make it first: daft-worldmodel synthetic --out datasets/synthetic_single.h5"),
    "fit a shipped step-2.1 config before step 1": (["fit", "--config", str(CONFIGS / "synthetic_step21.yaml"),
                                                     "--data.train_path", "multi.h5"], ["multi.h5"],
                                                    "make it first: daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml"),
    "fit data file not HDF5": (["fit", "--config", "step1.yaml", "--data.train_path", "notes.txt"], [LAST, "notes.txt"],
                               "not a readable HDF5 file"),
    "fit --data.batch_size 0": (["fit", "--config", "step1.yaml", "--data.batch_size", "0"], [LAST], "batch_size >= 1"),
    "fit --data.val_fraction 1.0": (["fit", "--config", "step1.yaml", "--data.val_fraction", "1.0"], [LAST], "val_fraction < 1"),
    "fit --data.num_workers -1": (["fit", "--config", "step1.yaml", "--data.num_workers", "-1"], [LAST], "num_workers >= 0"),
    "fit --model.init_args.mlp_hidden 0": (["fit", "--config", "step1.yaml", "--model.init_args.mlp_hidden", "0"], [LAST],
                                           "mlp_hidden 0: must be positive"),
    "fit --model.init_args.tau 0": (["fit", "--config", "step1.yaml", "--model.init_args.tau", "0"], [LAST],
                                    "tau 0.0: must be positive"),
    "fit --trainer.max_steps -5": (["fit", "--config", "step1.yaml", "--trainer.max_steps", "-5"], [LAST],
                                   "`max_steps` must be a non-negative integer"),
    "fit --data.window longer than the episodes": (["fit", "--config", "step1.yaml", "--data.window", "50"], [LAST],
                                                   "no window of 50 steps"),
    "fit --data.attributes the file lacks": (["fit", "--config", "step1.yaml", "--data.attributes", "[speed]"], [LAST],
                                             "unknown attributes ['speed']"),
    "fit an unknown option": (["fit", "--config", "step1.yaml", "--model.init_args.widht", "3"], [LAST], "widht"),
    "fit --model.init_args.likelihood wrong": (["fit", "--config", "step1.yaml", "--model.init_args.likelihood", "l1"], [LAST],
                                               "likelihood must be one of"),
    "fit an earlier step that is missing": (["fit", "--config", "step1.yaml", "--model", "ActionBindingLearning",
                                             "--model.init_args.init_from", "none.ckpt"], [LAST],
                                            "make it first with the earlier step's `daft-worldmodel fit`"),
    "fit the MLP on more objects than its slots": (["fit", "--config", "mlp.yaml"], ["multi.h5"],
                                                   "3 object columns, the model 2 slots; raise model.init_args.max_objects"),
    "fit --rerun.path onto the data": (["fit", "--config", "step1.yaml", "--rerun.path", "single.h5"], ["single.h5", LAST],
                                       "--rerun.path single.h5 is one of the command's inputs"),
    # a fresh fit would add last-v1.ckpt beside last.ckpt: the whole checkpoint folder stays as it was
    "fit a diverging learning rate": (["fit", "--config", "step1.yaml", "--model.init_args.lr", "1e6"], ["step1", "single.h5"],
                                      "training diverged at step 1"),
    "fit resume with a changed lr": (["fit", "--config", "step1.yaml", "--ckpt_path", "last", "--model.init_args.lr", "1e6"],
                                     ["step1"], "was trained with other model settings (lr: checkpoint 0.002, given 1000000.0)"),
    "fit resume on other training windows": (["fit", "--config", "step1.yaml", "--ckpt_path", "last", "--data.val_fraction",
                                              "0.5"], ["step1"], "was trained on other windows than these of"),
    "fit resume on data of another kind": (["fit", "--config", "other.yaml", "--ckpt_path", LAST], [LAST, "other.h5"],
                                           "was trained on other data than"),
    "validate --ckpt_path missing": (["validate", "--config", "step1.yaml", "--ckpt_path", "none.ckpt"], [],
                                     "--ckpt_path none.ckpt: no such checkpoint file"),
    "test --ckpt_path corrupt": (["test", "--config", "step1.yaml", "--ckpt_path", "corrupt.ckpt"], ["corrupt.ckpt"],
                                 "not a readable checkpoint"),
    "validate --ckpt_path last with none": (["validate", "--config", "empty.yaml", "--ckpt_path", "last"], [],
                                            "--ckpt_path last: no last checkpoint in"),
    "test --ckpt_path not a world model": (["test", "--config", "step1.yaml", "--ckpt_path", "foreign.ckpt"], ["foreign.ckpt"],
                                           "is not a checkpoint of `daft-worldmodel fit`"),
    "test --ckpt_path of another model class": (["test", "--config", "mlp.yaml", "--ckpt_path", LAST], [LAST],
                                                "holds a ClassLearning, the config builds a BaselineLearning"),
    "test on data of another kind": (["test", "--config", "other.yaml", "--ckpt_path", LAST], [LAST, "other.h5"],
                                     "attribute_names ('px', 'py', 's2', 's3') in the data, ('px', 'py', 's2') in the model"),
    "validate an unknown option": (["validate", "--config", "step1.yaml", "--no-such-option"], [], "no-such-option"),
    "predict (no such subcommand)": (["predict", "--config", "step1.yaml", "--ckpt_path", LAST], [LAST], "unknown subcommand 'predict'"),
    "--threads 0": (["--threads", "0", "fit"], [], "--threads: must be at least 1"),
    "an unknown subcommand": (["train"], [], "unknown subcommand 'train'"),
    "chain --out onto --single": ([*CHAIN, "--out", "single.h5"], ["single.h5", "multi.h5"], "is one of the command's inputs"),
    "chain --out a file": ([*CHAIN, "--out", "notes.txt"], ["notes.txt"], "is a file; the chain writes a folder"),
    "chain missing --single": (["chain", "--single", "none.h5", "--multi", "multi.h5", "--test", "multi.h5", "--out", "c2"],
                               ["multi.h5", "c2"], "no such dataset file; make the files with `daft-worldmodel synthetic`"),
    "chain --out of an earlier chain without --resume": ([*CHAIN, "--out", "chain"], ["chain"],
                                                         "holds the checkpoints of an earlier chain"),
    "chain --resume with a held-out file of another kind": ([*CHAIN, "--out", "chain", "--resume", "--test", "other.h5"],
                                                            ["chain", "other.h5"], "the held-out file other.h5 does not fit"),
    "chain --steps1 0": ([*CHAIN, "--out", "c2", "--steps1", "0"], ["c2"], "must be at least 1"),
}


@pytest.mark.parametrize("argv, inputs, match", ROWS.values(), ids=ROWS.keys())
def test_refused(argv, inputs, match, root, capfd, monkeypatch):
    monkeypatch.chdir(root)
    assert_refused(main, argv, capfd, inputs=inputs, match=match)


def test_a_second_chain_on_one_folder_is_refused(root, capfd, monkeypatch):
    monkeypatch.chdir(root)
    with OutputLock(root / "chain"):
        assert_refused(main, [*CHAIN, "--out", "chain", "--resume"], capfd, inputs=["chain"],
                       match="chain is being written by another run")


def interrupt(self, batch, batch_idx):
    raise KeyboardInterrupt


@pytest.mark.parametrize("argv, match", [
    (["fit", "--config", "step1.yaml"], "interrupted; rerun the same command with --ckpt_path last to resume"),
    ([*CHAIN, "--out", "c3"], "the finished steps are in c3: rerun the same command with --resume"),
], ids=["fit", "chain"])
def test_ctrl_c_is_one_line_on_how_to_go_on(argv, match, root, capfd, monkeypatch):
    monkeypatch.chdir(root)
    monkeypatch.setattr(WorldModelModule, "training_step", interrupt)
    assert_refused(main, argv, capfd, inputs=[LAST], match=match, code=130)
