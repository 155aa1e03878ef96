"""The ablation switches of the world model (paper Fig. 3D) change what they say and nothing else."""

import torch

from worldmodel import DataSpec
from worldmodel.checkpoint import CORE_KEY
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.interactions import transition_pairs
from worldmodel.nn.model import FactoredWorldModel
from worldmodel.training import ActionBindingLearning, ClassLearning, InteractionLearning

N_ATTR = 3
SIZES = {"mlp_hidden": 8, "gru_hidden": 8, "encoder_hidden": 8, "encoder_gru_hidden": 8, "theta_hidden": 8}


def make_spec() -> dict:
    names = tuple(f"a{i}" for i in range(N_ATTR))
    return DataSpec(names, ("c0", "c1"), 1, "continuous", 2, [0.0] * N_ATTR, [1.0] * N_ATTR, 0.0, 1.0).to_dict()


def window(B=2, T=3, K=3):
    torch.manual_seed(0)
    classes = torch.tensor([[0, 1, -1], [1, 1, 0]])[:B]
    valid = (classes >= 0)[:, None].expand(B, T + 1, K).clone()
    valid[1, 2:, 0] = False  # an object leaves
    return torch.randn(B, T + 1, K, N_ATTR, 1), classes, valid, torch.randn(B, T, 2)


def test_without_template_factorisation_every_mask_is_on_and_fixed():
    core = FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, template_factorisation=False).train()
    for mask in core.masks.learned():
        assert (mask.hard() == 1).all() and bool(mask.frozen) and not mask.logits.requires_grad
        assert (mask(4) == 1).all()  # hard in training too
    graph = core.graphs().class_templates[0]
    assert graph.state.all() and graph.action.all() and graph.reward_state.all()
    assert FactoredWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8).masks.state.logits.requires_grad


def test_without_dynamic_edges_every_pair_interacts_in_training_and_rollouts():
    states, classes, valid, actions = window()
    pairs = transition_pairs(valid).float()
    for dynamic_edges in (False, True):
        core = InteractionWorldModel(make_spec(), dynamic_edges=dynamic_edges, **SIZES)
        with torch.no_grad():  # an encoder that switches every edge off
            core.edge_encoder.posterior_head[-1].bias.fill_(-20.0)
            core.edge_encoder.prior_head[-1].bias.fill_(-20.0)
        out = core.train().unroll(states, classes, valid, actions)
        open_loop = core.eval().unroll(states[:, :1], classes, valid, actions, teacher_forcing=False)
        if dynamic_edges:  # hard edges in evaluation (relaxed training samples are never exactly 0)
            assert (core.unroll(states, classes, valid, actions).edges == 0).all() and (open_loop.edges == 0).all()
        else:  # the encoder is not used: every pair that exists at t and t + 1 interacts
            assert torch.allclose(out.edges, pairs, atol=1e-3) and (out.edge_kl == 0).all()
            assert torch.equal(open_loop.edges, pairs)


def test_without_pattern_factorisation_the_patterns_are_all_on_and_fixed():
    core = InteractionWorldModel(make_spec(), pattern_factorisation=False, **SIZES).train()
    assert (core.patterns(2) == 1).all() and not core.patterns.logits.requires_grad
    assert all(p.state.all() for p in core.graphs().interaction_patterns)


def test_without_latent_parameters_theta_is_zero_and_reaches_nothing():
    states, classes, valid, actions = window()
    core = InteractionWorldModel(make_spec(), latent_parameters=False, theta_dim=2, **SIZES).eval()
    out = core.unroll(states, classes, valid, actions)
    assert (out.theta == 0).all() and (out.theta_kl == 0).all()
    assert (core.masks.theta.hard() == 0).all() and bool(core.masks.theta.frozen)
    given = core.unroll(states, classes, valid, actions, theta=torch.ones(2, 3, 2))
    assert torch.equal(given.states, out.states)  # the theta mask is off for good


def chained(tmp_path, **step1_options) -> tuple[ActionBindingLearning, InteractionLearning]:
    """Steps 2.1 and 2.2 built on a step 1 with ``step1_options``, each from the previous step's checkpoint."""
    step1 = ClassLearning(make_spec(), mlp_hidden=8, gru_hidden=8, **step1_options)
    path1, path2 = tmp_path / "step1.ckpt", tmp_path / "step2.ckpt"
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, path1)
    step2 = ActionBindingLearning(make_spec(), str(path1))
    torch.save({CORE_KEY: step2.core_config, "state_dict": step2.state_dict()}, path2)
    return step2, InteractionLearning(make_spec(), str(path2), encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8)


def test_the_template_ablation_the_residual_output_and_kept_self_edges_are_carried_through_the_training_steps(tmp_path):
    step2, step22 = chained(tmp_path, template_factorisation=False, residual=True)
    template = step22.core.graphs().class_templates[0]
    assert template.state.all() and template.action.all() and template.theta.all()  # theta fixed on as well
    assert not step22.core.masks.theta.logits.requires_grad
    assert step2.core.residual and step22.core.residual
    for step in chained(tmp_path, self_edges=True):
        assert torch.equal(step.core.masks.state.kept, torch.eye(N_ATTR, dtype=torch.bool).expand(2, N_ATTR, N_ATTR))
