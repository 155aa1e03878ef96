"""Every shipped training config parses against the classes it names (a renamed option fails here)."""

import contextlib
import io
from pathlib import Path

import pytest

from perception.cli import main as perception_main
from worldmodel.cli import main as worldmodel_main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [(main, path) for main, package in ((perception_main, "perception"), (worldmodel_main, "worldmodel"))
           for path in sorted((ROOT / package / "configs").glob("*.yaml")) if path.name != "base.yaml"]


def test_every_package_ships_configs():
    assert {main for main, _ in CONFIGS} == {perception_main, worldmodel_main}


@pytest.mark.parametrize("main", [perception_main, worldmodel_main])
def test_the_base_config_is_read_first(main, capsys):
    config = next(path for m, path in CONFIGS if m is main)
    with pytest.raises(SystemExit):
        main(["fit", "--config", str(config), "--print_config"])
    printed = capsys.readouterr().out
    assert "seed_everything: 0" in printed
    assert ("check_val_every_n_epoch: null" if main is perception_main else "gradient_clip_val: 1.0") in printed


@pytest.mark.parametrize(("main", "path"), CONFIGS, ids=[f"{p.parent.parent.name}/{p.name}" for _, p in CONFIGS])
def test_config_parses(main, path):
    with pytest.raises(SystemExit) as stop, contextlib.redirect_stdout(io.StringIO()) as printed:
        main(["fit", "--config", str(path), "--print_config"])
    assert stop.value.code in (0, None), path
    assert "model:" in printed.getvalue()
