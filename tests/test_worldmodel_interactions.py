"""Step 2.2: the dNRI edge encoder, interaction messages, latent parameters and their training module."""

import dataclasses

import cv2
import lightning as L
import numpy as np
import pytest
import torch
import yaml
from einops import repeat

from worldmodel import DataSpec, SyntheticWorld
from worldmodel.checkpoint import CORE_KEY
from worldmodel.cli import main
from worldmodel.metrics import interaction_f1, theta_correlation
from worldmodel.nn.interaction_model import InteractionWorldModel
from worldmodel.nn.interactions import DynamicGraphEncoder, bernoulli_kl, pair_mask, sample_edges, transition_pairs
from worldmodel.synthetic import write_hdf5
from worldmodel.training import ActionBindingLearning, ClassLearning, SymbolicTrajectoryData
from worldmodel.training.interactions import EFFECT_MASKS, InteractionLearning
from worldmodel.views.figure import COLOURS, draw_edges_over_time, save_edges_over_time

N_ATTR = 3


def train(module, data, steps):
    trainer = L.Trainer(
        max_steps=steps, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, limit_val_batches=0, gradient_clip_val=1.0,
    )
    trainer.fit(module, data)


def make_spec() -> dict:
    names = tuple(f"a{i}" for i in range(N_ATTR))
    return DataSpec(names, ("c0", "c1"), 1, "continuous", 2, [0.0] * N_ATTR, [1.0] * N_ATTR, 0.0, 1.0).to_dict()


def test_encoder_shapes_masks_and_causal_prior():
    torch.manual_seed(0)
    encoder = DynamicGraphEncoder(object_features=5, hidden=8, gru_hidden=8)
    B, T, K = 2, 4, 3
    objects = torch.randn(B, T + 1, K, 5)
    valid = torch.ones(B, T + 1, K, dtype=torch.bool)
    valid[1, :, 2] = False  # an empty slot
    out = encoder(objects, valid)
    out.check_shapes(B, T, K)
    assert out.prior_logits.dtype == out.posterior_logits.dtype == out.kl.dtype == torch.float32
    assert out.mask.dtype == torch.bool
    assert not out.mask[..., range(K), range(K)].any()  # no self edges
    assert not out.mask[1, :, 2, :].any() and not out.mask[1, :, :, 2].any()  # nor edges of the empty slot
    assert (out.kl >= 0).all() and (out.kl[1, :, 2] == 0).all()
    changed = objects.clone()
    changed[:, T] += 1.0  # only the last frame differs
    again = encoder(changed, valid)
    assert torch.allclose(again.prior_logits, out.prior_logits)  # the prior sees only the past
    assert not torch.allclose(again.posterior_logits[:, T - 1], out.posterior_logits[:, T - 1])  # the posterior the future


def test_edges_are_soft_in_training_and_binary_in_evaluation():
    logits = torch.randn(4, 3, 3)
    mask = pair_mask(torch.ones(4, 3, dtype=torch.bool))
    soft = sample_edges(logits, mask, training=True)
    hard = sample_edges(logits, mask, training=False)
    assert ((soft > 0) & (soft < 1)).any() and (soft[~mask] == 0).all()
    assert torch.equal(hard, (logits > 0).float() * mask)


def test_kl_is_zero_when_posterior_equals_prior():
    p, q = torch.randn(50), torch.randn(50)
    assert torch.allclose(bernoulli_kl(p, p), torch.zeros(50), atol=1e-6)
    reference = torch.distributions.kl_divergence(
        torch.distributions.Bernoulli(logits=q), torch.distributions.Bernoulli(logits=p)
    )
    assert torch.allclose(bernoulli_kl(q, p), reference, atol=1e-5) and (bernoulli_kl(q, p) > 0).all()


