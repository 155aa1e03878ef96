"""``daft-perception fit`` refuses bad files and settings with one line naming the file or value and the fix."""

from __future__ import annotations

import pytest
import torch
import yaml

from perception.cli import cli_main, main

from helpers import SLOT_ATTENTION_MODEL as MODEL
from helpers import write_squares


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """(config path, data path, root): a valid tiny fit config over 16x16 squares."""
    root = tmp_path_factory.mktemp("errors")
    data = write_squares(root / "squares.h5", episodes=3)
    config = {
        "model": MODEL,
        "data": {"train_path": data, "batch_size": 8, "sequence_length": 0, "val_fraction": 0.34},
        "trainer": {"max_steps": 1, "logger": False, "enable_progress_bar": False, "accelerator": "cpu",
                    "default_root_dir": str(root / "out")},
        "checkpoint": {"dirpath": str(root / "ckpt")},
    }
    path = root / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    return str(path), data, root


def refused(*args: str) -> str:
    """The one-line message ``daft-perception`` exits with (nonzero) on ``args``."""
    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
    message = exit_info.value.code
    assert isinstance(message, str) and message.startswith("daft-perception") and "\n" not in message
    return message  # a str exit code: the interpreter prints it and exits with status 1


def test_missing_or_wrong_data_files(files, tmp_path):
    config, _, root = files
    missing = str(tmp_path / "nothing.h5")
    message = refused("fit", "--config", config, "--data.train_path", missing)
    assert missing in message and "daft-data generate" in message
    assert "data.test_path" in refused("fit", "--config", config, "--data.test_path", missing)
    text = tmp_path / "notes.h5"
    text.write_text("not a trajectory file")
    assert str(text) in refused("fit", "--config", config, "--data.train_path", str(text))


def test_frames_follow_the_models_resolution(files, tmp_path):
    config, _, _ = files
    bigger = write_squares(tmp_path / "big.h5", episodes=3, size=20)
    cli = cli_main(["--config", config, "--data.train_path", bigger], run=False)
    assert cli.datamodule.resolution == (16, 16) == cli.model.image_shape[1:]
    with pytest.raises(SystemExit) as stop:  # a linked value is not the user's to set
        main(["fit", "--config", config, "--data.resolution", "[20, 20]", "--print_config"])
    assert stop.value.code == 2


def test_data_that_does_not_fit_the_model(files, tmp_path):
    config, _, _ = files
    single = write_squares(tmp_path / "one.h5", episodes=1)
    message = refused("fit", "--config", config, "--data.train_path", single)
    assert single in message and "too few" in message and "data.val_path" in message


@pytest.mark.parametrize(("setting", "named"), [
    (("--model.init_args.num_slots", "0"), "num_slots (0)"),
    (("--data.batch_size", "0"), "batch_size >= 1"),
    (("--data.val_fraction", "1.0"), "val_fraction must lie in (0, 1), got 1.0"),
    (("--threads", "0"), "--threads must be at least 1"),
])
def test_impossible_settings(files, setting, named):
    config, _, _ = files
    assert named in refused("fit", "--config", config, *setting)


def test_missing_corrupt_or_foreign_checkpoints(files, tmp_path):
    config, _, _ = files
    missing = str(tmp_path / "none.ckpt")
    message = refused("fit", "--config", config, "--ckpt_path", missing)
    assert missing in message and "no such checkpoint" in message and "last" in message
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(b"\x00" * 64)
    assert "not a readable checkpoint" in refused("validate", "--config", config, "--ckpt_path", str(corrupt))
    air = tmp_path / "air.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"_class_path": "perception.AIR"}}, air)
    message = refused("fit", "--config", config, "--ckpt_path", str(air))
    assert "holds a AIR but the config builds a SlotAttentionAutoEncoder" in message


def test_help_lists_every_subcommand(capsys):
    main(["--help"])
    printed = capsys.readouterr().out
    for name in ("fit", "validate", "test", "encode", "show"):
        assert f"\n  {name} " in printed
    assert "unknown subcommand 'predict'" in refused("predict")
