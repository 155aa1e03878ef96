"""``daft-data`` on bad input: one line on stderr, exit 2, nothing it was given changed; and two writers of one file
never mix, and Ctrl-C is one line and the run resumes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from data.cli import main
from data.datasets import GenerationSettings, generate_dataset
from data.output import OutputLock

from helpers import assert_refused

DAFT_DATA = str(Path(sys.executable).with_name("daft-data"))
SPRITES = ["generate", "sprites", "--task", "free", "--episodes", "2", "--steps", "3", "--image-size", "16"]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("refusals")
    toy = generate_dataset(GenerationSettings("toy_scene:Toy-v0", {"max_steps": 6, "num_objects": 2}, 3, 5, 0),
                           root / "toy.h5", progress=False)
    truncated = root / "truncated.h5"
    truncated.write_bytes(toy.read_bytes()[:5000])
    foreign = root / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = [1.0]
    existing = root / "existing.rrd"
    existing.write_bytes(b"an earlier recording")
    (root / "folder").mkdir()
    return {"toy": toy, "truncated": truncated, "foreign": foreign, "existing": existing, "folder": root / "folder",
            "new": root / "new.rrd", "new_h5": root / "new.h5"}


CASES = {
    "show onto its input": (["show", "{toy}", "--out", "{toy}"], "is one of the command's inputs"),
    "show onto an existing file": (["show", "{toy}", "--out", "{existing}"], "exists; choose another --out, or pass --overwrite"),
    "show into a folder": (["show", "{toy}", "--out", "{folder}"], "is a folder"),
    "show episodes past the end": (["show", "{toy}", "--episodes", "7:9", "--out", "{new}"], "select no episode"),
    "show a bad episode range": (["show", "{toy}", "--episodes", "a:b", "--out", "{new}"], "expected a number or a range like 0:2"),
    "show a truncated file": (["show", "{truncated}", "--out", "{new}"], "truncated or corrupt"),
    "info a missing file": (["info", "{folder}/nowhere.h5"], "no such dataset file"),
    "info a truncated file": (["info", "{truncated}"], "truncated or corrupt"),
    "info a foreign HDF5 file": (["info", "{foreign}"], "not a daft-rl trajectory file"),
    "an unknown subcommand": (["convert", "{toy}"], "invalid choice: 'convert'"),
    "generate into a folder": ([*SPRITES, "--out", "{folder}"], "is a folder"),
    "generate over a file of other settings": ([*SPRITES, "--out", "{toy}"], "made with other settings; pass --overwrite"),
    "generate no episodes": ([*SPRITES[:4], "--episodes", "0", "--out", "{new_h5}"], "--episodes and --steps must be at least 1"),
    "generate zero steps": ([*SPRITES[:6], "--steps", "0", "--out", "{new_h5}"], "--episodes and --steps must be at least 1"),
    "generate an unknown scene": (["generate", "kitchen", "--out", "{new_h5}"], "invalid choice: 'kitchen'"),
    "generate a bad count": (["generate", "sprites", "--num-objects", "two", "--out", "{new_h5}"], "expected N, LO-HI or N,N"),
    "generate an unknown task": ([*SPRITES[:2], "--task", "fly", "--out", "{new_h5}"], "unknown task 'fly'"),
}


@pytest.mark.parametrize("case", CASES)
def test_refused(case, files, capfd):
    argv, match = CASES[case]
    argv = [arg.format(**files) for arg in argv]
    assert_refused(main, argv, capfd, inputs=files.values(), match=match)


def test_a_file_being_written_is_refused_naming_the_writer(files, capfd):
    out = files["new_h5"]
    with OutputLock(out):  # as a generate run in another process holds it
        line = assert_refused(main, [*SPRITES, "--out", str(out)], capfd, inputs=files.values(),
                              match=f"{out} is being written by another run (pid {os.getpid()}")
    assert "wait for it to end or choose another --out" in line and not out.exists()


def test_show_writes_its_file_under_rerun_off(files, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RERUN", "off")
    out = tmp_path / "shown.rrd"
    assert main(["show", str(files["toy"]), "--episodes", "0:1", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and f"wrote {out}" in capsys.readouterr().out
    assert main(["show", str(files["toy"]), "--episodes", "0:1", "--out", str(out), "--overwrite"]) == 0


def test_two_runs_with_different_seeds_on_one_file_never_mix(tmp_path):
    for round_ in range(20):
        out = tmp_path / f"race{round_}.h5"
        runs = [subprocess.Popen([DAFT_DATA, *SPRITES, "--seed", str(seed), "--out", str(out)], text=True,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for seed in (1, 2)]
        errors = [run.communicate()[1] for run in runs]
        codes = [run.returncode for run in runs]
        assert sorted(codes) == [0, 2], errors  # one writes, the other is refused (busy, or other settings)
        refusal = errors[codes.index(2)].strip()
        assert "\n" not in refusal and ("being written by another run" in refusal or "other settings" in refusal)
        with h5py.File(out, "r") as f:
            assert f"\"seed\": {codes.index(0) + 1}" in f.attrs["generator"]


def test_ctrl_c_is_one_line_and_the_run_resumes(tmp_path):
    out = tmp_path / "interrupted.h5"
    argv = [*SPRITES[:4], "--episodes", "200", "--steps", "20", "--image-size", "16", "--workers", "2", "--out", str(out)]
    run = subprocess.Popen([DAFT_DATA, *argv], text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           start_new_session=True)
    parts = out.with_name(out.name + ".parts")
    deadline = time.monotonic() + 120
    while len(list(parts.glob("episode_*.npz"))) < 5 and time.monotonic() < deadline and run.poll() is None:
        time.sleep(0.05)
    os.killpg(run.pid, signal.SIGINT)  # as Ctrl-C does: the whole foreground group, pool workers included
    err = run.communicate(timeout=60)[1]
    lines = [line for line in err.splitlines() if line.strip()]  # the progress bar's, then ours
    assert run.returncode == 130 and "Traceback" not in err, err
    assert lines[-1] == "daft-data: interrupted; rerun the same command to resume from the finished episodes", err
    assert not out.exists() and parts.exists()
    assert main([*argv[:-4], "--out", str(out)]) == 0 and out.exists() and not parts.exists()

