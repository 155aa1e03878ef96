"""Pixel mode of the sprite tasks: objects read from a perception model's slots (``control.sprites_pixel``)."""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from einops import rearrange

import data  # noqa: F401  registers the scenes
from control.cli import main
from control.sprite_envs import RealSprites
from control.sprites_pixel import PixelSprites, read_slots
from data.datasets.generate import GenerationSettings, generate_dataset
from data.envs.sprites_physics import SHAPE_NAMES
from perception.outputs import ObjectsOutput

from helpers import assert_refused, tiny_fit

SLOTS = 10


class TruthSegmenter(torch.nn.Module):
    """A perfect perception stand-in: slot k is object k of the scene's true mask, the last slot the background,
    with the true shape as its class. It reads the masks the scene last drew (``scene.info``)."""

    def __init__(self, scenes: list) -> None:
        super().__init__()
        self.scenes, self.image_shape = scenes, (3, 32, 32)

    def forward(self, frames: torch.Tensor) -> ObjectsOutput:
        n = len(frames)
        masks = torch.stack([torch.from_numpy(s._truth["masks"]).long() for s in self.scenes[:n]])  # (N, h, w)
        ids = torch.where(masks == 0, SLOTS, masks) - 1  # background -> the last slot
        onehot = rearrange(F.one_hot(ids, SLOTS).float(), "n h w k -> n k 1 h w")
        logits = torch.full((n, SLOTS, len(SHAPE_NAMES) + 1), -9.0)
        logits[..., -1] = 9.0
        for i, scene in enumerate(self.scenes[:n]):
            for k, shape in enumerate(scene._truth["classes"]):
                logits[i, k, shape], logits[i, k, -1] = 9.0, -9.0
        zeros = torch.zeros(n, SLOTS, 3, *frames.shape[-2:])
        return ObjectsOutput(frames, onehot, zeros, torch.zeros(n, SLOTS, 4), logits)


def _remember_truth(scenes: list) -> None:
    for scene in scenes:
        reset, step = scene.reset, scene.step

        def keep(result, scene=scene):
            scene._truth = result[-1]
            return result

        scene.reset = lambda *a, _r=reset, _k=keep, **k: _k(_r(*a, **k))
        scene.step = lambda *a, _s=step, _k=keep, **k: _k(_s(*a, **k))


def test_with_a_perfect_segmenter_the_pixel_scenes_see_what_the_simulator_holds():
    real = RealSprites("object_goal", "test", 4, seed=3, image_size=32)
    pixel = PixelSprites.__new__(PixelSprites)  # the same scenes and seeds, seen through the segmenter
    RealSprites.__init__(pixel, "object_goal", "test", 4, 3, image_size=32)
    _remember_truth(pixel.envs)
    pixel.model, pixel.resize, pixel._previous = TruthSegmenter(pixel.envs), "nearest-exact", [None] * 4
    truth, seen = real.reset(), pixel.reset()
    for step in range(6):
        for i in range(4):
            m = int(truth.valid[i].sum())
            assert int(seen.valid[i].sum()) == m
            # the agent first, the others in any order: pair them by position
            assert torch.allclose(seen.objects[i, 0, :2], truth.objects[i, 0, :2], atol=1.5 / 32)
            dist = torch.cdist(seen.objects[i, 1:m, :2], truth.objects[i, 1:m, :2])
            pair = dist.argmin(-1)
            assert (dist.min(-1).values < 1.5 / 32).all()
            assert (seen.objects[i, 1:m, 5] == truth.objects[i, 1:m, 5][pair]).all()  # colour
            assert (seen.classes[i, 1:m] == truth.classes[i, 1:m][pair]).all()  # shape
            if step:  # a velocity once a previous frame exists
                assert torch.allclose(seen.objects[i, 0, 2:4], truth.objects[i, 0, 2:4], atol=2.5 / 32)
        actions = torch.tensor([0, 1, 2, 3])
        truth, seen = real.step(actions).observation, pixel.step(actions).observation


