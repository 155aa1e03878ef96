"""AIR through ``daft-perception``: fit and resume, validation metrics, encode (Slot Attention's format) and show."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import rerun as rr
import torch
from rerun.chunk import RrdReader

from perception import SlotAttentionAutoEncoder, load_model
from perception.cli import main
from perception.encode import encode_file

from helpers import AIR_MODEL, tiny_fit


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 6-step fit; returns (config path, data path, work dir)."""
    return tiny_fit(tmp_path_factory.mktemp("air_cli"), AIR_MODEL)


def entities(path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts


def test_fit_resumes_and_validates_with_counting_metrics(run, capsys):
    config, _, root = run
    assert torch.load(root / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 6
    main(["fit", "--config", str(config), "--ckpt_path", "last", "--trainer.max_steps", "8"])
    assert torch.load(root / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 8
    main(["validate", "--config", str(config), "--ckpt_path", str(root / "ckpt" / "last.ckpt")])
    printed = capsys.readouterr().out
    for name in ("val/count_acc", "val/position_error", "val/fg_ari", "val/mse", "val/class_acc", "val/tracking"):
        assert name in printed, name


def test_encode_matches_the_slot_attention_format(run, tmp_path):
    _, data, root = run
    out = tmp_path / "air.h5"
    main(["encode", "--ckpt", str(root / "ckpt" / "last.ckpt"), "--data", data, "--out", str(out)])
    reference = SlotAttentionAutoEncoder(resolution=(16, 16), num_slots=4, slot_dim=8, slot_mlp_dim=16, feature_dim=8,
                                         encoder_channels=(8,), encoder_kernel=3, decoder_channels=(8,), decoder_kernel=3)
    sa = encode_file(reference.eval(), data, tmp_path / "sa.h5")
    with h5py.File(out, "r") as f, h5py.File(sa, "r") as g:
        assert set(f) == set(g) and set(f.attrs) == set(g.attrs)
        for key in f:
            assert f[key].dtype == g[key].dtype and f[key].shape[:2] == g[key].shape[:2], key
        n = f["slots"].shape[0]
        assert f["slots"].shape == (n, 4, 3 + 4)  # 3 steps + background; (scale, x, y) + z_what
        assert np.all(np.abs(f["slot_masks"][()].astype(np.float32).sum(1) - 1) <= 3e-3)
        assert f.attrs["model_class"] == "perception.air.model.AIR" and f.attrs["num_slots"] == 4
        assert np.all(f["slots"][:, -1] == 0)  # the background slot


def test_show_records_episodes_and_air_views(run, tmp_path):
    _, data, root = run
    out = tmp_path / "air.rrd"
    main(["show", "--ckpt", str(root / "ckpt" / "last.ckpt"), "--data", data, "--episodes", "0", "--out", str(out)])
    counts = entities(out)
    assert counts["/episode_0/image"] == 9 and counts["/episode_0/slot_0/attention"] == 9
    model = load_model(root / "ckpt" / "last.ckpt")
    image = torch.zeros(3, 16, 16)
    image[:, 2:7, 3:8] = 1.0
    with torch.no_grad():  # one present object, placed by hand, whatever the tiny model learned
        s = model.infer(image[None])
        s = type(s)(**{**vars(s), "z_pres": torch.tensor([[1.0, 0.0, 0.0]]),
                       "z_where": torch.tensor([[[0.4, -0.375, -0.5625], [0.4, 0.0, 0.0], [0.4, 0.0, 0.0]]])})
        frame = model.objects(s)
    rec = rr.RecordingStream("test-air-views")
    rec.save(str(tmp_path / "views.rrd"))
    model.log_extra_views(rec, "frame", image, type(frame)(**{k: v[0] for k, v in vars(frame).items()}))
    rec.flush()
    rec.disconnect()
    counts = entities(tmp_path / "views.rrd")
    assert counts["/frame/boxes"] == 1 and "/frame/slot_0/glimpse" in counts and "/frame/slot_1/glimpse" not in counts
    boxes = next(c for c in RrdReader(str(tmp_path / "views.rrd")).stream() if c.entity_path == "/frame/boxes")
    assert boxes.num_rows == 1
