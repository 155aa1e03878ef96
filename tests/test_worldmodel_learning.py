"""The world model learns: a tiny class template graph is recovered, and the action binding finds its object."""

import lightning as L
import pytest
import torch

from worldmodel import SyntheticWorld
from worldmodel.checkpoint import CORE_KEY
from worldmodel.metrics import graphs_recovery
from worldmodel.synthetic import write_hdf5
from worldmodel.training import ActionBindingLearning, ClassLearning, SymbolicTrajectoryData


def train(module, data, steps):
    trainer = L.Trainer(
        max_steps=steps, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, limit_val_batches=0, gradient_clip_val=1.0,
    )
    trainer.fit(module, data)


@pytest.fixture(scope="module")
def world_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("wm_learning")
    world = SyntheticWorld.sample(4, num_classes=1, num_attributes=3, effect_dim=1)
    single, multi = root / "single.h5", root / "multi.h5"
    write_hdf5(single, world, world.generate(100, 20, 1, seed=0), 0)
    write_hdf5(multi, world, world.generate(100, 20, 2, seed=1), 1)
    return world, single, multi


def test_tiny_class_template_graph_is_recovered(world_files):
    world, single, _ = world_files
    torch.manual_seed(0)
    data = SymbolicTrajectoryData(str(single), window=1, batch_size=256, val_fraction=0.0)
    # every edge learned, self edges too (the paper's setting): kept self edges would score as extra where the truth has none
    step1 = ClassLearning(data.data_spec, mlp_hidden=32, gru_hidden=32, sparsity_warmup=200, lr=5e-3, residual=False,
                          self_edges=False)
    start = graphs_recovery(step1.graphs(), world.graphs())["class0"]["shd"]
    train(step1, data, steps=400)
    learned = graphs_recovery(step1.graphs(), world.graphs())["class0"]
    assert start >= 6  # the dense start is far from the truth
    # within 400 steps every one of the 15 possible edges is right (seeds 0, 1 and 2 recovered it exactly at sparsity 0.015)
    assert learned["shd"] == 0, (step1.graphs().class_templates[0].edges(), world.graphs().class_templates[0].edges())


def test_action_binding_finds_the_moved_object(world_files, tmp_path):
    _, single, multi = world_files
    torch.manual_seed(0)
    data = SymbolicTrajectoryData(str(single), window=1, batch_size=256, val_fraction=0.0)
    step1 = ClassLearning(data.data_spec, mlp_hidden=32, gru_hidden=32, lr=5e-3)
    train(step1, data, steps=100)
    ckpt = tmp_path / "step1.ckpt"
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, ckpt)
    data2 = SymbolicTrajectoryData(str(multi), window=1, eval_window=5, batch_size=256, val_fraction=0.2)
    step2 = ActionBindingLearning(data2.data_spec, str(ckpt), lr=3e-3)
    train(step2, data2, steps=300)
    batch = next(iter(data2.val_dataloader()))  # held-out episodes
    step2.eval()
    with torch.no_grad():
        _, _, _, out = step2.prediction_losses(batch)
    accuracy = (out.alpha.argmax(-1) == batch.action_targets).float().mean().item()
    assert accuracy > 0.85  # two objects: chance is 0.5