def test_read_slots_refuses_a_model_of_other_classes():
    class TwoClasses(torch.nn.Module):
        def forward(self, frames):
            n = len(frames)
            return ObjectsOutput(frames, torch.ones(n, 2, 1, 8, 8) / 2, torch.zeros(n, 2, 3, 8, 8),
                                 torch.zeros(n, 2, 4), torch.zeros(n, 2, 3))

    with pytest.raises(ValueError, match="is it a sprite checkpoint"):
        read_slots(TwoClasses(), torch.zeros(1, 3, 8, 8))


def test_sprites_eval_in_pixel_mode_runs_end_to_end_and_refuses_bad_input(tmp_path, capfd):
    frames = tmp_path / "sprites.h5"
    generate_dataset(GenerationSettings("daft/Sprites-v0", {"task": "object_goal", "image_size": 16,
                                                            "max_steps": 6}, 4, 6, 0), frames)
    model = {"class_path": "perception.SlotAttentionAutoEncoder",
             "init_args": {"resolution": [16, 16], "num_slots": 5, "slot_dim": 16, "slot_mlp_dim": 32,
                           "feature_dim": 16, "encoder_channels": [16, 16], "encoder_kernel": 3,
                           "decoder_channels": [16], "decoder_kernel": 3, "warmup_steps": 5,
                           "num_classes": len(SHAPE_NAMES), "classifier_hidden": 16}}
    tiny_fit(tmp_path, model, "--data.train_path", str(frames), "--data.test_path", str(frames))
    perception = tmp_path / "ckpt" / "last.ckpt"
    run = tmp_path / "run"
    assert main(["sprites", "train", "--task", "object_goal", "--model", "real", "--real-steps", "64", "--envs", "4",
                 "--eval-episodes", "2", "--out", str(run)]) == 0
    capfd.readouterr()
    assert main(["sprites", "eval", "--policy", str(run), "--episodes", "2", "--split", "test", "--mode", "pixel",
                 "--perception", str(perception), "--check-data", str(frames)]) == 0
    printed = capfd.readouterr().out
    assert "slot read-out against" in printed and "object_goal test: success" in printed

    rows = json.loads((run / "eval.json").read_text())
    assert rows[-1]["mode"] == "pixel" and rows[-1]["episodes"] == 2
    assert np.isfinite(rows[-1]["readout"]["position_error"])
    trained = tmp_path / "pixel_run"  # model-free PPO on the scenes seen through the slots
    assert main(["sprites", "train", "--task", "object_goal", "--model", "real", "--real-steps", "64", "--envs", "4",
                 "--eval-episodes", "2", "--mode", "pixel", "--perception", str(perception), "--check-data",
                 str(frames), "--out", str(trained)]) == 0
    results = json.loads((trained / "results.json").read_text())
    assert results["settings"]["perception"] == str(perception) and results["readout"]["episodes"] == 4
    assert results["real_steps"] >= 64 and results["curve"]
    pixel = ["sprites", "eval", "--policy", str(run), "--episodes", "2", "--mode", "pixel"]
    assert_refused(main, pixel, capfd, match="needs --perception", inputs=[run / "eval.json"])
    assert_refused(main, [*pixel, "--perception", "control/checkpoints/stacking_daft.ckpt"], capfd,
                   match="not a Lightning checkpoint of a perception model", inputs=[run / "eval.json"])
    assert_refused(main, ["sprites", "eval", "--policy", str(run), "--perception", str(perception)], capfd,
                   match="for --mode pixel", inputs=[run / "eval.json"])
    assert_refused(main, [*pixel, "--perception", str(perception), "--adapt", "3"], capfd, match="read the simulator",
                   inputs=[run / "eval.json"])
    stacking = tmp_path / "stacking.h5"
    generate_dataset(GenerationSettings("daft/Stacking-v0", {"num_blocks": 2, "image_size": 16, "max_steps": 2}, 1, 2, 0),
                     stacking)
    assert_refused(main, [*pixel, "--perception", str(perception), "--check-data", str(stacking)], capfd,
                   match="not a sprite trajectory file", inputs=[run / "eval.json"])
