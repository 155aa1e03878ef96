"""The DAFT graph structures as plain binary matrices, with JSON export and loading.

Convention: every attribute matrix is indexed ``[target, source]``; row ``l`` lists the parents of attribute
``l`` at ``t + 1``, so ``state[l, i]`` is the edge ``s_i(t) -> s_l(t+1)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

GRAPHS_FORMAT = "daft-graphs/1"


def _as_bool(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=bool)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    return array


@dataclass(frozen=True, eq=False)
class ClassTemplateGraph:
    """Class template graph of one class: a DBN between the attributes at ``t`` and ``t + 1``."""

    class_name: str
    attribute_names: tuple[str, ...]
    state: np.ndarray  # (n, n) bool, [target at t+1, source at t]
    action: np.ndarray  # (n,) bool, action -> attribute at t+1
    theta: np.ndarray  # (n,) bool, latent parameters -> attribute at t+1
    reward_state: np.ndarray  # (n,) bool, attribute at t -> reward
    reward_action: bool  # action -> reward

    def __post_init__(self) -> None:
        n = len(self.attribute_names)
        object.__setattr__(self, "attribute_names", tuple(self.attribute_names))
        object.__setattr__(self, "state", _as_bool(self.state, (n, n), "state"))
        for name in ("action", "theta", "reward_state"):
            object.__setattr__(self, name, _as_bool(getattr(self, name), (n,), name))
        object.__setattr__(self, "reward_action", bool(self.reward_action))

    def vector(self, with_theta: bool = False) -> np.ndarray:
        """All edges as one flat bool vector (state, action, [theta,] reward_state, reward_action)."""
        parts = [self.state.ravel(), self.action, *([self.theta] if with_theta else []), self.reward_state]
        return np.concatenate([*parts, [self.reward_action]])

    def edges(self) -> list[tuple[str, str]]:
        """Edges as ``(source, target)`` node names: ``"x@t"``, ``"x@t+1"``, ``"action"``, ``"theta"``, ``"reward"``."""
        names = self.attribute_names
        out = [(f"{names[i]}@t", f"{names[a]}@t+1") for a, i in zip(*np.nonzero(self.state))]
        out += [("action", f"{names[a]}@t+1") for a in np.flatnonzero(self.action)]
        out += [("theta", f"{names[a]}@t+1") for a in np.flatnonzero(self.theta)]
        out += [(f"{names[i]}@t", "reward") for i in np.flatnonzero(self.reward_state)]
        return out + ([("action", "reward")] if self.reward_action else [])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; the matrices as 0/1 lists and the edges by name for reading."""
        return {
            "class_name": self.class_name,
            "attribute_names": list(self.attribute_names),
            "state": self.state.astype(int).tolist(),
            "action": self.action.astype(int).tolist(),
            "theta": self.theta.astype(int).tolist(),
            "reward_state": self.reward_state.astype(int).tolist(),
            "reward_action": int(self.reward_action),
            "edges": [list(edge) for edge in self.edges()],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ClassTemplateGraph:
        """Inverse of ``to_dict`` (the ``edges`` field is derived and ignored)."""
        keys = ("class_name", "attribute_names", "state", "action", "theta", "reward_state", "reward_action")
        missing = [key for key in keys if key not in data]
        if missing:
            raise ValueError(f"class template graph is missing {missing}")
        return cls(**{key: data[key] for key in keys})


@dataclass(frozen=True, eq=False)
class InteractionPatternGraph:
    """How the attributes of an object of ``source_class`` act on those of an object of ``target_class``."""

    source_class: str
    target_class: str
    attribute_names: tuple[str, ...]
    state: np.ndarray  # (n, n) bool, [target attribute at t+1, source-object attribute at t]

    def __post_init__(self) -> None:
        n = len(self.attribute_names)
        object.__setattr__(self, "attribute_names", tuple(self.attribute_names))
        object.__setattr__(self, "state", _as_bool(self.state, (n, n), "state"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "source_class": self.source_class,
            "target_class": self.target_class,
            "attribute_names": list(self.attribute_names),
            "state": self.state.astype(int).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InteractionPatternGraph:
        """Inverse of ``to_dict``."""
        return cls(data["source_class"], data["target_class"], data["attribute_names"], data["state"])


@dataclass(frozen=True, eq=False)
class DynamicInteractionGraph:
    """Per-step object graph of one episode: interactions and the action binding."""

    edges: np.ndarray  # (T, m, m) bool, [t, sender, receiver]
    action_binding: np.ndarray  # (T, m) float32, alpha^t over objects

    def __post_init__(self) -> None:
        edges = np.asarray(self.edges, dtype=bool)
        binding = np.asarray(self.action_binding, dtype=np.float32)
        if edges.ndim != 3 or edges.shape[1] != edges.shape[2] or binding.shape != edges.shape[:2]:
            raise ValueError(f"edges must be (T, m, m) and action_binding (T, m), got {edges.shape}, {binding.shape}")
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "action_binding", binding)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"edges": self.edges.astype(int).tolist(), "action_binding": self.action_binding.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DynamicInteractionGraph:
        """Inverse of ``to_dict``."""
        return cls(data["edges"], data["action_binding"])


@dataclass(frozen=True, eq=False)
class DAFTGraphs:
    """All static graphs of a DAFT-MDP: one class template per class and any interaction patterns."""

    class_templates: tuple[ClassTemplateGraph, ...]
    interaction_patterns: tuple[InteractionPatternGraph, ...] = field(default=())

    @property
    def class_names(self) -> tuple[str, ...]:
        """Class names in class-index order."""
        return tuple(graph.class_name for graph in self.class_templates)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with a format tag."""
        return {
            "format": GRAPHS_FORMAT,
            "class_templates": [graph.to_dict() for graph in self.class_templates],
            "interaction_patterns": [graph.to_dict() for graph in self.interaction_patterns],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DAFTGraphs:
        """Inverse of ``to_dict``; rejects other formats."""
        if data.get("format") != GRAPHS_FORMAT:
            raise ValueError(f"not a {GRAPHS_FORMAT} document (format={data.get('format')!r})")
        return cls(
            tuple(ClassTemplateGraph.from_dict(item) for item in data["class_templates"]),
            tuple(InteractionPatternGraph.from_dict(item) for item in data.get("interaction_patterns", [])),
        )

    def save(self, path: str | Path) -> None:
        """Write the graphs as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> DAFTGraphs:
        """Read graphs written by ``save``."""
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is not valid JSON: {error}") from error
        return cls.from_dict(data)
