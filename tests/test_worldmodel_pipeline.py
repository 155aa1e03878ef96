"""The training chain of ``worldmodel.training.pipeline`` and ``daft-worldmodel chain``, and the help of
``daft-worldmodel`` (its refusals are in test_refusals_worldmodel.py)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from worldmodel import SyntheticWorld
from worldmodel.cli import main
from worldmodel.synthetic import write_hdf5
from worldmodel.training.interactions import InteractionLearning
from worldmodel.training.modules import ActionBindingLearning, ClassLearning
from worldmodel.training.pipeline import CONFIGS, StepRecipe

from helpers import assert_refused

CONFIG_NAMES = sorted(path.name for path in CONFIGS.glob("*.yaml") if path.name != "base.yaml")  # base: shared, partial


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("wm_pipeline")
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    paths = {name: root / f"{name}.h5" for name in ("single", "multi", "test")}
    for seed, (name, objects) in enumerate((("single", 1), ("multi", (2, 3)), ("test", (2, 3)))):
        write_hdf5(paths[name], world, world.generate(6, 12, objects, seed=seed, max_objects=3), seed)
    return paths


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_every_shipped_config_reads_as_a_recipe_and_prints_progress(name):
    recipe = StepRecipe.read(name)
    assert recipe.steps > 0
    text = (CONFIGS / name).read_text()
    assert "worldmodel.training.progress.ProgressLines" in text  # a line per validation, not 20 silent minutes


def test_step21_configs_are_named_so():
    assert not [name for name in CONFIG_NAMES if name.endswith("_step2.yaml")]
    assert {"synthetic_step21.yaml", "sprites_step21.yaml", "stacking_step21.yaml"} <= set(CONFIG_NAMES)


def test_the_code_defaults_are_the_shipped_recipe():
    step1, step21, step22 = (StepRecipe.read(f"synthetic_{step}.yaml") for step in ("step1", "step21", "step22"))
    assert (step1.module, step21.module, step22.module) == (ClassLearning, ActionBindingLearning, InteractionLearning)
    assert step1.options == {} and step21.options == {} and step22.options == {}  # the configs override nothing
    assert step1.option("residual") and step1.option("self_edges") and step22.option("effect_masks") == "expected"
    assert (step1.steps, step21.steps, step22.steps) == (3500, 3000, 3000)


def test_chain_resumes_and_refuses_other_settings(tmp_path, files, capfd):
    out = tmp_path / "chain"
    args = ["chain", "--single", str(files["single"]), "--multi", str(files["multi"]), "--test", str(files["test"]),
            "--out", str(out), "--steps1", "3", "--steps2", "2", "--eval-window", "5", "--threads", "1"]
    main(args)
    capfd.readouterr()
    step2 = out / "step2" / "last.ckpt"
    assert torch.load(step2, weights_only=True)["global_step"] == 2
    main([*args, "--resume", "--steps2", "4"])  # continues step 2.1, reuses step 1
    printed = capfd.readouterr().out
    result = json.loads(printed[printed.rindex("{\n"):])
    assert Path(result["checkpoint"]) == step2 and 0 <= result["binding_acc"] <= 1
    assert torch.load(step2, weights_only=True)["global_step"] == 4
    assert torch.load(out / "step1" / "last.ckpt", weights_only=True)["global_step"] == 3
    assert_refused(main, [*args, "--resume", "--no-residual"], capfd, inputs=[out, *files.values()],
                   match="trained with other settings (residual)")


def test_help_lists_every_subcommand(capsys):
    main(["--help"])
    shown = capsys.readouterr().out
    for command in ("fit", "validate", "test", "chain", "synthetic", "show", "--threads"):
        assert command in shown


def test_the_inference_facade_loads_without_lightning():
    code = ("import sys; from worldmodel import DAFTWorldModel; from worldmodel.checkpoint import load_core; "
            "sys.exit(any(name.split('.')[0] in ('lightning', 'pytorch_lightning') for name in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parents[1]).returncode == 0
