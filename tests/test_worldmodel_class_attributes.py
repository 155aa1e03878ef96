"""Classes with their own attribute lists: class templates over each class's attributes only."""

import pytest
import torch

from worldmodel import DataSpec
from worldmodel.nn.baselines import GNNWorldModel
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.model import FactoredWorldModel
from worldmodel.training.modules import ClassLearning

NAMES = ("x", "vx", "angle")
PER_CLASS = (("x", "vx"), ("x", "angle"))  # a "box" has a velocity, a "switch" an angle


def make_spec(per_class=PER_CLASS) -> dict:
    return DataSpec(NAMES, ("box", "switch"), 1, "continuous", 2, [0.0] * 3, [1.0] * 3, 0.0, 1.0, per_class).to_dict()


def test_spec_round_trip_and_refusals():
    spec = DataSpec.from_dict(make_spec())
    assert spec.class_attributes == PER_CLASS and DataSpec.from_dict(spec.to_dict()) == spec
    assert spec.presence().tolist() == [[True, True, False], [True, False, True]]
    assert DataSpec.from_dict(make_spec(())).presence().all()  # one list for every class
    with pytest.raises(ValueError, match="one list per class"):
        DataSpec.from_dict(make_spec((("x",),)))
    with pytest.raises(ValueError, match="must name some of"):
        DataSpec.from_dict(make_spec((("x", "mass"), ("x",))))


def test_templates_have_no_edges_of_absent_attributes_and_padding_is_copied():
    torch.manual_seed(0)
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, binding_hidden=8, key_dim=4).eval()
    graphs = core.graphs().class_templates
    box, switch = graphs
    assert not box.state[2].any() and not box.state[:, 2].any() and not box.action[2] and not box.reward_state[2]
    assert not switch.state[1].any() and not switch.state[:, 1].any() and not switch.action[1]
    assert box.state[0, 1] and switch.state[2, 0]  # present attributes start with every edge (init logit 2)
    assert core.masks.l1() < core.masks.state.logits.numel() + 3 * 6 + 2  # the blocked entries are not penalised
    classes = torch.tensor([[0, 1]])
    states = torch.tensor([[[[1.0], [2.0], [0.0]], [[3.0], [0.0], [0.4]]]])  # (1, K=2, n=3, 1), padding 0
    out = core.unroll(states[:, None].expand(1, 2, 2, 3, 1), classes, torch.ones(1, 2, dtype=torch.bool),
                      torch.randn(1, 1, 2))
    assert out.states[0, 0, 0, 2] == 0.0 and out.states[0, 0, 1, 1] == 0.0  # padding stays padding


def test_interaction_patterns_and_baselines_respect_the_lists():
    torch.manual_seed(0)
    model = InteractionWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, binding_hidden=8, key_dim=4)
    hard = model.patterns.hard()  # (receiver class, sender class, receiver attribute, sender attribute)
    assert not hard[0, 1, :, 1].any() and not hard[0, 1, 2].any() and hard[0, 1, 1, 2]
    gnn = GNNWorldModel(make_spec(), hidden=8)
    states = torch.randn(1, 2, 3, 1)
    states[0, 0, 2] = states[0, 1, 1] = 0.0
    out = gnn.unroll(states[:, None].expand(1, 2, 2, 3, 1), torch.tensor([[0, 1]]), torch.ones(1, 2, dtype=torch.bool),
                     torch.randn(1, 1, 2))
    assert out.states[0, 0, 0, 2] == 0.0 and out.states[0, 0, 1, 1] == 0.0


def test_the_loss_does_not_score_an_absent_attribute():
    module = ClassLearning(make_spec(), mlp_hidden=8, gru_hidden=8)
    classes = torch.tensor([[0, 1]])
    states = torch.zeros(1, 2, 2, 3, 1)
    predicted = torch.zeros(1, 1, 2, 3, 1)
    base = module.state_terms(predicted, states, classes)
    predicted[0, 0, 0, 2] = predicted[0, 0, 1, 1] = 100.0  # wrong only where the class has no attribute
    assert torch.equal(module.state_terms(predicted, states, classes), base)
    predicted[0, 0, 0, 1] = 100.0  # the box's velocity counts
    assert (module.state_terms(predicted, states, classes) > base).any()


def test_a_push_switch_file_gives_each_class_its_chosen_attributes(tmp_path):
    from data.datasets import GenerationSettings, generate_dataset
    from worldmodel.training.datamodule import SymbolicTrajectoryData

    options = {"num_push": 1, "num_switch": 1, "image_size": 16, "max_steps": 6}
    path = generate_dataset(GenerationSettings("daft/PushSwitch-v0", options, 3, 6, 0), tmp_path / "ps.h5",
                            progress=False)
    data = SymbolicTrajectoryData(str(path), attributes=["x", "y", "vx", "angle", "gap"], window=1, batch_size=4)
    spec = DataSpec.from_dict(data.data_spec)
    assert spec.class_names == ("effector", "box", "switch")
    assert spec.class_attributes == (("x", "y", "vx", "gap"), ("x", "y", "vx"), ("x", "y", "angle"))
    assert spec.state_std[3] > 0.1  # the angle's spread is the switches', not diluted by the others' zeros
