"""``daft-worldmodel show`` writes class template graphs, the action binding and (step 2.2) the interaction graphs
and theta to a Rerun recording."""

import h5py
import numpy as np
import torch
from rerun.chunk import RrdReader

from worldmodel import SyntheticWorld
from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY
from worldmodel.cli import main
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.synthetic import write_hdf5
from worldmodel.training import ClassLearning, SymbolicTrajectoryData
from worldmodel.views.show import changing_attributes

from helpers import assert_refused


def test_show_writes_graphs_frames_and_binding(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")  # for not spawning a viewer: the file asked for is written anyway
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    data = tmp_path / "multi.h5"
    write_hdf5(data, world, world.generate(3, 6, (2, 3), seed=0), 0)
    module = ClassLearning(SymbolicTrajectoryData(str(data), window=2).data_spec, mlp_hidden=8, gru_hidden=8)
    ckpt = tmp_path / "model.ckpt"
    torch.save({CORE_KEY: module.core_config, "state_dict": module.state_dict()}, ckpt)
    out = tmp_path / "graphs.rrd"
    main(["show", "--ckpt", str(ckpt), "--data", str(data), "--episodes", "0:2", "--out", str(out)])
    paths = {}
    for chunk in RrdReader(str(out)).stream():
        paths.setdefault(str(chunk.entity_path), set()).update(chunk.timeline_names)
    assert {"/graphs/class0", "/graphs/class1"} <= set(paths)
    for e in (0, 1):
        assert "step" in paths[f"/episodes/{e}/frame"] and "step" in paths[f"/episodes/{e}/alpha/object0"]
        assert "step" in paths[f"/episodes/{e}/attributes/px/object0"]  # the true values and the 1-step predictions
        assert "step" in paths[f"/episodes/{e}/attributes/px/object0_predicted"]
    assert not any(path.startswith("/episodes/2") for path in paths)


def test_attributes_constant_for_every_object_get_no_plot():
    objects = torch.zeros(4, 2, 3)  # (T, K, S): attribute 0 moves, 1 differs between the objects but stays, 2 is 0
    objects[:, 0, 0] = torch.arange(4.0)
    objects[:, 1, 1] = 5.0
    valid = torch.ones(4, 2, dtype=torch.bool)
    assert changing_attributes(objects, valid, ("a", "b", "c")) == [0]
    valid[:, 0] = False
    assert changing_attributes(objects, valid, ("a", "b", "c")) == []


def test_show_adds_patterns_interactions_and_theta_of_a_step22_model(tmp_path):
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3, theta=True, interactions=True)
    data = tmp_path / "multi.h5"
    write_hdf5(data, world, world.generate(2, 5, (2, 3), seed=0), 0)
    spec = SymbolicTrajectoryData(str(data), window=2).data_spec
    config = {"spec": spec, "mlp_hidden": 8, "gru_hidden": 8, "encoder_hidden": 8, "encoder_gru_hidden": 8, "theta_hidden": 8}
    core = InteractionWorldModel(**config)
    ckpt = tmp_path / "step22.ckpt"
    torch.save({CORE_KEY: config, CORE_CLASS_KEY: "InteractionWorldModel",
                "state_dict": {f"core.{k}": v for k, v in core.state_dict().items()}}, ckpt)
    out = tmp_path / "graphs.rrd"
    main(["show", "--ckpt", str(ckpt), "--data", str(data), "--episodes", "1", "--out", str(out)])
    paths = {}
    for chunk in RrdReader(str(out)).stream():
        paths.setdefault(str(chunk.entity_path), set()).update(chunk.timeline_names)
    assert {"/patterns/class0_to_class1", "/patterns/class1_to_class1", "/episodes/1/theta"} <= set(paths)
    assert "step" in paths["/episodes/1/interactions"]


def test_show_in_pixel_mode_adds_the_slot_masks(tmp_path, capfd):
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=3)
    data = tmp_path / "slots.h5"
    write_hdf5(data, world, world.generate(2, 5, (2, 3), seed=0), 0)
    with h5py.File(data, "a") as f:  # what `daft-perception encode` adds: 4 slots of 8 numbers
        n = f["images"].shape[0]
        rng = np.random.default_rng(0)
        f["slots"] = rng.normal(size=(n, 4, 8)).astype(np.float32)
        f["slot_classes"] = np.tile([0, 1, -1, 1], (n, 1))
        f["matched_objects"] = np.tile([0, 1, -1, 2], (n, 1))
        f["slot_masks"] = rng.integers(0, 255, size=(n, 4, 16, 16), dtype=np.uint8)
    spec = SymbolicTrajectoryData(str(data), window=2, features_key="slots", attribute_dim=4).data_spec
    module = ClassLearning(spec, mlp_hidden=8, gru_hidden=8)
    ckpt = tmp_path / "model.ckpt"
    torch.save({CORE_KEY: module.core_config, "state_dict": module.state_dict()}, ckpt)
    out = tmp_path / "pixels.rrd"
    assert_refused(main, ["show", "--ckpt", str(ckpt), "--data", str(data), "--out", str(out)], capfd,
                   inputs=[ckpt, data, out], match="trained on per-object features; name them with --features-key")
    main(["show", "--ckpt", str(ckpt), "--data", str(data), "--out", str(out), "--features-key", "slots"])
    paths = {}
    for chunk in RrdReader(str(out)).stream():
        paths.setdefault(str(chunk.entity_path), set()).update(chunk.timeline_names)
    assert "step" in paths["/episodes/0/slots"] and "step" in paths["/episodes/0/frame"]
    assert "/episodes/0/alpha/object3" in paths and "/episodes/0/alpha/object2" not in paths  # slot 2 is empty