def test_an_edge_switched_off_removes_the_senders_influence():
    torch.manual_seed(0)
    core = InteractionWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, encoder_hidden=8, encoder_gru_hidden=8).eval()
    classes = torch.tensor([[0, 1]])
    states = torch.randn(1, 2, 2, N_ATTR, 1)
    actions = torch.randn(1, 1, 2)
    theta = torch.zeros(1, 2, 1)

    def receiver_prediction(states, edge):
        edges = torch.zeros(1, 1, 2, 2)
        edges[0, 0, 1, 0] = edge  # sender 1 -> receiver 0
        return core.unroll(states, classes, torch.ones(1, 2, dtype=torch.bool), actions, theta=theta, edges=edges).states[:, :, 0]

    moved = states.clone()
    moved[:, :, 1] += 2.0  # object 1 is elsewhere
    assert torch.equal(receiver_prediction(states, 0.0), receiver_prediction(moved, 0.0))
    assert not torch.allclose(receiver_prediction(states, 1.0), receiver_prediction(moved, 1.0))
    with torch.no_grad():
        core.patterns.logits.fill_(-5.0)  # an active edge without any pattern edge carries nothing either
    assert torch.equal(receiver_prediction(states, 1.0), receiver_prediction(moved, 1.0))


def test_theta_reaches_only_the_attributes_of_its_mask():
    torch.manual_seed(0)
    core = InteractionWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, encoder_hidden=8, encoder_gru_hidden=8).eval()
    with torch.no_grad():
        core.masks.theta.logits.fill_(-5.0)
        core.masks.theta.logits[0, 2] = 5.0  # class 0: theta -> a2 only
    classes, valid = torch.tensor([[0, 0]]), torch.ones(1, 2, dtype=torch.bool)
    states, actions = torch.randn(1, 2, 2, N_ATTR, 1), torch.randn(1, 1, 2)
    edges = torch.zeros(1, 1, 2, 2)
    base = core.unroll(states, classes, valid, actions, theta=torch.zeros(1, 2, 1), edges=edges).states
    other = core.unroll(states, classes, valid, actions, theta=torch.ones(1, 2, 1), edges=edges).states
    changed = (other - base).abs().amax((0, 1, 2, 4)) > 1e-6  # (n,) per attribute
    assert changed.tolist() == [False, False, True]


def test_training_theta_of_a_step_never_sees_the_state_it_predicts():
    torch.manual_seed(0)
    core = InteractionWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, theta_dim=2)
    B, T, K = 2, 6, 3
    classes = torch.tensor([[0, 1, -1]] * B)
    valid = repeat(classes >= 0, "b k -> b t k", t=T + 1)
    states = torch.randn(B, T + 1, K, N_ATTR, 1)
    core.eval()  # the means, to compare them
    held_out, _ = core.infer_theta(states, classes, valid, held_out=True)
    pooled, _ = core.infer_theta(states, classes, valid)
    assert held_out.shape == (B, T, K, 2) and pooled.shape == (B, K, 2) and (held_out[:, :, 2] == 0).all()
    moved = states.clone()
    moved[:, 3] += 1.0  # o^3: predicted by the transition 2 -> 3
    changed = ~torch.isclose(core.infer_theta(moved, classes, valid, held_out=True)[0], held_out, atol=1e-6)  # (B, T, K, 2)
    assert not changed[:, 2].any() and changed[:, [0, 1, 3, 4, 5], :2].all()
    core.train()
    out = core.unroll(states, classes, valid, torch.randn(B, T, 2))
    assert out.theta.shape == (B, T, K, 2)  # training with teacher forcing: per step
    core.eval()
    two = core.infer_theta(states[:, :3], classes, valid[:, :3], held_out=True)  # 2 transitions: step 0 has nothing left
    assert (two[0][:, 0] == 0).all() and two[0][:, 1].abs().sum() > 0  # step 0: the prior mean
    core.train()
    core.held_out_theta = False  # the earlier estimator: the whole window
    assert core.unroll(states, classes, valid, torch.randn(B, T, 2)).theta.shape == (B, K, 2)


def test_open_loop_unroll_infers_edges_from_the_prior_and_checks_inputs():
    torch.manual_seed(0)
    core = InteractionWorldModel(make_spec(), mlp_hidden=8, gru_hidden=8, theta_dim=2).eval()
    B, T, K = 3, 4, 3
    classes = torch.tensor([[0, 1, -1]] * B)
    valid = classes >= 0
    out = core.unroll(torch.randn(B, 1, K, N_ATTR, 1), classes, valid, torch.randn(B, T, 2), teacher_forcing=False)
    assert out.edges.shape == (B, T, K, K) and out.theta.shape == (B, K, 2) and out.encoding is None
    assert set(out.edges.unique().tolist()) <= {0.0, 1.0} and (out.edges[:, :, 2] == 0).all()
    assert (out.theta == 0).all()  # one frame: no evidence, the prior mean
    with pytest.raises(ValueError, match="theta must have shape"):
        core.unroll(torch.randn(B, 1, K, N_ATTR, 1), classes, valid, torch.randn(B, T, 2), False, theta=torch.zeros(B, K, 1))
    with pytest.raises(ValueError, match="edges must have shape"):
        core.unroll(torch.randn(B, T + 1, K, N_ATTR, 1), classes, valid, torch.randn(B, T, 2), edges=torch.zeros(B, T, K))


