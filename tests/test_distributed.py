"""Training under Lightning's DDP strategy on the CPU: each CLI runs as two processes (gloo) for a few steps."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from rerun.chunk import RrdReader

from perception import TrajectoryFramesDataModule, load_model

from helpers import AIR_MODEL as AIR
from helpers import SLOT_ATTENTION_MODEL as SLOT_ATTENTION
from helpers import tiny_config

ROOT = Path(__file__).resolve().parents[1]
DDP = ("--trainer.strategy", "ddp", "--trainer.accelerator", "cpu", "--trainer.devices", "2")


def run_ddp(module: str, *args: str, cwd: Path, timeout: float = 180) -> str:
    """Run ``python -m MODULE ARGS`` under DDP on two CPU processes; returns its stdout, failing on a non-zero exit.

    A subprocess because Lightning's DDP launcher starts the other rank by re-running the command line.
    """
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
           "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-m", module, *args, *DDP], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert done.returncode == 0, f"{module} {' '.join(args)} failed under DDP:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


# learned slot queries: Slot Attention's slots start the same on every pass, so two runs score alike
MODELS = {"slot_attention": {**SLOT_ATTENTION, "init_args": {**SLOT_ATTENTION["init_args"], "learned_init": True}},
          "air": AIR}


@pytest.mark.parametrize("model", MODELS.values(), ids=MODELS.keys())
def test_perception_fit_under_ddp(model, tmp_path):
    config, data = tiny_config(tmp_path, model)
    out = run_ddp("perception.cli", "fit", "--config", str(config), "--rerun.path", str(tmp_path / "train.rrd"),
                  "--threads", "1", cwd=tmp_path)
    lines = [line for line in out.splitlines() if line.startswith("step ")]
    assert [line.split(":")[0] for line in lines] == ["step 3", "step 6"]  # once, by rank 0
    checkpoint = torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=True)
    assert checkpoint["global_step"] == 6
    model = load_model(tmp_path / "ckpt" / "last.ckpt")
    # the printed metrics are means over both ranks' halves of the validation data: one process scoring all of it
    # with rank 0's weights agrees (as long as the ranks' weights stayed equal)
    dm = TrajectoryFramesDataModule(data, val_fraction=0.34, batch_size=8, sequence_length=3)
    trainer = pl.Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False)
    whole = {k: v for scores in trainer.validate(model, datamodule=dm, verbose=False) for k, v in scores.items()}
    printed = dict(item.split(" ") for item in lines[-1].split(": ", 1)[1].split(", "))
    assert set(printed) == set(whole)
    for name, value in printed.items():
        assert float(value) == pytest.approx(whole[name], abs=2e-3), name
    recordings = RrdReader(str(tmp_path / "train.rrd")).recordings()
    assert len(recordings) == 1  # rank 0 alone records
    rows = sum(chunk.num_rows for chunk in RrdReader(str(tmp_path / "train.rrd")).stream()
               if chunk.entity_path == "/val/image_0/recon")
    assert rows == 2  # the validations at steps 3 and 6
