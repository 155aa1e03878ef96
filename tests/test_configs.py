"""Every shipped training config parses against the classes it names (a renamed option fails here)."""

import contextlib
import io
from pathlib import Path

import pytest

from perception.cli import main as perception_main
from worldmodel.cli import main as worldmodel_main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [(perception_main, path) for path in sorted((ROOT / "perception" / "configs").glob("*.yaml"))]
CONFIGS += [(worldmodel_main, path) for path in sorted((ROOT / "worldmodel" / "configs").glob("*.yaml"))]


def test_every_package_ships_configs():
    assert {main for main, _ in CONFIGS} == {perception_main, worldmodel_main}


@pytest.mark.parametrize(("main", "path"), CONFIGS, ids=[f"{p.parent.parent.name}/{p.name}" for _, p in CONFIGS])
def test_config_parses(main, path):
    with pytest.raises(SystemExit) as stop, contextlib.redirect_stdout(io.StringIO()) as printed:
        main(["fit", "--config", str(path), "--print_config"])
    assert stop.value.code in (0, None), path
    assert "model:" in printed.getvalue()
