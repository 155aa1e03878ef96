"""The shared output writer, the one-line ending of commands, and the divergence guard."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from data.divergence import DivergenceError, DivergenceGuard
from data.errors import Parser, UserError, run_command
from data.output import OutputError, OutputLock, close_stream, file_stream, send_blueprint, writing


def test_writing_renames_onto_the_output_only_when_complete(tmp_path):
    out = tmp_path / "sub" / "result.h5"
    with writing(out) as tmp:
        assert tmp.parent == out.parent and tmp.suffix == ".h5" and not out.exists()
        tmp.write_text("new")
    assert out.read_text() == "new" and sorted(p.name for p in out.parent.iterdir()) == ["result.h5"]

    with pytest.raises(RuntimeError, match="boom"), writing(out, overwrite=True) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert out.read_text() == "new" and sorted(p.name for p in out.parent.iterdir()) == ["result.h5"]


def test_writing_refuses_inputs_existing_files_and_folders(tmp_path):
    data = tmp_path / "data.h5"
    data.write_text("input")
    link = tmp_path / "link.h5"
    link.symlink_to(data)
    with pytest.raises(OutputError, match="one of the command's inputs"), writing(link, inputs=[None, data]):
        pass
    with pytest.raises(OutputError, match="exists; choose another --out, or pass --overwrite"), writing(data):
        pass
    with pytest.raises(OutputError, match="is a folder"), writing(tmp_path):
        pass
    with writing(data, overwrite=True) as tmp:
        tmp.write_text("replaced")
    assert data.read_text() == "replaced"


def test_a_second_writer_is_refused_with_the_first_named(tmp_path):
    out = tmp_path / "out.h5"
    with OutputLock(out):
        with pytest.raises(OutputError, match=r"being written by another run \(pid \d+"), OutputLock(out):
            pass
    with OutputLock(out):  # released: free again, and the lock file is gone after
        pass
    assert list(tmp_path.iterdir()) == []


def test_a_recording_is_written_under_rerun_off(tmp_path, monkeypatch):
    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.chunk import RrdReader

    monkeypatch.setenv("RERUN", "off")
    rec = file_stream("daft-rl-test", tmp_path / "a.rrd", default_blueprint=rrb.Spatial2DView(origin="points"))
    rec.log("points", rr.Points2D([[0.0, 0.0]]))
    send_blueprint(rec, rrb.TimeSeriesView(origin="points"))
    close_stream(rec)
    assert (tmp_path / "a.rrd").stat().st_size > 0 and os.environ["RERUN"] == "off"
    reader = RrdReader(str(tmp_path / "a.rrd"))
    assert "/points" in {chunk.entity_path for chunk in reader.stream()}
    assert len(reader.blueprints()) == 2  # the default layout and the one sent later


def test_commands_end_in_one_line(capsys):
    def bad() -> None:
        raise UserError("the file\nis short")

    assert run_command("daft-x", bad) == 2
    assert capsys.readouterr().err == "daft-x: error: the file is short\n"

    def interrupted() -> None:
        raise KeyboardInterrupt

    assert run_command("daft-x", interrupted, "rerun it to resume") == 130
    assert capsys.readouterr().err.strip() == "daft-x: interrupted; rerun it to resume"

    parser = Parser(prog="daft-x")
    parser.add_argument("--n", type=int)
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--n", "abc"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err == "daft-x: error: argument --n: invalid int value: 'abc' (see daft-x --help)\n"


def test_a_closed_pipe_ends_quietly():
    code = ("from data.errors import run_command\n"
            "def body():\n    for i in range(100000):\n        print('line', i)\n"
            "raise SystemExit(run_command('daft-x', body))\n")
    result = subprocess.run(f"{sys.executable} -c \"{code}\" | head -n 1", shell=True, capture_output=True, text=True,
                            cwd=Path(__file__).parents[1])
    assert result.stdout == "line 0\n" and result.stderr == ""


class _Regression(pl.LightningModule):
    def __init__(self, lr: float) -> None:
        super().__init__()
        self.lr, self.layer = lr, torch.nn.Linear(4, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return torch.nn.functional.mse_loss(self.layer(x), y)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=self.lr)


def _fit(lr: float, tmp_path: Path, steps: int = 60) -> pl.Trainer:
    torch.manual_seed(0)
    x = torch.randn(64, 4)
    loader = torch.utils.data.DataLoader(list(zip(x, x.sum(1, keepdim=True))), batch_size=8)
    trainer = pl.Trainer(max_steps=steps, callbacks=[DivergenceGuard(warmup_steps=5)], logger=False,
                         enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                         default_root_dir=tmp_path)
    trainer.fit(_Regression(lr), loader)
    return trainer


def test_the_guard_stops_a_runaway_loss_and_lets_a_normal_run_finish(tmp_path):
    assert _fit(0.05, tmp_path).global_step == 60
    with pytest.raises(DivergenceError, match="training diverged at step"):
        _fit(3.0, tmp_path)  # SGD far past the stable rate: the loss grows geometrically, still finite at first


def test_pool_workers_end_when_their_parent_is_killed(tmp_path):
    """A worker that outlived a killed command would go on writing into the command's outputs."""
    code = ("import sys, time\n"
            "from data.errors import worker_pool\n"
            "if __name__ == '__main__':\n"
            "    pool = worker_pool(1)\n"
            "    print(pool.apply(__import__('os').getpid), flush=True)\n"
            "    pool.apply_async(time.sleep, (60,))\n"
            "    time.sleep(60)\n")
    script = tmp_path / "parent.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parents[1])
    worker = int(parent.stdout.readline())
    parent.kill()
    parent.wait()
    for _ in range(40):  # the worker polls every half second
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.25)
    os.kill(worker, 9)
    pytest.fail("the worker outlived its parent by 10 s")
