"""The training chain of ``worldmodel.training.pipeline`` and ``daft-worldmodel chain``, and the one-line errors and
help of ``daft-worldmodel``."""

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


def test_chain_resumes_and_refuses_other_settings(tmp_path, files, capsys):
    out = tmp_path / "chain"
    args = ["chain", "--single", str(files["single"]), "--multi", str(files["multi"]), "--test", str(files["test"]),
            "--out", str(out), "--steps1", "3", "--steps2", "2", "--eval-window", "5", "--threads", "1"]
    main(args)
    capsys.readouterr()
    step2 = out / "step2" / "last.ckpt"
    assert torch.load(step2, weights_only=True)["global_step"] == 2
    main([*args, "--resume", "--steps2", "4"])  # continues step 2.1, reuses step 1
    printed = capsys.readouterr().out
    result = json.loads(printed[printed.rindex("{\n"):])
    assert Path(result["checkpoint"]) == step2 and 0 <= result["binding_acc"] <= 1
    assert torch.load(step2, weights_only=True)["global_step"] == 4
    assert torch.load(out / "step1" / "last.ckpt", weights_only=True)["global_step"] == 3
    with pytest.raises(SystemExit, match="trained with other settings .*residual"):
        main([*args, "--resume", "--no-residual"])


def test_chain_names_a_missing_file(tmp_path, files, capsys):
    missing = tmp_path / "nowhere.h5"
    with pytest.raises(SystemExit):
        main(["chain", "--single", str(missing), "--multi", str(files["multi"]), "--test", str(files["test"]),
              "--out", str(tmp_path / "chain")])
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(missing) in error and "daft-worldmodel synthetic" in error
    assert not (tmp_path / "chain").exists()


def test_fit_names_a_missing_data_file_and_the_command_that_makes_it(tmp_path):
    missing = tmp_path / "nowhere.h5"
    with pytest.raises(SystemExit) as error:
        main(["fit", "--config", str(CONFIGS / "synthetic_step1.yaml"), "--data.train_path", str(missing)])
    message = str(error.value)
    assert "\n" not in message and str(missing) in message
    assert "make it first: daft-worldmodel synthetic --out datasets/synthetic_single.h5" in message


def test_fit_names_a_wrong_data_file(tmp_path):
    wrong = tmp_path / "wrong.h5"
    wrong.write_text("not hdf5")
    with pytest.raises(SystemExit, match=f"{wrong}: not a readable HDF5 file.*make it first") as error:
        main(["fit", "--config", str(CONFIGS / "synthetic_step1.yaml"), "--data.train_path", str(wrong)])
    assert "\n" not in str(error.value)


def test_fit_names_a_missing_earlier_step_and_its_config(tmp_path, files):
    start = tmp_path / "outputs/worldmodel/synthetic_step1/checkpoints/last.ckpt"
    with pytest.raises(SystemExit) as error:
        main(["fit", "--config", str(CONFIGS / "synthetic_step21.yaml"), "--data.train_path", str(files["multi"]),
              "--model.init_args.init_from", str(start)])
    message = str(error.value)
    assert "\n" not in message and str(start) in message
    assert message.endswith("make it first: daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml")


def test_help_lists_every_subcommand(capsys):
    main(["--help"])
    shown = capsys.readouterr().out
    for command in ("fit", "validate", "test", "chain", "synthetic", "show", "--threads"):
        assert command in shown


def test_bad_thread_count_and_objects_range_are_one_line_errors(tmp_path):
    with pytest.raises(SystemExit, match="--threads must be at least 1"):
        main(["--threads", "0", "--help"])
    with pytest.raises(SystemExit):
        main(["synthetic", "--out", str(tmp_path / "x.h5"), "--objects", "2:"])
    assert not (tmp_path / "x.h5").exists()


def test_the_inference_facade_loads_without_lightning():
    code = ("import sys; from worldmodel import DAFTWorldModel; from worldmodel.checkpoint import load_core; "
            "sys.exit(any(name.split('.')[0] in ('lightning', 'pytorch_lightning') for name in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parents[1]).returncode == 0