def test_interaction_f1():
    mask = pair_mask(torch.ones(1, 3, dtype=torch.bool))
    truth = torch.zeros(1, 3, 3, dtype=torch.bool)
    truth[0, 0, 1] = truth[0, 1, 0] = True
    assert interaction_f1(truth, truth, mask) == 1.0
    assert torch.isclose(interaction_f1(mask, truth, mask), torch.tensor(2 * 2 / (6 + 2)))
    assert interaction_f1(torch.zeros_like(truth), torch.zeros_like(truth), mask) == 1.0


def test_init_from_must_be_a_step21_checkpoint(tmp_path):
    with pytest.raises(ValueError, match=r"the step-2.1 checkpoint\): no world-model checkpoint"):
        InteractionLearning(make_spec(), str(tmp_path / "missing.ckpt"))
    step1 = ClassLearning(make_spec(), mlp_hidden=8, gru_hidden=8)
    path = tmp_path / "step1.ckpt"
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, path)
    with pytest.raises(ValueError, match="no action binding"):
        InteractionLearning(make_spec(), str(path))
    torch.save({"state_dict": step1.state_dict()}, path)
    with pytest.raises(ValueError, match="not a world-model checkpoint"):
        InteractionLearning(make_spec(), str(path))


def untrained_step21(tmp_path, objects=2, episodes_per_scene=1):
    """Files of a tiny world and an (untrained) step-2.1 checkpoint on them: ``(multi path, step-2.1 path, module)``."""
    torch.manual_seed(0)  # the untrained weights decide how far each message moves its receiver
    world = SyntheticWorld.sample(0, num_classes=1, num_attributes=3, theta=True, interactions=True)
    single, multi = tmp_path / "single.h5", tmp_path / "multi.h5"
    write_hdf5(single, world, world.generate(4, 8, 1, seed=0), 0)
    write_hdf5(multi, world, world.generate(6, 8, objects, seed=1, episodes_per_scene=episodes_per_scene), 1)
    step1 = ClassLearning(SymbolicTrajectoryData(str(single), window=1, val_fraction=0.0).data_spec, mlp_hidden=8, gru_hidden=8)
    path1, path2 = tmp_path / "step1.ckpt", tmp_path / "step2.ckpt"
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, path1)
    step2 = ActionBindingLearning(SymbolicTrajectoryData(str(multi), window=1, val_fraction=0.0).data_spec, str(path1))
    torch.save({CORE_KEY: step2.core_config, "state_dict": step2.state_dict()}, path2)
    return multi, path2, step2


def first_batch(tmp_path, objects=3):
    """A tiny world's untrained step-2.1 checkpoint and its first training batch of 4 windows of 4 steps:
    ``(data, step-2.1 path, batch)``."""
    multi, path2, _ = untrained_step21(tmp_path, objects=objects)
    data = SymbolicTrajectoryData(str(multi), window=4, batch_size=4, val_fraction=0.0)
    data.setup("fit")
    return data, path2, next(iter(data.train_dataloader()))


@pytest.mark.parametrize("estimator", ["counterfactual", "relaxed"])
def test_training_theta_comes_from_the_context_episode_alone(tmp_path, estimator):
    multi, path2, _ = untrained_step21(tmp_path, objects=3, episodes_per_scene=2)
    data = SymbolicTrajectoryData(str(multi), window=4, batch_size=4, val_fraction=0.0, theta_context=True)
    batch = next(iter(data.train_dataloader()))
    module = InteractionLearning(data.data_spec, str(path2), edge_estimator=estimator, theta_kl_weight=1.0,
                                 encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8).eval()  # theta: the mean
    context = module.context_theta(batch)
    assert context["theta"].shape == (4, 3, 1) and context["theta_kl"].shape == (4, 3)
    moved_window = dataclasses.replace(batch, objects=batch.objects + 1.0)
    assert torch.equal(module.context_theta(moved_window)["theta"], context["theta"])
    moved_context = dataclasses.replace(batch, context_objects=batch.context_objects + 1.0)
    assert not torch.isclose(module.context_theta(moved_context)["theta"], context["theta"]).any()
    *_, out = module.training_unroll(batch)
    assert torch.equal(out.theta, context["theta"]) and torch.equal(out.theta_kl, context["theta_kl"])
    assert module.context_theta(dataclasses.replace(batch, context_objects=None)) == {}
    train(module.train(), data, 3)  # fits with the context batches


