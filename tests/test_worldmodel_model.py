"""Masked factored dynamics, action binding and rollouts of the world model."""

import pytest
import torch

from worldmodel import DAFTWorldModel, DataSpec
from worldmodel.nn.model import FactoredWorldModel

N_ATTR, N_CLASS = 4, 2


def make_spec(kind: str = "continuous", size: int = 3) -> dict:
    return DataSpec(
        tuple(f"a{i}" for i in range(N_ATTR)), ("c0", "c1"), 1, kind, size, [0.5] * N_ATTR, [2.0] * N_ATTR, 0.1, 3.0
    ).to_dict()


@pytest.fixture
def core() -> FactoredWorldModel:
    torch.manual_seed(0)
    return FactoredWorldModel(make_spec(), mlp_hidden=16, gru_hidden=16, binding_hidden=16, key_dim=8).eval()


def one_step(core, states, classes, actions):
    B, K = classes.shape
    valid = torch.ones(B, 2, K, dtype=torch.bool)
    return core.unroll(states[:, None].expand(B, 2, K, N_ATTR, 1), classes, valid, actions[:, None], True)


def test_an_attribute_sees_only_its_parents(core):
    with torch.no_grad():
        core.masks.state.logits.fill_(-5.0)
        core.masks.state.logits[0, 1, 2] = 5.0  # class 0: a2 -> a1 only
        core.masks.action.logits.fill_(-5.0)
        core.masks.reward_state.logits.fill_(-5.0)
        core.masks.reward_action.logits.fill_(-5.0)
        core.masks.reward_state.logits[0, 3] = 5.0  # class 0: a3 -> reward only
    classes = torch.zeros(8, 3, dtype=torch.long)
    states, actions = torch.randn(8, 3, N_ATTR, 1), torch.randn(8, 3)
    base = one_step(core, states, classes, actions)
    for source in range(N_ATTR):
        perturbed = states.clone()
        perturbed[:, :, source] += 3.0
        out = one_step(core, perturbed, classes, actions)
        changed = (out.states - base.states).abs().amax((0, 1, 2, 4)) > 1e-6  # (n,) per target attribute
        assert changed.tolist() == [False, source == 2, False, False], source
        assert torch.allclose(out.rewards, base.rewards) == (source != 3)
    out = one_step(core, states, classes, actions + 5.0)
    assert torch.allclose(out.states, base.states) and torch.allclose(out.rewards, base.rewards)  # no action edge
    other = one_step(core, states, torch.ones_like(classes), actions)  # class 1 keeps its dense masks
    assert not torch.allclose(other.states, base.states)


def test_residual_output_adds_the_change_through_the_self_edge():
    torch.manual_seed(0)
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, residual=True).eval()
    with torch.no_grad():
        core.masks.state.logits.fill_(-5.0)
        core.masks.state.logits[0, 0, 0] = 5.0  # class 0: a0 -> a0, no other self edge
        core.masks.state.logits[0, 1, 2] = 5.0  # a2 -> a1
        last = core.dynamics.decode[-1]
        last.weight.zero_()
        last.bias.zero_()  # the predicted change is zero
    classes = torch.zeros(4, 3, dtype=torch.long)
    states, actions = torch.randn(4, 3, N_ATTR, 1), torch.randn(4, 3)
    out = one_step(core, states, classes, actions).states[:, 0]  # (B, K, n, 1)
    assert torch.equal(out[:, :, 0], states[:, :, 0])  # kept through its self edge
    assert torch.equal(out[:, :, 1:], torch.zeros_like(out[:, :, 1:]))  # no self edge: no own value either
    torch.manual_seed(0)
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, residual=True).eval()
    with torch.no_grad():
        core.masks.state.logits.fill_(-5.0)
    perturbed = states.clone()
    perturbed[:, :, 0] += 3.0
    assert torch.equal(one_step(core, perturbed, classes, actions).states, one_step(core, states, classes, actions).states)


