"""``daft-data info`` and ``show`` on a toy dataset (bad input: tests/test_refusals_data.py)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from rerun.chunk import RrdReader

from data.cli import main
from data.datasets import GenerationSettings, generate_dataset
from data.datasets.rerun_view import node_positions, varying_attributes


@pytest.fixture(scope="module")
def toy_file(tmp_path_factory):
    settings = GenerationSettings("toy_scene:Toy-v0", {"max_steps": 12, "num_objects": 3}, 3, 10, 0)
    return generate_dataset(settings, tmp_path_factory.mktemp("cli") / "toy.h5", progress=False)


def entity_rows(path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def test_info_summarises(toy_file, capsys):
    assert main(["info", str(toy_file)]) == 0
    out = capsys.readouterr().out
    assert "episodes    3" in out and "toy_scene:Toy-v0" in out
    assert "images          uint8    [" in out and "16, 16, 3]" in out


def test_show_writes_frames_masks_attributes_and_contact_graphs(toy_file, tmp_path, capsys):
    out = tmp_path / "toy.rrd"
    assert main(["show", str(toy_file), "--episodes", "1:3", "--out", str(out)]) == 0
    assert f"rerun {out}" in capsys.readouterr().out
    rows = entity_rows(out)
    frames = rows["/episode_1/scene/frame"]
    assert frames == rows["/episode_1/scene/masks"] == rows["/episode_1/scene/objects"] == rows["/episode_1/scene/contacts"] >= 2
    assert "/episode_0/scene/frame" not in rows and "/episode_2/scene/frame" in rows
    assert rows["/episode_2/attributes/y/2"] == rows["/episode_2/scene/frame"] + 1  # the values and the series style
    assert rows["/episode_1/step/reward"] == frames - 1
    assert rows["/episode_1/scene"] == rows["/episode_1/objects"] == 1  # the static object names and table
    assert [entry.kind for entry in RrdReader(out).blueprints()] == ["blueprint"]


def test_graph_nodes_sit_on_the_objects(toy_file):
    with h5py.File(toy_file, "r") as f:
        ep = {k: f[k][: f["episode_ends"][0]] for k in ("masks", "objects", "valid")}
    places = node_positions(ep, ["x", "y"])  # (T, K, 2) pixels
    side = 3  # the toy's squares: x, y is the top-left pixel
    whole = np.stack([(ep["masks"] == k + 1).sum((1, 2)) == side**2 for k in range(3)], 1) & ep["valid"]  # unoccluded
    assert whole.sum() > 10
    np.testing.assert_allclose(places[whole], ep["objects"][whole] + side / 2)
    symbolic = node_positions({"objects": ep["objects"], "valid": ep["valid"]}, ["x", "y"])
    assert np.isfinite(symbolic[ep["valid"]]).all() and 0 <= symbolic[ep["valid"]].min() and symbolic[ep["valid"]].max() <= 64


def test_only_changing_attributes_get_plots():
    objects = np.zeros((4, 2, 3), np.float32)
    objects[:, 0, 0] = np.arange(4)  # x of object 0 moves
    objects[:, :, 2] = [5.0, 7.0]  # mass, constant per object
    objects[3, 1, 1] = 9.0  # y of object 1 jumps, but object 1 is gone by then
    valid = np.ones((4, 2), bool)
    valid[3, 1] = False
    assert varying_attributes({"objects": objects, "valid": valid}, ["x", "y", "mass"]) == ["x"]
