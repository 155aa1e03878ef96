"""``daft-worldmodel fit`` under DDP on two CPU processes: it finishes, prints its progress once, and writes one
checkpoint that loads."""

import os
import subprocess
import sys
from pathlib import Path

import torch
import yaml

from worldmodel import DAFTWorldModel, SyntheticWorld
from worldmodel.synthetic import write_hdf5

ROOT = Path(__file__).resolve().parents[1]
DDP = ["--trainer.strategy", "ddp", "--trainer.accelerator", "cpu", "--trainer.devices", "2"]


def fit(config: Path, *extra: str) -> str:
    """Run ``daft-worldmodel fit`` in a subprocess (DDP forks its second rank from it); its output."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}  # --rerun.path saves to a file: nothing phones home
    command = Path(sys.executable).parent / "daft-worldmodel"  # a script, which Lightning relaunches for rank 1
    done = subprocess.run([str(command), "fit", "--config", str(config), *DDP, *extra],
                          cwd=config.parent, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return done.stdout


def config(tmp_path: Path, name: str, model: dict, train_path: Path, steps: int) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "seed_everything": 0,
        "trainer": {
            "max_steps": steps, "enable_progress_bar": False, "enable_model_summary": False,
            "limit_val_batches": 2, "val_check_interval": steps, "check_val_every_n_epoch": None,
            "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(tmp_path / "logs"), "name": name}},
            "callbacks": [
                {"class_path": "worldmodel.training.progress.ProgressLines", "init_args": {"every_n_steps": steps}},
                {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint", "init_args": {"dirpath": str(tmp_path / name), "save_last": True}},
            ],
        },
        "model": model,
        "data": {"train_path": str(train_path), "window": 4, "batch_size": 8, "eval_window": 3},
    }))
    return path


def test_fit_steps_1_and_21_under_ddp(tmp_path):
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    single, multi = tmp_path / "single.h5", tmp_path / "multi.h5"
    write_hdf5(single, world, world.generate(12, 10, 1, seed=0), 0)
    write_hdf5(multi, world, world.generate(12, 10, (2, 3), seed=1), 1)
    widths = {"mlp_hidden": 8, "gru_hidden": 8}
    out = fit(config(tmp_path, "step1", {"class_path": "worldmodel.training.modules.ClassLearning", "init_args": widths}, single, 4),
              "--rerun.path", str(tmp_path / "step1.rrd"), "--rerun.every_n_steps", "2")
    assert sum(line.startswith("step 4/4") and "val/loss" in line for line in out.splitlines()) == 1, out
    last = tmp_path / "step1" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 4
    assert (tmp_path / "step1.rrd").stat().st_size > 0
    step2 = {"class_path": "worldmodel.training.modules.ActionBindingLearning", "init_args": {"init_from": str(last)}}
    out = fit(config(tmp_path, "step2", step2, multi, 4))
    assert sum("val/binding_acc" in line for line in out.splitlines()) == 1, out
    model = DAFTWorldModel.load(tmp_path / "step2" / "last.ckpt")
    states, _ = model.rollout(torch.zeros(2, 3), torch.tensor([0, 1]), torch.rand(3, 2, 4))
    assert states.shape == (3, 2, 2, 3) and torch.isfinite(states).all()