def test_kept_self_edges_stay_on_outside_the_sparsity_penalty_and_keep_each_value():
    torch.manual_seed(0)
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, residual=True, self_edges=True).train()
    plain = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8)
    with torch.no_grad():
        core.masks.state.logits.fill_(0.0)
        plain.masks.state.logits.fill_(0.0)
    assert core.masks.state.l1() == 0.5 * N_CLASS * (N_ATTR**2 - N_ATTR)  # the kept diagonal is not penalised
    assert plain.masks.state.l1() == 0.5 * N_CLASS * N_ATTR**2
    with torch.no_grad():
        core.masks.state.logits.fill_(-20.0)  # every learned edge off
        last = core.dynamics.decode[-1]
        last.weight.zero_()
        last.bias.zero_()  # the predicted change is zero
    eye = torch.eye(N_ATTR).expand(N_CLASS, N_ATTR, N_ATTR)
    assert torch.equal(core.masks.state.hard(), eye) and torch.equal(core.masks.state.probs().round(), eye)
    sample = core.masks.state(4)  # (4, k, n, n) a training draw
    assert (torch.diagonal(sample, dim1=-2, dim2=-1) == 1).all() and sample[..., ~torch.eye(N_ATTR, dtype=torch.bool)].max() < 1e-3
    graph = core.graphs().class_templates[0]
    assert graph.state.tolist() == torch.eye(N_ATTR, dtype=torch.bool).tolist()
    classes = torch.zeros(4, 3, dtype=torch.long)
    states, actions = torch.randn(4, 3, N_ATTR, 1), torch.randn(4, 3)
    assert torch.equal(one_step(core.eval(), states, classes, actions).states[:, 0], states)
    assert "masks.state.kept" not in core.state_dict()  # set again by the constructor option, not loaded


def test_objects_do_not_see_each_other_without_interactions(core):
    classes = torch.tensor([[0, 1, 0]])
    states, actions = torch.randn(1, 3, N_ATTR, 1), torch.randn(1, 3)
    base = one_step(core, states, classes, actions)
    perturbed = states.clone()
    perturbed[:, 1] += 2.0
    out = one_step(core, perturbed, classes, actions)
    assert torch.allclose(out.states[:, :, [0, 2]], base.states[:, :, [0, 2]])
    assert not torch.allclose(out.states[:, :, 1], base.states[:, :, 1])


def test_action_binding_sums_to_one_over_valid_objects(core):
    core.binding_enabled.fill_(True)
    states = torch.randn(5, 4, N_ATTR, 1)
    onehot = torch.nn.functional.one_hot(torch.zeros(5, 4, dtype=torch.long), N_CLASS).float()
    valid = torch.tensor([[True, True, False, True]] * 5)
    alpha, bound = core.bind(states, onehot, valid, torch.randn(5, 3))
    assert alpha.shape == (5, 4) and bound.shape == (5, 4, 3)
    assert torch.allclose(alpha.sum(-1), torch.ones(5)) and (alpha[:, 2] == 0).all()
    assert (bound[:, 2] == 0).all()


def test_rollout_shapes_units_and_batch_independence(core):
    model = DAFTWorldModel(core)
    B, H, K = 6, 5, 3
    start = torch.randn(K, N_ATTR)
    classes = torch.tensor([0, 1, -1])
    actions = torch.randn(B, H, 3)
    states, rewards = model.rollout(start, classes, actions)
    assert states.shape == (B, H, K, N_ATTR) and rewards.shape == (B, H)
    assert states.dtype == torch.float32 and (states[:, :, 2] == 0).all()  # the empty slot stays empty
    for b in (0, 4):
        alone_states, alone_rewards = model.rollout(start, classes, actions[b : b + 1])
        assert torch.allclose(alone_states[0], states[b], atol=1e-5)
        assert torch.allclose(alone_rewards[0], rewards[b], atol=1e-5)
    assert not torch.allclose(states[0], states[1])  # different actions, different futures