def test_edge_effects_equal_switching_each_edge_by_hand(tmp_path):
    data, path2, batch = first_batch(tmp_path)
    # under the hard masks the unroll below uses (the default scores under their probabilities)
    module = InteractionLearning(data.data_spec, str(path2), encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8,
                                 effect_masks="hard")
    torch.manual_seed(0)
    mask = transition_pairs(batch.valid)
    edges = ((torch.rand(mask.shape) < 0.5) & mask).float()
    theta = torch.randn(len(batch.classes), 3, 1)
    module.train()
    effects = module.edge_effects(batch, edges, theta, mask)
    assert effects.shape == mask.shape and (effects[~mask] == 0).all() and module.core.training
    assert effects[mask].abs().min() > 1e-6  # every edge's message changes its receiver's prediction

    def receiver_loss(b, t, j, i, value):
        switched = edges.clone()
        switched[b, t, j, i] = value
        states, actions = module.prepare(batch)
        module.core.eval()
        with torch.no_grad():
            out = module.core.unroll(states, batch.classes, batch.valid, actions, True, theta=theta, edges=switched)
        return module.state_terms(out.states, states, batch.classes)[b, t, i]

    for b, t, j, i in mask.nonzero()[::5].tolist():
        by_hand = receiver_loss(b, t, j, i, 1.0) - receiver_loss(b, t, j, i, 0.0)
        assert torch.isclose(effects[b, t, j, i], by_hand, atol=1e-5), (b, t, j, i)


def test_expected_masks_keep_the_effects_of_edges_through_a_pattern_just_closed(tmp_path):
    data, path2, batch = first_batch(tmp_path)
    effects = {}
    for masks in EFFECT_MASKS:
        module = InteractionLearning(data.data_spec, str(path2), effect_masks=masks, encoder_hidden=8, encoder_gru_hidden=8,
                                     theta_hidden=8)
        with torch.no_grad():
            module.core.patterns.logits.fill_(-0.5)  # every pattern entry just below zero: closed under hard masks
        mask = transition_pairs(batch.valid)
        effects[masks] = module.edge_effects(batch, mask.float(), torch.zeros(len(batch.classes), 3, 1), mask)
    assert (effects["hard"] == 0).all()
    assert effects["expected"][transition_pairs(batch.valid)].abs().min() > 0
    assert not module.core.patterns.expected  # only within edge_effects
    with pytest.raises(ValueError, match="effect_masks"):
        InteractionLearning(data.data_spec, str(path2), effect_masks="soft")


def test_counterfactual_training_draws_hard_edges_and_keeps_the_ablation_all_on(tmp_path):
    data, path2, batch = first_batch(tmp_path)
    mask = transition_pairs(batch.valid)
    for dynamic_edges in (True, False):
        module = InteractionLearning(data.data_spec, str(path2), encoder_hidden=8, encoder_gru_hidden=8,
                                     theta_hidden=8, dynamic_edges=dynamic_edges).train()
        *_, out = module.training_unroll(batch)
        assert set(out.edges.unique().tolist()) <= {0.0, 1.0} and (out.edges[~mask] == 0).all()
        assert torch.equal(out.edges.bool(), mask) == (not dynamic_edges)  # uniform draws while warming up


