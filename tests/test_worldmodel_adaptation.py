"""Step 4 through ``DAFTWorldModel``: loading a step-2.2 model, ``infer`` on a new scene, rollouts with theta."""

import pytest
import torch

from worldmodel import DAFTWorldModel, DataSpec, SceneInference
from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.model import FactoredWorldModel

N_ATTR = 3


def make_spec() -> dict:
    names = tuple(f"a{i}" for i in range(N_ATTR))
    return DataSpec(names, ("c0", "c1"), 1, "continuous", 2, [0.5] * N_ATTR, [2.0] * N_ATTR, 0.0, 1.0).to_dict()


def save(core, path, kind=None):
    checkpoint = {CORE_KEY: core.config, "state_dict": {f"core.{k}": v for k, v in core.state_dict().items()}}
    if kind:
        checkpoint[CORE_CLASS_KEY] = kind
    torch.save(checkpoint, path)
    return path


@pytest.fixture
def model(tmp_path) -> DAFTWorldModel:
    torch.manual_seed(0)
    config = {"spec": make_spec(), "mlp_hidden": 8, "gru_hidden": 8, "encoder_hidden": 8, "encoder_gru_hidden": 8,
              "theta_hidden": 8, "theta_dim": 2}
    core = InteractionWorldModel(**config)
    core.config = config
    with torch.no_grad():
        core.masks.theta.logits.fill_(5.0)  # theta reaches every attribute
    return DAFTWorldModel.load(save(core, tmp_path / "step22.ckpt", "InteractionWorldModel"))


def test_load_keeps_the_interaction_parts_and_switches(tmp_path):
    torch.manual_seed(0)
    config = {"spec": make_spec(), "mlp_hidden": 8, "gru_hidden": 8, "encoder_hidden": 8, "encoder_gru_hidden": 8,
              "theta_hidden": 8, "latent_parameters": False}
    core = InteractionWorldModel(**config)
    core.config = config
    with torch.no_grad():
        core.patterns.logits[0, 1] = -3.0  # class 1 no longer acts on class 0
    loaded = DAFTWorldModel.load(save(core, tmp_path / "step22.ckpt", "InteractionWorldModel"))
    assert loaded.has_interactions and not loaded.core.latent_parameters
    assert len(loaded.graphs().interaction_patterns) == 3
    assert loaded.graphs().to_dict() == core.graphs().to_dict()
    trajectories, classes = torch.randn(2, 4, 3, N_ATTR), torch.tensor([0, 1, 1])
    found, expected = loaded.infer(trajectories, classes), DAFTWorldModel(core).infer(trajectories, classes)
    assert torch.equal(found.edge_probs, expected.edge_probs)  # the edge encoder's weights came back
    assert (found.theta == 0).all()  # without latent parameters, the prior mean
    with pytest.raises(ValueError, match="no latent parameters"):
        loaded.rollout(torch.zeros(3, N_ATTR), classes, torch.zeros(2, 3, 2), theta=torch.ones(3, 1))


def test_load_refuses_an_unknown_core_class(tmp_path):
    config = {"spec": make_spec(), "mlp_hidden": 8, "gru_hidden": 8}
    core = FactoredWorldModel(**config)
    core.config = config
    with pytest.raises(ValueError, match="unknown world-model class 'Mystery'"):
        DAFTWorldModel.load(save(core, tmp_path / "odd.ckpt", "Mystery"))
    plain = DAFTWorldModel.load(save(core, tmp_path / "plain.ckpt"))
    assert not plain.has_interactions
    with pytest.raises(ValueError, match="needs a step-2.2 model"):
        plain.infer(torch.zeros(1, 3, 2, N_ATTR), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="no latent parameters"):
        plain.rollout(torch.zeros(2, N_ATTR), torch.tensor([0, 1]), torch.zeros(4, 3, 2), theta=torch.zeros(2, 1))


def test_infer_pools_theta_over_the_trajectories_of_a_scene(model):
    torch.manual_seed(1)
    classes = torch.tensor([0, 1, 0, -1])  # an empty slot
    first, second = torch.randn(2, 6, 4, N_ATTR), torch.randn(1, 6, 4, N_ATTR)
    both = model.infer(torch.cat([first, second]), classes)
    assert isinstance(both, SceneInference)
    assert both.theta.shape == (4, 2) and both.edges.shape == (3, 5, 4, 4) and both.edges.dtype == torch.bool
    assert both.edge_probs.shape == (3, 5, 4, 4) and (both.edge_probs[~both.edges] <= 0.5).all()
    assert (both.theta[3] == 0).all() and not both.edges[..., 3, :].any() and not both.edges[..., 3].any()
    assert not both.edges[..., range(4), range(4)].any()
    swapped = model.infer(torch.cat([second, first]), classes)  # no transition spans two trajectories
    assert torch.allclose(both.theta, swapped.theta, atol=1e-6)
    assert not torch.allclose(both.theta, model.infer(first, classes).theta)
    with pytest.raises(ValueError, match=r"objects must be \(N, T \+ 1 >= 2, K, 3\)"):
        model.infer(torch.randn(2, 1, 4, N_ATTR), classes)
    with pytest.raises(ValueError, match=r"classes must be \(4,\)"):
        model.infer(first, classes[:3])


def test_rollout_uses_the_inferred_theta_on_an_unseen_object_count(model):
    torch.manual_seed(2)
    classes = torch.tensor([0, 1, 1, 0, 1])  # more objects than the 2-4 of any training data
    start, actions = torch.randn(5, N_ATTR), torch.randn(8, 4, 2)
    theta = model.infer(torch.randn(2, 5, 5, N_ATTR), classes).theta  # (K, D)
    states, rewards = model.rollout(start, classes, actions, theta=theta)
    assert states.shape == (8, 4, 5, N_ATTR) and rewards.shape == (8, 4)
    prior_mean, _ = model.rollout(start, classes, actions)
    assert not torch.allclose(states, prior_mean)  # theta changes the predictions
    zero, _ = model.rollout(start, classes, actions, theta=torch.zeros(5, 2))
    assert torch.allclose(zero, prior_mean)  # no theta is the prior mean, zero
    batched, _ = model.rollout(start, classes, actions, theta=theta.expand(8, 5, 2))
    assert torch.allclose(batched, states)
