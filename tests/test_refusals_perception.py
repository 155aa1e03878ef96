"""Every refusal of ``daft-perception``: one line on stderr, exit code 2, no traceback, and every file it was given
(data, checkpoints, config, existing outputs) byte-identical afterwards.

One row per command and bad input; ``{name}`` in a row's arguments is a file of the ``files`` fixture.
"""

from __future__ import annotations

import json
import shlex
import signal

import h5py
import pytest
import torch

from perception import SlotAttentionAutoEncoder
from perception.cli import main

from helpers import SLOT_ATTENTION_MODEL, assert_refused, tiny_fit, write_squares

TOOL = "--ckpt {ckpt} --data {data}"
ROWS = [
    # outputs of encode and show: never an input, never an existing file without --overwrite
    ("show-out-onto-data", f"show {TOOL} --out {{data}}", "--out {data} is one of the command's inputs"),
    ("show-out-onto-ckpt", f"show {TOOL} --out {{ckpt}}", "is one of the command's inputs"),
    ("encode-out-onto-data", f"encode {TOOL} --out {{data}}", "is one of the command's inputs"),
    ("encode-out-onto-ckpt", f"encode {TOOL} --out {{ckpt}}", "is one of the command's inputs"),
    ("encode-out-existing", f"encode {TOOL} --out {{existing}}", "exists; choose another --out, or pass --overwrite"),
    ("show-out-existing", f"show {TOOL} --out {{existing_rrd}}", "exists; choose another --out, or pass --overwrite"),
    ("encode-out-folder", f"encode {TOOL} --out {{root}}", "is a folder"),
    # inputs of encode and show
    ("encode-other-kind", "encode --ckpt {ckpt} --data {other} --out {new}", "does not hold the data of --ckpt"),
    ("show-other-kind", "show --ckpt {ckpt} --data {other} --out {new_rrd}", "scene test/Other-v0, not test/Squares-v0"),
    ("encode-missing-data", "encode --ckpt {ckpt} --data {missing} --out {new}", "make it with `daft-data generate`"),
    ("encode-missing-ckpt", "encode --ckpt {missing_ckpt} --data {data} --out {new}", "no such checkpoint"),
    ("show-corrupt-ckpt", "show --ckpt {corrupt} --data {data} --out {new_rrd}", "not a readable checkpoint"),
    ("encode-data-as-ckpt", "encode --ckpt {data} --data {data} --out {new}", "--ckpt"),
    ("encode-ckpt-as-data", "encode --ckpt {ckpt} --data {ckpt} --out {new}", "not a readable HDF5 file"),
    ("encode-worldmodel-ckpt", "encode --ckpt {foreign} --data {data} --out {new}", "not from the perception package"),
    ("encode-no-resize", "encode --ckpt {ckpt} --data {big} --out {new} --no-resize", "holds 20x20; drop --no-resize"),
    ("show-episodes-past-end", f"show {TOOL} --out {{new_rrd}} --episodes 5:8", "ask for episodes past the 6"),
    ("show-episodes-unreadable", f"show {TOOL} --out {{new_rrd}} --episodes x", "expected a number or a range"),
    ("encode-unknown-device", f"encode {TOOL} --out {{new}} --device cudaa", "unknown device 'cudaa'"),
    ("encode-threads-0", f"encode {TOOL} --out {{new}} --threads 0", "--threads must be at least 1"),
    ("encode-no-out", f"encode {TOOL}", "the following arguments are required: --out"),
    # fit, validate, test: data files and settings
    ("fit-missing-data", "fit --config {config} --data.train_path {missing}", "make it with `daft-data generate`"),
    ("test-missing-data", "test --config {config} --data.test_path {missing}", "data.test_path: no such trajectory"),
    ("fit-not-hdf5", "fit --config {config} --data.train_path {notes}", "not a readable HDF5 file"),
    ("fit-one-episode", "fit --config {config} --data.train_path {one}", "too few to hold out 1 for validation"),
    ("validate-one-episode", "validate --config {config} --data.train_path {one}", "pass data.val_path"),
    ("fit-num-slots-0", "fit --config {config} --model.init_args.num_slots 0", "num_slots (0)"),
    ("fit-batch-size-0", "fit --config {config} --data.batch_size 0", "batch_size >= 1"),
    ("fit-val-fraction-1", "fit --config {config} --data.val_fraction 1.0", "val_fraction must lie in (0, 1), got 1.0"),
    ("fit-threads-0", "fit --config {config} --threads 0", "--threads must be at least 1"),
    ("fit-class-mismatch", "fit --config {config} --model.init_args.num_classes 5", "set model.init_args.num_classes to 3"),
    ("fit-channel-mismatch", "fit --config {config} --model.init_args.in_channels 1", "set model.init_args.in_channels to 3"),
    ("fit-linked-resolution", "fit --config {config} --data.resolution [20,20]", "data.resolution"),
    ("fit-unknown-model-option", "fit --config {config} --model.init_args.num_slotz 4", "num_slotz"),
    ("fit-unknown-option", "fit --config {config} --foo 4", "unrecognized arguments: --foo"),
    ("unknown-subcommand", "predict --config {config}", "unknown subcommand 'predict'"),
    ("test-no-test-file", "test --config {config} --ckpt_path {ckpt} --data.test_path null", "needs data.test_path"),
    ("fit-other-kind-val", "fit --config {config} --data.val_path {other}", "data.val_path"),
    # checkpoints
    ("fit-missing-ckpt", "fit --config {config} --ckpt_path {missing_ckpt}", "no such checkpoint; pass a checkpoint"),
    ("validate-corrupt-ckpt", "validate --config {config} --ckpt_path {corrupt}", "not a readable checkpoint"),
    ("test-data-as-ckpt", "test --config {config} --ckpt_path {data}", "not a readable checkpoint"),
    ("fit-other-model-ckpt", "fit --config {config} --ckpt_path {air}", "holds a AIR but the config builds a Slot"),
    ("fit-last-none", "fit --config {config} --ckpt_path last --checkpoint.dirpath {root}/empty", "no last checkpoint in"),
    ("validate-best", "validate --config {config} --ckpt_path best", "pass the checkpoint file"),
    # data of another kind than the checkpoint's
    ("test-other-kind", "test --config {config} --ckpt_path {ckpt} --data.test_path {other}", "of the checkpoint"),
    ("validate-other-kind-val", "validate --config {config} --ckpt_path {ckpt} --data.val_path {other}", "of the checkpoint"),
    ("validate-other-kind", "validate --config {config} --ckpt_path {ckpt} --data.train_path {other}", "of the checkpoint"),
    ("resume-other-kind", "fit --config {config} --ckpt_path last --data.train_path {other}", "of the checkpoint"),
    # resume and scoring run the model as it was trained
    ("resume-last-changed-lr", "fit --config {config} --ckpt_path last --model.init_args.lr 1e6", "(lr: checkpoint"),
    ("resume-changed-lr", "fit --config {config} --ckpt_path {ckpt} --model.init_args.lr 1e6", "(lr: checkpoint"),
    ("resume-changed-resolution", "fit --config {config} --ckpt_path last --model.init_args.resolution [20,20]",
     "(resolution: checkpoint [16, 16], given (20, 20))"),
    ("validate-changed-resolution", "validate --config {config} --ckpt_path {ckpt} --model.init_args.resolution [20,20]",
     "resolution: checkpoint"),
    # outputs of fit
    ("fit-dirpath-onto-data", "fit --config {config} --checkpoint.dirpath {data}", "checkpoint.dirpath"),
    ("fit-rerun-onto-data", "fit --config {config} --rerun.path {data}", "--rerun.path {data} is one of the command's"),
    ("fit-rerun-onto-ckpt", "fit --config {config} --ckpt_path {ckpt} --rerun.path {ckpt}", "is one of the command's"),
    ("fit-rerun-onto-config", "fit --config {config} --rerun.path {config}", "is one of the command's inputs"),
    # a learning rate far too high: stopped before its first checkpoint, the earlier run's (same folder) kept
    ("fit-diverges", "fit --config {config} --model.init_args.lr 1e6", "training diverged at step"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    """A tiny trained run (``config``, ``data``, ``ckpt`` its last checkpoint, ``ckpts`` their folder) and the bad
    files of the rows; ``missing``, ``new`` and the like do not exist."""
    root = tmp_path_factory.mktemp("refusals")
    config, data, _ = tiny_fit(root, SLOT_ATTENTION_MODEL)
    other = write_squares(root / "other.h5", episodes=3)
    with h5py.File(other, "a") as f:  # another scene, with other classes
        f.attrs["env_id"] = "test/Other-v0"
        f.attrs["class_names"] = json.dumps(["cube", "cylinder", "sphere"])
    (root / "corrupt.ckpt").write_bytes(b"\x00" * 64)
    (root / "notes.h5").write_text("not a trajectory file")
    torch.save({"state_dict": {}, "hyper_parameters": {"_class_path": "perception.AIR"}}, root / "air.ckpt")
    torch.save({"state_dict": {}, "hyper_parameters": {"_class_path": "worldmodel.DAFT"}}, root / "foreign.ckpt")
    (root / "existing.h5").write_bytes(b"an earlier result")
    (root / "existing.rrd").write_bytes(b"an earlier recording")
    names = {"config": config, "data": data, "ckpt": root / "ckpt" / "last.ckpt", "ckpts": root / "ckpt", "other": other,
             "one": write_squares(root / "one.h5", episodes=1), "big": write_squares(root / "big.h5", episodes=3, size=20),
             "corrupt": root / "corrupt.ckpt", "notes": root / "notes.h5", "air": root / "air.ckpt",
             "foreign": root / "foreign.ckpt", "existing": root / "existing.h5", "existing_rrd": root / "existing.rrd",
             "missing": root / "nothing.h5", "missing_ckpt": root / "nothing.ckpt", "new": root / "new" / "features.h5",
             "new_rrd": root / "new" / "slots.rrd", "root": root}
    return {name: str(path) for name, path in names.items()}


def given(files: dict[str, str]) -> list[str]:
    """Every file of ``files`` that a row may be given, and the places where nothing may appear."""
    return [files[name] for name in ("config", "data", "ckpts", "other", "one", "big", "corrupt", "notes", "air",
                                     "foreign", "existing", "existing_rrd", "missing", "missing_ckpt", "new")]


@pytest.mark.parametrize(("args", "match"), [row[1:] for row in ROWS], ids=[row[0] for row in ROWS])
def test_refused(files, capfd, args, match):
    argv = [arg.format(**files) for arg in shlex.split(args)]
    open("/tmp/lines.txt", "a").write(assert_refused(main, argv, capfd, inputs=given(files), match=match.format(**files)) + "\n")


@pytest.mark.filterwarnings("ignore:Detected KeyboardInterrupt")
def test_ctrl_c_during_fit_says_how_to_resume(files, capfd, monkeypatch, tmp_path):
    def interrupted(self, batch, batch_idx):
        raise KeyboardInterrupt

    monkeypatch.setattr(SlotAttentionAutoEncoder, "training_step", interrupted)
    handler = signal.getsignal(signal.SIGINT)
    argv = ["fit", "--config", files["config"], "--checkpoint.dirpath", str(tmp_path / "ckpt")]
    line = assert_refused(main, argv, capfd, inputs=given(files), match="interrupted", code=130)
    assert "--ckpt_path last" in line
    assert signal.getsignal(signal.SIGINT) is handler  # Lightning leaves Ctrl-C ignored; the command restores it


def test_a_runaway_loss_stops_fit_and_keeps_the_last_checkpoint(files, capfd, monkeypatch, tmp_path):
    # the loss runs away after the validation at step 3, which wrote last.ckpt: that file must stay as it was
    last = tmp_path / "ckpt" / "last.ckpt"
    train = SlotAttentionAutoEncoder.training_step
    written: dict[str, bytes] = {}

    def runaway(self, batch, batch_idx):
        loss = train(self, batch, batch_idx)
        if self.global_step < 4:
            return loss
        written.setdefault("last", last.read_bytes())
        return loss * 1e9

    monkeypatch.setattr(SlotAttentionAutoEncoder, "training_step", runaway)
    argv = ["fit", "--config", files["config"], "--checkpoint.dirpath", str(last.parent), "--divergence.warmup_steps", "2"]
    assert_refused(main, argv, capfd, inputs=given(files), match="training diverged at step 5: the loss is")
    assert last.read_bytes() == written["last"]
    assert {torch.load(path, weights_only=True)["global_step"] for path in last.parent.iterdir()} == {3}  # none later
