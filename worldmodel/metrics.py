"""Recovery metrics: graph distances against known graphs, binding accuracy, open-loop prediction error."""

from __future__ import annotations

import numpy as np
import torch

from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs


def structural_hamming_distance(learned: np.ndarray, true: np.ndarray) -> int:
    """Number of edges that differ between two binary adjacency arrays of the same shape.

    Edges of a DBN between ``t`` and ``t + 1`` have a fixed direction, so a reversal cannot occur and the
    distance is the count of added plus missing edges.
    """
    learned, true = np.asarray(learned, bool), np.asarray(true, bool)
    if learned.shape != true.shape:
        raise ValueError(f"graphs differ in shape: {learned.shape} vs {true.shape}")
    return int((learned != true).sum())


def edge_f1(learned: np.ndarray, true: np.ndarray) -> float:
    """F1 score of the learned edges against the true ones (1.0 when both are empty)."""
    learned, true = np.asarray(learned, bool).ravel(), np.asarray(true, bool).ravel()
    tp = int((learned & true).sum())
    if not learned.any() and not true.any():
        return 1.0
    return 2 * tp / (int(learned.sum()) + int(true.sum()))


def interaction_f1(edges: torch.Tensor, contacts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """F1 of binary edges (..., K, K) against true contacts over the pairs in ``mask``; 1 when both are empty."""
    predicted, true = edges.bool() & mask, contacts.bool() & mask
    hits = (predicted & true).sum()
    total = predicted.sum() + true.sum()
    return torch.where(total > 0, 2 * hits / total.clamp_min(1), torch.ones((), device=edges.device))


def theta_correlation(theta: np.ndarray, truth: np.ndarray, classes: np.ndarray) -> dict[int, float]:
    """Correlation of inferred latent parameters ``theta`` (n,) or (n, D) with a true parameter (n,), within each
    class (n,) int: |Pearson r| for one dimension, else the multiple correlation (of ``truth`` with its
    least-squares fit on ``[theta, 1]``), which for D = 1 is the same number. The fit is in-sample, so for D > 1
    the figure is biased upward by about D / n.

    Pooling the classes would be wrong: each class's theta mask and predictors fix the sign and scale of its
    own theta, so a sign that differs between classes would cancel in one pooled correlation. A class whose
    values are constant gets NaN.
    """
    theta, truth, classes = np.asarray(theta, float), np.asarray(truth, float), np.asarray(classes)
    theta = theta[:, None] if theta.ndim == 1 else theta
    if theta.ndim != 2 or truth.ndim != 1 or not len(theta) == len(truth) == len(classes) or classes.ndim != 1:
        raise ValueError(f"need theta (n,) or (n, D), truth (n,) and classes (n,), got {theta.shape}, {truth.shape}, "
                         f"{classes.shape}")
    out = {}
    for c in np.unique(classes).tolist():
        a, b = theta[classes == c], truth[classes == c]
        design = np.concatenate([a, np.ones((len(a), 1))], axis=1)
        fit = design @ np.linalg.lstsq(design, b, rcond=None)[0]
        defined = len(a) > a.shape[1] + 1 and fit.std() > 1e-12 and b.std() > 0
        out[int(c)] = float(abs(np.corrcoef(fit, b)[0, 1])) if defined else float("nan")
    return out


def template_recovery(
    learned: ClassTemplateGraph, true: ClassTemplateGraph, with_theta: bool = False
) -> dict[str, float]:
    """SHD and edge F1 of one class template graph, over all its parts and over the state part alone."""
    a, b = learned.vector(with_theta), true.vector(with_theta)
    return {
        "shd": structural_hamming_distance(a, b),
        "f1": edge_f1(a, b),
        "shd_state": structural_hamming_distance(learned.state, true.state),
        "shd_action": structural_hamming_distance(learned.action, true.action),
        "shd_reward": structural_hamming_distance(
            np.append(learned.reward_state, learned.reward_action), np.append(true.reward_state, true.reward_action)
        ),
    }


def graphs_recovery(learned: DAFTGraphs, true: DAFTGraphs, with_theta: bool = False) -> dict[str, dict[str, float]]:
    """``template_recovery`` for every class, keyed by class name; the classes must match by name."""
    if learned.class_names != true.class_names:
        raise ValueError(f"class names differ: {learned.class_names} vs {true.class_names}")
    return {
        graph.class_name: template_recovery(graph, truth, with_theta)
        for graph, truth in zip(learned.class_templates, true.class_templates)
    }


def binding_accuracy(alpha: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Fraction of steps whose most-attended object is the true action target.

    Args:
        alpha: (..., m) action binding weights over objects.
        targets: (...) int64 true target object, -1 where the action moved nothing (those steps are skipped).

    Returns a scalar tensor (NaN when no step has a target).
    """
    if alpha.shape[:-1] != targets.shape:
        raise ValueError(f"alpha {tuple(alpha.shape)} and targets {tuple(targets.shape)} do not match")
    keep = targets >= 0
    hits = (alpha.argmax(-1) == targets) & keep
    return hits.sum() / keep.sum()


def open_loop_error(
    predicted: torch.Tensor, true: torch.Tensor, valid: torch.Tensor, scale: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean squared error per horizon step over valid objects and attributes.

    Args:
        predicted, true: (B, H, K, n) states.
        valid: (B, H, K) bool.
        scale: (n,) per-attribute scale the errors are divided by (e.g. the data std), or None.

    Returns (H,) the error at each step ahead.
    """
    error = (predicted - true) ** 2  # (B, H, K, n)
    if scale is not None:
        error = error / scale**2
    weight = valid.to(error.dtype)[..., None]
    return (error * weight).sum((0, 2, 3)) / (weight.sum((0, 2, 3)) * error.shape[-1]).clamp_min(1)