@pytest.mark.parametrize("prior_fit", ["posterior", "regression"])
def test_the_prior_fit_pulls_each_prior_logit_towards_its_goal(tmp_path, prior_fit, monkeypatch):
    data, path2, batch = first_batch(tmp_path)
    module = InteractionLearning(data.data_spec, str(path2), encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8,
                                 edge_warmup=0, prior_fit=prior_fit).train()
    *_, out = module.training_unroll(batch)
    mask = out.encoding.mask
    effects = torch.randn(mask.shape) * mask  # nats, both signs: edges that pay and edges that cost
    monkeypatch.setattr(module, "edge_effects", lambda *args: effects)
    prior = out.encoding.prior_logits
    prior.retain_grad()
    loss, _ = module.edge_loss(batch, out, torch.tensor(1.0))
    loss.backward()
    p, cost = prior.detach(), effects + module.edge_weight
    if prior_fit == "posterior":  # cross-entropy towards the posterior goal's probability sigmoid(p - cost)
        expected = torch.sigmoid(p) - torch.sigmoid(p - cost)
    else:
        expected = 2 * (p + cost / module.edge_tau)
    assert torch.allclose(prior.grad, expected * mask / mask.sum(), atol=1e-7)


@pytest.mark.parametrize("prior_fit", ["posterior", "regression"])
def test_an_edge_that_changes_nothing_is_switched_off(tmp_path, prior_fit):
    torch.manual_seed(0)
    multi, path2, _ = untrained_step21(tmp_path, objects=3)
    data = SymbolicTrajectoryData(str(multi), window=4, batch_size=8, val_fraction=0.0)
    module = InteractionLearning(data.data_spec, str(path2), encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8,
                                 edge_warmup=0, prior_fit=prior_fit)
    module.core.patterns.fix(False)  # no messages: every edge's effect is exactly zero, its cost the edge price
    train(module, data, 150)
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    with torch.no_grad():
        states, _ = module.prepare(batch)
        encoding = module.core.encode_edges(states, batch.classes, batch.valid)
    prior, posterior = encoding.prior_logits[encoding.mask], encoding.posterior_logits[encoding.mask]
    assert (posterior < 0).all()
    # cross-entropy keeps driving the prior of a useless edge down (at most -3.6 seen); the regression holds it
    # near its goal, a logit of -0.3 (at most -0.20 seen), which a shared encoder's errors cross easily
    goal = -module.edge_weight / module.edge_tau
    assert (prior.max() < 5 * goal) == (prior_fit == "posterior"), prior


def test_edge_estimator_options_are_checked(tmp_path):
    multi, path2, _ = untrained_step21(tmp_path)
    spec = SymbolicTrajectoryData(str(multi), window=4, val_fraction=0.0).data_spec
    with pytest.raises(ValueError, match="edge_estimator must be one of"):
        InteractionLearning(spec, str(path2), edge_estimator="reinforce")
    with pytest.raises(ValueError, match="edge_tau must be positive"):
        InteractionLearning(spec, str(path2), edge_tau=0.0)
    with pytest.raises(ValueError, match="prior_fit must be one of"):
        InteractionLearning(spec, str(path2), prior_fit="mean")


