"""``daft-data generate`` end to end on the sprite scene: a SIGKILLed run resumes to the uninterrupted result."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from rerun.chunk import RrdReader

from data.cli import main

DAFT_DATA = str(Path(sys.executable).with_name("daft-data"))
ARGS = ["generate", "sprites", "--task", "object_goal", "--episodes", "300", "--steps", "40", "--seed", "5", "--image-size", "32"]


def read_all(path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in f}


def test_sigkill_then_rerun_equals_uninterrupted(tmp_path):
    out = tmp_path / "killed.h5"
    parts = tmp_path / "killed.h5.parts"
    proc = subprocess.Popen([DAFT_DATA, *ARGS, "--workers", "2", "--out", str(out)], start_new_session=True, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list(parts.glob("episode_*.npz"))) < 20 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole process group: the pool's workers die too
    proc.wait()
    done = len(list(parts.glob("episode_*.npz")))
    assert not out.exists() and 20 <= done < 300, f"the kill came too late to test resuming ({done} episodes done)"

    assert main([*ARGS, "--out", str(out)]) == 0  # resume, with another worker count
    assert not parts.exists()
    reference = tmp_path / "reference.h5"
    assert main([*ARGS, "--workers", "2", "--out", str(reference)]) == 0
    a, b = read_all(out), read_all(reference)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize(
    "scene, extra, message",
    [
        ("sprites", ["--task", "fly"], "unknown task 'fly'"),
        ("sprites", ["--num-objects", "40"], "fit"),
        ("sprites", ["--masses", "3,-1"], "mass must be"),
        # an option of the other scene would be ignored and mislabel the file
        ("stacking", ["--masses", "3"], "--masses: sprites and push_switch option, not read by the stacking scene"),
        ("stacking", ["--task", "free"], "--task: sprites option"),
        ("sprites", ["--num-blocks", "3"], "--num-blocks: stacking option, not read by the sprites scene"),
        ("sprites", ["--push", "1"], "--push: push_switch option, not read by the sprites scene"),
        ("push_switch", ["--push", "4"], "num_push must be an int in 0..3"),
        ("push_switch", ["--push", "0", "--switch", "0"], "at least one box or switch"),
        ("push_switch", ["--push", "1,2", "--switch", "0,1,2"], "--push and --switch pair up"),
    ],
)
def test_bad_scene_options_are_one_line_errors(tmp_path, capsys, scene, extra, message):
    out = tmp_path / "bad.h5"
    assert main(["generate", scene, "--episodes", "2", "--steps", "3", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("daft-data: error:") and message in err and "\n" not in err
    assert not out.exists() and not (tmp_path / "bad.h5.parts").exists()  # nothing left to block the next run


def test_sprite_masses_and_frictions_from_the_command_line(tmp_path):
    out = tmp_path / "masses.h5"
    args = ["generate", "sprites", "--task", "free", "--episodes", "3", "--steps", "2", "--image-size", "16"]
    assert main([*args, "--masses", "3,12", "--frictions", "0.3", "--out", str(out)]) == 0
    arrays = read_all(out)
    sprites = arrays["objects"][:, 1:][arrays["valid"][:, 1:]]  # (n, 8); object 0 is the agent
    assert len(sprites) and set(np.unique(sprites[:, 6])) <= {3.0, 12.0} and np.all(sprites[:, 7] == np.float32(0.3))


def test_stacking_with_mixed_block_counts_and_its_recording(tmp_path):
    out = tmp_path / "stacking.h5"
    assert main(["generate", "stacking", "--num-blocks", "1-3", "--episodes", "4", "--steps", "3", "--seed", "2", "--out", str(out)]) == 0
    arrays = read_all(out)
    counts = {int(c) for c in arrays["valid"].sum(1)}
    assert counts <= {1, 2, 3} and len(counts) > 1
    assert arrays["goal_images"].shape == arrays["images"].shape and arrays["goal_positions"].shape[1:] == (3, 3)
    assert arrays["actions"].dtype == np.float32 and arrays["actions"].shape[1:] == (4,)
    recording = tmp_path / "stacking.rrd"
    assert main(["show", str(out), "--episodes", "0:2", "--out", str(recording)]) == 0
    entities = {chunk.entity_path for chunk in RrdReader(recording).stream()}
    assert {"/episode_1/goal", "/episode_1/scene/frame", "/episode_1/scene/masks", "/episode_1/scene/contacts", "/episode_1/attributes/z/0"} <= entities


def test_push_switch_with_the_training_task_mix_and_its_recording(tmp_path):
    out = tmp_path / "push_switch.h5"
    args = ["--push", "1,0,2,0", "--switch", "0,1,0,2", "--episodes", "6", "--steps", "4", "--image-size", "24"]
    assert main(["generate", "push_switch", *args, "--seed", "1", "--out", str(out)]) == 0
    arrays = read_all(out)
    classes = arrays["classes"][:: 5]  # each episode's first frame (4 steps: 5 frames)
    mixes = {(int((c == 1).sum()), int((c == 2).sum())) for c in classes}
    assert mixes <= {(1, 0), (0, 1), (2, 0), (0, 2)} and len(mixes) > 1
    assert arrays["objects"].shape[1:] == (5, 14) and arrays["goals"].shape[1:] == (5, 3)  # padded to 2 + 2
    assert arrays["actions"].shape[1:] == (4,) and arrays["masks"].max() >= 1
    recording = tmp_path / "push_switch.rrd"
    assert main(["show", str(out), "--episodes", "0:2", "--out", str(recording)]) == 0
    assert any(chunk.entity_path == "/episode_1/scene/frame" for chunk in RrdReader(recording).stream())