def test_rollout_with_discrete_actions_and_many_objects():
    model = DAFTWorldModel(FactoredWorldModel(make_spec("discrete", 4), mlp_hidden=8, gru_hidden=8))
    classes = torch.randint(0, N_CLASS, (16,))
    states, rewards = model.rollout(torch.randn(16, N_ATTR), classes, torch.randint(0, 4, (32, 7)))
    assert states.shape == (32, 7, 16, N_ATTR) and rewards.shape == (32, 7)
    with pytest.raises(ValueError, match="out of range"):
        model.rollout(torch.randn(16, N_ATTR), classes, torch.full((2, 3), 4))
    with pytest.raises(ValueError, match="class id out of range"):
        model.rollout(torch.randn(16, N_ATTR), torch.full((16,), 2), torch.zeros(2, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="states must be"):
        model.rollout(torch.randn(16, N_ATTR + 1), classes, torch.zeros(2, 3, dtype=torch.long))


def test_spec_rejects_bad_options():
    with pytest.raises(ValueError, match="action_kind must be one of"):
        DataSpec(("a",), ("c",), 1, "hybrid", 2, [0.0], [1.0], 0.0, 1.0)
    with pytest.raises(ValueError, match="entries"):
        DataSpec(("a", "b"), ("c",), 1, "discrete", 2, [0.0], [1.0], 0.0, 1.0)


def test_recurrent_predictors_carry_a_memory():
    torch.manual_seed(0)
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, recurrent=True).eval()
    states = torch.randn(1, 1, 2, N_ATTR, 1).expand(1, 4, 2, N_ATTR, 1)  # the same frame four times
    actions = torch.zeros(1, 3, 3)
    out = core.unroll(states, torch.tensor([[0, 1]]), torch.ones(1, 2, dtype=torch.bool), actions)
    assert not torch.allclose(out.states[:, 0], out.states[:, 1])  # same input, different memory
    markov = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8).eval()
    out = markov.unroll(states, torch.tensor([[0, 1]]), torch.ones(1, 2, dtype=torch.bool), actions)
    assert torch.allclose(out.states[:, 0], out.states[:, 1])


def _closed_loop_models():
    from worldmodel.nn.baselines import GNNWorldModel
    from worldmodel.nn.interaction_model import InteractionWorldModel

    torch.manual_seed(0)
    sizes = {"mlp_hidden": 8, "gru_hidden": 8}
    return {
        "recurrent factored": FactoredWorldModel(make_spec(), recurrent=True, **sizes),
        "interactions": InteractionWorldModel(make_spec(), theta_dim=2, action_encoders=True, pair_messages=True,
                                              recurrent=True, **sizes),
        "no dynamic graph": InteractionWorldModel(make_spec(), theta_dim=2, dynamic_edges=False, **sizes),
        "GNN": GNNWorldModel(make_spec(), hidden=8),
    }


@pytest.mark.parametrize("name", list(_closed_loop_models()))
def test_closed_loop_steps_predict_what_the_rollout_does(name):
    model = DAFTWorldModel(_closed_loop_models()[name])
    B, H, K = 3, 4, 3
    start, classes, actions = torch.randn(B, K, N_ATTR), torch.tensor([[0, 1, -1]] * B), torch.randn(B, H, 3)
    theta = torch.randn(B, K, 2) if model.has_interactions else None
    states, rewards = model.rollout(start, classes, actions, theta=theta)
    imagination = model.begin(start, classes, theta=theta)
    for h in range(H):
        imagination, step_states, step_rewards = model.step(imagination, actions[:, h])
        assert torch.allclose(step_states, states[:, h], atol=1e-5), (name, h)
        assert torch.allclose(step_rewards, rewards[:, h], atol=1e-5)
    if name == "interactions":  # the edge prior's state is carried to the next step
        assert imagination.memory.prior is not None and imagination.memory.hidden is not None
    with pytest.raises(ValueError, match="actions must be"):
        model.step(imagination, actions[:2, 0])
