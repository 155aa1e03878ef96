"""The GNN and MLP baselines: shapes, the object slots they accept, learning, and loading for rollouts."""

import lightning as L
import pytest
import torch

from worldmodel import DAFTWorldModel, DataSpec, SyntheticWorld
from worldmodel.nn.baselines import GNNWorldModel, MLPWorldModel
from worldmodel.synthetic import write_hdf5
from worldmodel.training import SymbolicTrajectoryData
from worldmodel.training.modules import BaselineLearning

N_ATTR = 3


def make_spec() -> dict:
    names = tuple(f"a{i}" for i in range(N_ATTR))
    return DataSpec(names, ("c0", "c1"), 1, "continuous", 2, [0.0] * N_ATTR, [1.0] * N_ATTR, 0.0, 1.0).to_dict()


@pytest.mark.parametrize("core", [GNNWorldModel(make_spec(), hidden=16), MLPWorldModel(make_spec(), max_objects=3, hidden=16)])
def test_unroll_shapes_padding_and_batch_independence(core):
    torch.manual_seed(0)
    B, T, K = 3, 4, 3
    classes = torch.tensor([[0, 1, -1], [1, 0, 0], [0, -1, -1]])
    valid = classes >= 0
    states = torch.randn(B, T + 1, K, N_ATTR, 1) * valid[:, None, :, None, None]
    actions = torch.randn(B, T, 2)
    out = core.eval().unroll(states, classes, valid, actions)
    assert out.states.shape == (B, T, K, N_ATTR, 1) and out.rewards.shape == (B, T)
    assert (out.states[0, :, 2] == 0).all() and torch.equal(out.alpha, valid[:, None].expand(B, T, K).float())
    alone = core.unroll(states[1:2], classes[1:2], valid[1:2], actions[1:2])
    assert torch.allclose(alone.states[0], out.states[1], atol=1e-6)  # a scene depends on that scene only
    assert core.graphs().class_templates == () and core.graphs().interaction_patterns == ()  # no graphs


def test_the_gnn_takes_any_object_count_and_the_mlp_refuses_more_than_its_slots():
    torch.manual_seed(0)
    classes = torch.zeros(2, 6, dtype=torch.long)
    states, actions = torch.randn(2, 1, 6, N_ATTR, 1), torch.randn(2, 3, 2)
    out = GNNWorldModel(make_spec(), hidden=16).unroll(states, classes, classes >= 0, actions, teacher_forcing=False)
    assert out.states.shape == (2, 3, 6, N_ATTR, 1)
    with pytest.raises(ValueError, match="has 4 object slots, the scene has 6"):
        MLPWorldModel(make_spec(), max_objects=4, hidden=16).unroll(states, classes, classes >= 0, actions, False)


def test_every_object_reaches_every_other_in_the_gnn():
    torch.manual_seed(0)
    core = GNNWorldModel(make_spec(), hidden=16).eval()
    classes, actions = torch.tensor([[0, 1]]), torch.zeros(1, 1, 2)
    states = torch.randn(1, 2, 2, N_ATTR, 1)
    moved = states.clone()
    moved[:, :, 1] += 1.0
    first = core.unroll(states, classes, classes >= 0, actions).states[:, :, 0]
    assert not torch.allclose(first, core.unroll(moved, classes, classes >= 0, actions).states[:, :, 0])


def test_a_baseline_learns_and_loads_for_rollouts(tmp_path):
    torch.manual_seed(0)
    world = SyntheticWorld.sample(0, num_classes=2, num_attributes=N_ATTR)
    path = tmp_path / "multi.h5"
    write_hdf5(path, world, world.generate(40, 10, (2, 3), seed=1, max_objects=3), 1)
    data = SymbolicTrajectoryData(str(path), window=1, batch_size=64, val_fraction=0.2)
    module = BaselineLearning(data.data_spec, "gnn", hidden=32, lr=3e-3)
    trainer = L.Trainer(max_steps=150, logger=False, enable_progress_bar=False, enable_model_summary=False,
                        default_root_dir=tmp_path, limit_val_batches=1)
    before = trainer.validate(module, data, verbose=False)[0]["val/state_mse"]
    trainer.fit(module, data)
    after = trainer.validate(module, data, verbose=False)[0]
    assert after["val/state_mse"] < 0.6 * before and "val/binding_acc" not in after
    trainer.save_checkpoint(tmp_path / "gnn.ckpt")
    model = DAFTWorldModel.load(tmp_path / "gnn.ckpt")
    assert isinstance(model.core, GNNWorldModel) and not model.has_interactions
    states, rewards = model.rollout(torch.zeros(3, N_ATTR), torch.tensor([0, 1, 0]), torch.zeros(5, 4, 4))
    assert states.shape == (5, 4, 3, N_ATTR) and rewards.shape == (5, 4)
    with pytest.raises(ValueError, match="architecture must be one of"):
        BaselineLearning(data.data_spec, "transformer")