@pytest.mark.parametrize("estimator", ["counterfactual", "relaxed"])
def test_cli_fits_step22_from_a_step21_checkpoint_and_resumes(tmp_path, estimator):
    multi, path2, step2 = untrained_step21(tmp_path, episodes_per_scene=2)
    config = tmp_path / "step22.yaml"
    config.write_text(yaml.safe_dump({
        "seed_everything": 0,
        "trainer": {
            "max_steps": 3, "log_every_n_steps": 1, "enable_progress_bar": False, "enable_model_summary": False,
            "limit_val_batches": 1, "val_check_interval": 3, "check_val_every_n_epoch": None,
            "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"save_dir": str(tmp_path), "name": "logs"}},
            "callbacks": [{
                "class_path": "lightning.pytorch.callbacks.ModelCheckpoint",
                "init_args": {"dirpath": str(tmp_path / "step22"), "save_last": True},
            }],
        },
        "model": {
            "class_path": "worldmodel.training.interactions.InteractionLearning",
            "init_args": {"init_from": str(path2), "encoder_hidden": 8, "encoder_gru_hidden": 8, "theta_hidden": 8,
                          "edge_estimator": estimator, "edge_warmup": 2},
        },
        "data": {"train_path": str(multi), "window": 3, "batch_size": 8, "val_fraction": 0.3, "contacts": True},
    }))
    main(["fit", "--config", str(config)])
    last = tmp_path / "step22" / "last.ckpt"
    checkpoint = torch.load(last, weights_only=True)
    assert checkpoint["global_step"] == 3 and checkpoint[CORE_KEY]["theta_dim"] == 1
    metrics = (tmp_path / "logs" / "version_0" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/edge_f1", "val/edge_f1_prior", "val/edge_f1_all_ones", "train/edge_kl", "train/theta_kl"} <= set(metrics)
    frozen = checkpoint["state_dict"]["core.masks.state.logits"]
    assert torch.equal(frozen, step2.state_dict()["core.masks.state.logits"])  # class templates stay as in step 2.1
    main(["fit", "--config", str(config), "--trainer.max_steps", "5", "--ckpt_path", "last"])
    assert torch.load(last, weights_only=True)["global_step"] == 5  # resumed
    main(["fit", "--config", str(config), "--data.theta_context", "true", "--trainer.max_steps", "6", "--ckpt_path", "last"])
    assert torch.load(last, weights_only=True)["global_step"] == 6  # theta from the other episode of each scene
    with pytest.raises(ValueError, match="already a step-2.2 checkpoint"):
        InteractionLearning(step2.core_config["spec"], str(last))


@pytest.mark.slow  # about three minutes on two loaded cores
def test_contacts_and_latent_parameters_are_inferred_from_unseen_trajectories(tmp_path):
    torch.manual_seed(0)
    world = SyntheticWorld.sample(3, num_classes=1, num_attributes=3, theta=True, interactions=True)
    single, multi = tmp_path / "single.h5", tmp_path / "multi.h5"
    write_hdf5(single, world, world.generate(60, 20, 1, seed=0), 0)
    write_hdf5(multi, world, world.generate(100, 20, 2, seed=1), 1)
    data1 = SymbolicTrajectoryData(str(single), window=1, batch_size=256, val_fraction=0.0)
    # 0.015, the step-1 default this test was tuned with: at 0.005 theta correlated at 0.05 to 0.30 with every estimator tried
    step1 = ClassLearning(data1.data_spec, mlp_hidden=32, gru_hidden=32, lr=5e-3, sparsity_weight=0.015, sparsity_warmup=100)
    train(step1, data1, 200)
    path1, path2 = tmp_path / "step1.ckpt", tmp_path / "step2.ckpt"
    torch.save({CORE_KEY: step1.core_config, "state_dict": step1.state_dict()}, path1)
    data2 = SymbolicTrajectoryData(str(multi), window=1, batch_size=256, val_fraction=0.0)
    step2 = ActionBindingLearning(data2.data_spec, str(path1), lr=3e-3)
    train(step2, data2, 20)
    torch.save({CORE_KEY: step2.core_config, "state_dict": step2.state_dict()}, path2)
    data = SymbolicTrajectoryData(str(multi), window=8, batch_size=64, val_fraction=0.0)
    step22 = InteractionLearning(
        data.data_spec, str(path2), lr=3e-3, mask_lr=3e-3, encoder_hidden=16, encoder_gru_hidden=16, theta_hidden=32,
        sparsity_warmup=200, kl_warmup=100, held_out_theta=False, theta_kl_weight=1.0,  # the earlier estimator: the defaults give F1 0.60 here
    )
    train(step22, data, 2000)
    unseen = world.generate(20, 20, 2, seed=7)  # new episodes: new objects and parameter values
    objects = torch.from_numpy(unseen["objects"]).view(20, 21, 2, 3)
    valid = torch.from_numpy(unseen["valid"]).view(20, 21, 2)
    classes = torch.from_numpy(unseen["classes"]).view(20, 21, 2)[:, 0]
    step22.eval()
    with torch.no_grad():
        theta, _ = step22.core.infer_theta(step22.core.standardize(objects), classes, valid)
        encoding = step22.core.encode_edges(step22.core.standardize(objects), classes, valid)
    contacts = torch.from_numpy(unseen["contacts"]).view(20, 21, 2, 2)[:, :-1]
    f1 = interaction_f1(encoding.posterior_logits > 0, contacts, encoding.mask)
    assert f1 > 0.7, f1  # 0.785 seen (0.912 after 1000 steps, where theta had only reached 0.31)
    truth = unseen["theta"].reshape(20, 21, 2)[:, 0]
    correlation = theta_correlation(theta[..., 0].numpy().ravel(), truth.ravel(), classes.numpy().ravel())[0]
    # 0.81 seen after 2000 steps, 0.31 after 1000 (the relaxed edges gave 0.75 after 1000); theta weight -0.86
    # on py against transition noise 0.2
    assert correlation > 0.7, correlation


def test_edges_over_time_picture_marks_hits_extras_and_misses(tmp_path):
    T, K = 12, 3
    positions = np.stack([np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])] * T)
    valid = np.ones((T, K), bool)
    contacts, inferred = np.zeros((T, K, K), bool), np.zeros((T, K, K), bool)
    contacts[0, 0, 1] = inferred[0, 1, 0] = True  # a hit, inferred in the other direction
    inferred[1, 0, 2] = True  # an extra edge
    contacts[2, 1, 2] = True  # a missed contact
    row = draw_edges_over_time(positions[:3], inferred[:3], contacts[:3], valid[:3])
    assert row.shape == (160, 3 * 160, 3) and row.dtype == np.uint8
    for t, kind in enumerate(("hit", "extra", "missed")):
        panel = row[:, 160 * t : 160 * (t + 1)]
        colours = {tuple(int(c) for c in COLOURS[k]) for k in COLOURS}
        found = {c for c in colours if (panel == np.array(c, np.uint8)).all(-1).any()}
        assert found == {tuple(COLOURS[kind])}, (t, found)
    save_edges_over_time(positions, inferred, contacts, valid, tmp_path / "edges.png", per_row=5)
    assert cv2.imread(str(tmp_path / "edges.png")).shape == (30 + 3 * 160 + 28, 5 * 160, 3)  # title, 3 rows, legend


