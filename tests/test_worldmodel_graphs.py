"""Graph structures, masks and recovery metrics of the world model."""

import json

import numpy as np
import pytest
import torch

from worldmodel import DAFTGraphs, SyntheticWorld
from worldmodel.graphs import ClassTemplateGraph, DynamicInteractionGraph
from worldmodel.metrics import (
    binding_accuracy,
    edge_f1,
    graphs_recovery,
    structural_hamming_distance,
    theta_correlation,
)
from worldmodel.nn.masks import BernoulliMask, gumbel_sigmoid


def test_json_round_trip_keeps_every_graph(tmp_path):
    truth = SyntheticWorld.sample(3, num_classes=2, num_attributes=4, theta=True, interactions=True).graphs()
    path = tmp_path / "graphs.json"
    truth.save(path)
    loaded = DAFTGraphs.load(path)
    assert loaded.class_names == truth.class_names
    for a, b in zip(loaded.class_templates, truth.class_templates):
        assert np.array_equal(a.vector(with_theta=True), b.vector(with_theta=True))
        assert a.attribute_names == b.attribute_names
    assert len(loaded.interaction_patterns) == len(truth.interaction_patterns) > 0
    assert all(np.array_equal(a.state, b.state) for a, b in zip(loaded.interaction_patterns, truth.interaction_patterns))
    document = json.loads(path.read_text())
    assert ["px@t", "px@t+1"] in document["class_templates"][0]["edges"]  # named edges for reading


def test_bad_graph_documents_are_rejected(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        DAFTGraphs.load(path)
    with pytest.raises(ValueError, match="format"):
        DAFTGraphs.from_dict({"format": "other", "class_templates": []})
    with pytest.raises(ValueError, match="shape"):
        ClassTemplateGraph("c", ("a", "b"), np.zeros((3, 3)), np.zeros(2), np.zeros(2), np.zeros(2), False)
    with pytest.raises(ValueError, match="edges must be"):
        DynamicInteractionGraph(np.zeros((4, 3, 2)), np.zeros((4, 3)))


def test_dynamic_interaction_graph_round_trip():
    graph = DynamicInteractionGraph(np.random.default_rng(0).random((5, 3, 3)) > 0.5, np.full((5, 3), 1 / 3))
    again = DynamicInteractionGraph.from_dict(json.loads(json.dumps(graph.to_dict())))
    assert np.array_equal(again.edges, graph.edges) and np.allclose(again.action_binding, graph.action_binding)


def test_mask_is_soft_in_training_hard_in_evaluation_and_freezes():
    mask = BernoulliMask((4, 5), init_logit=0.5)
    with torch.no_grad():
        mask.logits[0] = -3.0
    sample = mask()
    assert sample.requires_grad and ((sample > 0) & (sample < 1)).all()
    mask.eval()
    assert torch.equal(mask(), (mask.logits > 0).float())
    mask.train()
    mask.freeze()
    assert torch.equal(mask(), mask.hard()) and not mask.logits.requires_grad
    assert torch.isclose(BernoulliMask((3,), init_logit=0.0).l1(), torch.tensor(1.5))


def test_straight_through_sample_is_binary_with_a_gradient():
    logits = torch.zeros(1000, requires_grad=True)
    sample = gumbel_sigmoid(logits, tau=0.5, hard=True, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(sample, sample.round(), atol=1e-6)
    assert 0.4 < sample.mean().item() < 0.6  # p = sigmoid(0) = 0.5
    sample.sum().backward()
    assert logits.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="tau"):
        gumbel_sigmoid(logits, tau=0.0)


def test_batched_masks_draw_independently_per_sample_in_training_only():
    mask = BernoulliMask((2, 3), init_logit=0.0)
    torch.manual_seed(0)
    draws = mask(batch=64)  # (64, 2, 3)
    assert draws.shape == (64, 2, 3)
    assert draws.std(0).min() > 0.1  # every entry varies across the batch
    mask.eval()
    hard = mask(batch=4)
    assert hard.shape == (4, 2, 3) and torch.equal(hard, mask.hard().expand(4, 2, 3))


def test_metrics_count_added_and_missing_edges():
    true = np.array([[1, 0], [1, 1]], bool)
    learned = np.array([[1, 1], [0, 1]], bool)
    assert structural_hamming_distance(learned, true) == 2
    assert edge_f1(learned, true) == pytest.approx(2 * 2 / (3 + 3))
    assert edge_f1(np.zeros(3), np.zeros(3)) == 1.0
    with pytest.raises(ValueError, match="shape"):
        structural_hamming_distance(np.zeros(3), np.zeros(4))
    truth = SyntheticWorld.sample(0).graphs()
    recovery = graphs_recovery(truth, truth)
    assert all(r["shd"] == 0 and r["f1"] == 1.0 for r in recovery.values())


def test_theta_correlation_is_per_class_so_opposite_signs_do_not_cancel():
    rng = np.random.default_rng(0)
    truth, classes = rng.uniform(-1, 1, 200), np.repeat([0, 1], 100)
    inferred = np.where(classes == 0, truth, -truth + 0.3)  # each class its own sign, scale, offset
    assert abs(np.corrcoef(inferred, truth)[0, 1]) < 0.5  # what one pooled correlation would report
    assert theta_correlation(inferred, truth, classes) == pytest.approx({0: 1.0, 1: 1.0})
    noisy = theta_correlation(truth + rng.normal(0, 1, 200), truth, classes)
    assert all(0.2 < r < 0.8 for r in noisy.values())
    assert np.isnan(theta_correlation(np.ones(5), np.arange(5.0), np.zeros(5, int))[0])  # constant guess
    mixed = np.stack([truth + 2 * inferred, truth - 2 * inferred], -1)  # 2-d theta: truth is their mean
    assert theta_correlation(mixed, truth, classes) == pytest.approx({0: 1.0, 1: 1.0})
    with pytest.raises(ValueError, match=r"theta \(n,\) or \(n, D\)"):
        theta_correlation(truth, truth[:-1], classes)


def test_binding_accuracy_skips_steps_without_target():
    alpha = torch.tensor([[0.9, 0.1], [0.2, 0.8], [0.6, 0.4]])
    targets = torch.tensor([0, 0, -1])
    assert binding_accuracy(alpha, targets).item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="do not match"):
        binding_accuracy(alpha, targets[:2])