def test_pair_messages_start_as_the_linear_ones_and_read_the_receivers_action_behind_its_mask():
    torch.manual_seed(0)
    options = dict(mlp_hidden=8, gru_hidden=8, encoder_hidden=8, encoder_gru_hidden=8, theta_hidden=8)
    linear = InteractionWorldModel(make_spec(), **options).eval()
    paired = InteractionWorldModel(make_spec(), pair_messages=True, message_hidden=8, **options).eval()
    paired.load_state_dict(linear.state_dict(), strict=False)  # the same weights but the message MLP's
    classes, valid = torch.tensor([[0, 1, 1]]), torch.ones(1, 3, dtype=torch.bool)
    states, actions = torch.randn(1, 2, 3, N_ATTR, 1), torch.randn(1, 1, 2)
    edges, theta = torch.ones(1, 1, 3, 3) - torch.eye(3), torch.zeros(1, 3, 1)

    def predict(core, actions):
        with torch.no_grad():
            return core.unroll(states, classes, valid, actions, theta=theta, edges=edges).states

    assert torch.allclose(predict(linear, actions), predict(paired, actions))  # the MLP's last layer starts at zero
    with torch.no_grad():
        for p in paired.pair_messages.parameters():
            p.copy_(torch.randn_like(p))
    other = actions + 1.0

    def messages(actions):
        seen = []
        handle = paired.pair_messages.register_forward_hook(lambda module, inputs, out: seen.append(out))
        predict(paired, actions)
        handle.remove()
        return seen[0]  # (B, K receiver, K sender, n, n d)

    assert not torch.allclose(messages(actions), messages(other))
    with torch.no_grad():
        paired.masks.action.logits.fill_(-5.0)  # no attribute has the action as a parent: nor do its messages
    assert torch.allclose(messages(actions), messages(other))


def test_refine_templates_learns_the_state_and_action_masks_again_in_step22(tmp_path):
    multi, path2, step2 = untrained_step21(tmp_path)
    spec = SymbolicTrajectoryData(str(multi), window=4, val_fraction=0.0).data_spec
    kept = InteractionLearning(spec, str(path2))
    refined = InteractionLearning(spec, str(path2), refine_templates=True)
    assert bool(kept.core.masks.state.frozen) and bool(kept.core.masks.action.frozen)
    assert torch.equal(kept.core.masks.state.logits, step2.core.masks.state.logits)
    learned = {id(p) for p in refined.mask_parameters()}
    for mask in (refined.core.masks.state, refined.core.masks.action):
        assert not bool(mask.frozen) and id(mask.logits) in learned and bool((mask.logits > 0).all())
    assert id(refined.core.masks.reward_state.logits) not in learned  # the reward's parents stay as step 1 left them
