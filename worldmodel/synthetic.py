"""Factored multi-object dynamics with known graphs, for measuring graph and binding recovery.

Every object has ``n`` attributes; attributes 0 and 1 are a position. Each class draws its own sparse class
template graph; an attribute is one of four kinds:

- position (0 and 1): ``s' = 0.8 s + 0.3 u`` (held near the centre, so that it never sticks to a wall)
- static (a colour, say): ``s' = s``
- decaying: ``s' = 0.6 s + 0.5 u``
- driven (no self edge): ``s' = 0.8 u``

plus Gaussian noise, where ``u = sum_j w_j tanh(s_j)`` over the attribute's parents, plus the bound action's
effect part (when the class template has the action edge), the object's latent parameter (theta edge) and,
when objects are in contact, the other object's ``tanh(s_j)`` through the interaction pattern of the two
classes. The effects add up outside the nonlinearity so that every true edge stays detectable: with one
``tanh`` around the whole sum, a strong parent saturated it and hid a weak one (an edge then explained
under 0.1 nats of the next state, and step 1 dropped it in every setting we tried).

An action is ``(pick_x, pick_y, effect_1, ..., effect_d)``: it acts on the object nearest to the pick point
(the known action binding). The data policy draws pick points uniformly, so that in single-object data the
pick point says nothing about the object's state. The reward sums, over
objects, ``tanh`` of the reward parents plus, for the bound object, the action effect when the class has
the action -> reward edge.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data.datasets import SCHEMA_VERSION, write_dataset
from worldmodel.graphs import ClassTemplateGraph, DAFTGraphs, InteractionPatternGraph

BOX = 2.5  # half-width of the rendered area, attribute units
CONTACT_RADIUS = 0.5  # position distance under which two objects interact, attribute units
PICK_RANGE = 2.0  # pick points are uniform in [-PICK_RANGE, PICK_RANGE]^2, attribute units
INTERACTION_GAIN = 4.0  # interaction weights are this many times the template ones: a contact is rare, so a weak
# effect would explain too little of the data to be found
NOISE = 0.2  # std of the transition noise on non-static attributes (it keeps every attribute varying on its own), attribute units
KINDS = ("position", "static", "decaying", "driven")
IMAGE_SIZE = 32  # side of the rendered frames, pixels


@dataclass(frozen=True, eq=False)
class SyntheticWorld:
    """Ground truth of a synthetic DAFT-MDP; build one with ``SyntheticWorld.sample``."""

    kinds: np.ndarray  # (k, n) int, index into KINDS
    parents: np.ndarray  # (k, n, n) float32, [class, target, source] weights, self edges excluded
    action_weights: np.ndarray  # (k, n, d) float32, effect part of the action -> attribute
    theta_weights: np.ndarray  # (k, n) float32
    reward_weights: np.ndarray  # (k, n) float32
    reward_action_weights: np.ndarray  # (k, d) float32
    interaction_weights: np.ndarray  # (k, k, n, n) float32, [receiver class, sender class, target, source]

    @property
    def num_classes(self) -> int:
        return self.kinds.shape[0]

    @property
    def num_attributes(self) -> int:
        return self.kinds.shape[1]

    @property
    def effect_dim(self) -> int:
        return self.action_weights.shape[2]

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return ("px", "py", *(f"s{a}" for a in range(2, self.num_attributes)))

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(f"class{c}" for c in range(self.num_classes))

    @classmethod
    def sample(
        cls,
        seed: int,
        num_classes: int = 3,
        num_attributes: int = 5,
        effect_dim: int = 2,
        theta: bool = False,
        interactions: bool = False,
    ) -> SyntheticWorld:
        """Draw random sparse class template graphs (and, optionally, theta edges and interaction patterns)."""
        if num_attributes < 3:
            raise ValueError(f"num_attributes must be at least 3 (two position attributes), got {num_attributes}")
        rng = np.random.default_rng(seed)
        k, n, d = num_classes, num_attributes, effect_dim

        def weights(shape: tuple[int, ...]) -> np.ndarray:
            return (rng.choice([-1.0, 1.0], size=shape) * rng.uniform(0.6, 1.2, size=shape)).astype(np.float32)

        kinds = np.zeros((k, n), dtype=np.int64)
        parents = np.zeros((k, n, n), dtype=np.float32)
        action = np.zeros((k, n, d), dtype=np.float32)
        theta_w = np.zeros((k, n), dtype=np.float32)
        for c in range(k):
            kinds[c, 2:] = rng.choice([1, 2, 3], size=n - 2, p=[0.25, 0.45, 0.3])
            if not (kinds[c, 2:] != 1).any():  # a position needs a non-static attribute to move it
                kinds[c, 2] = 2
            movers = [a for a in range(2, n) if kinds[c, a] != 1]
            for a in range(n):
                if kinds[c, a] == 1:
                    continue
                pool = movers if a < 2 else [j for j in range(n) if j != a]
                for j in rng.choice(pool, size=min(len(pool), int(rng.integers(1, 3))), replace=False):
                    parents[c, a, j] = weights(())
            dynamic = [a for a in range(n) if kinds[c, a] != 1]
            hit = rng.choice(dynamic, size=min(len(dynamic), int(rng.integers(1, 3))), replace=False)
            action[c, hit] = weights((len(hit), d))
            if theta:
                theta_w[c, rng.choice(dynamic)] = weights(())
        reward = np.zeros((k, n), dtype=np.float32)
        for c in range(k):
            reward[c, rng.choice(n, size=int(rng.integers(1, 3)), replace=False)] = weights(())
        reward_action = weights((k, d)) * (rng.random((k, 1)) < 0.5)
        inter = np.zeros((k, k, n, n), dtype=np.float32)
        if interactions:
            for c in range(k):
                for c2 in range(k):
                    target = rng.choice([a for a in range(n) if kinds[c, a] != 1])
                    # from a non-position attribute: two objects in contact have nearly the same position, so a
                    # position source would act like the receiver's own position and could not be told apart
                    inter[c, c2, target, rng.integers(2, n)] = INTERACTION_GAIN * weights(())
        return cls(kinds, parents, action, theta_w, reward, reward_action.astype(np.float32), inter)

    def graphs(self) -> DAFTGraphs:
        """The true class template graphs and interaction patterns."""
        names, templates = self.attribute_names, []
        for c, class_name in enumerate(self.class_names):
            state = self.parents[c] != 0
            np.fill_diagonal(state, self.kinds[c] != KINDS.index("driven"))
            templates.append(
                ClassTemplateGraph(
                    class_name, names, state, (self.action_weights[c] != 0).any(-1), self.theta_weights[c] != 0,
                    self.reward_weights[c] != 0, bool((self.reward_action_weights[c] != 0).any()),
                )
            )
        patterns = tuple(
            InteractionPatternGraph(self.class_names[c2], self.class_names[c], names, self.interaction_weights[c, c2] != 0)
            for c in range(self.num_classes)
            for c2 in range(self.num_classes)
            if self.interaction_weights[c, c2].any()
        )
        return DAFTGraphs(tuple(templates), patterns)

    def step(
        self, states: np.ndarray, classes: np.ndarray, valid: np.ndarray, theta: np.ndarray, action: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, float, int, np.ndarray]:
        """One transition of one scene: ``(next_states (K, n), reward, action_target, contacts (K, K))``."""
        c = np.where(valid, classes, 0)
        distance = np.linalg.norm(states[:, :2] - action[:2], axis=-1)  # (K,)
        target = int(np.argmin(np.where(valid, distance, np.inf)))
        bound = np.zeros((len(states), self.effect_dim), dtype=np.float32)
        bound[target] = action[2:]
        gaps = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=-1)  # (K, K)
        contacts = (gaps < CONTACT_RADIUS) & valid[:, None] & valid[None, :] & ~np.eye(len(states), dtype=bool)
        squashed = np.tanh(states)  # (K, n)
        drive = np.einsum("knj,kj->kn", self.parents[c], squashed)
        drive += np.einsum("knd,kd->kn", self.action_weights[c], bound) + self.theta_weights[c] * theta[:, None]
        drive += np.einsum("kmnj,km,mj->kn", self.interaction_weights[c[:, None], c[None, :]], contacts, squashed)
        kind = self.kinds[c]  # (K, n)
        noise = rng.normal(0.0, NOISE, size=states.shape)
        new = np.select(
            [kind == 0, kind == 1, kind == 2],
            [0.8 * states + 0.3 * drive + noise, states, 0.6 * states + 0.5 * drive + noise],
            0.8 * drive + noise,
        )
        rewards = (self.reward_weights[c] * np.tanh(states)).sum(-1) + (self.reward_action_weights[c] * bound).sum(-1)
        new = np.where(valid[:, None], new, 0.0).astype(np.float32)
        return new, float((rewards * valid).sum()), target, contacts

    def generate(
        self, episodes: int, steps: int, num_objects: int | tuple[int, int], seed: int, max_objects: int | None = None,
        theta_range: tuple[float, float] | None = None, episodes_per_scene: int = 1,
    ) -> dict[str, np.ndarray]:
        """Random-policy trajectories in the row layout of ``data/datasets/schema.py`` (without images), with
        ``episode_ends`` and ``episodes_per_scene`` (a 0-d array) for ``write_hdf5``.

        ``num_objects`` is a count or an inclusive ``(low, high)`` range drawn per scene. Each object's latent
        parameter is uniform on [-1, 1]; with ``theta_range = (low, high)`` its magnitude is uniform on that range
        instead, with a random sign (``(1.0, 1.5)``: values never seen in the default range). A scene is
        ``episodes_per_scene`` consecutive episodes of the same objects (count, classes, parameters) from new
        start states: the few trajectories that adaptation (``DAFTWorldModel.infer``) reads.
        """
        low, high = (num_objects, num_objects) if isinstance(num_objects, int) else num_objects
        if not 1 <= low <= high:
            raise ValueError(f"num_objects must be a positive count or range, got {num_objects}")
        if theta_range is not None and not 0 <= theta_range[0] <= theta_range[1]:
            raise ValueError(f"theta_range must be magnitudes 0 <= low <= high, got {theta_range}")
        if episodes_per_scene < 1 or episodes % episodes_per_scene:
            raise ValueError(f"episodes ({episodes}) must be a positive multiple of episodes_per_scene ({episodes_per_scene})")
        rng = np.random.default_rng(seed)
        K, n = max_objects or high, self.num_attributes
        rows = episodes * (steps + 1)
        out = {
            "objects": np.zeros((rows, K, n), np.float32), "valid": np.zeros((rows, K), bool),
            "classes": np.full((rows, K), -1, np.int64), "actions": np.zeros((rows, 2 + self.effect_dim), np.float32),
            "rewards": np.zeros(rows, np.float32), "terminated": np.zeros(rows, bool),
            "truncated": np.zeros(rows, bool), "contacts": np.zeros((rows, K, K), bool),
            "action_targets": np.full(rows, -1, np.int64), "theta": np.zeros((rows, K), np.float32),
        }
        for e in range(episodes):
            new_scene = e % episodes_per_scene == 0  # the draws keep their order, so one episode per scene is as before
            if new_scene:
                m = int(rng.integers(low, high + 1))
                valid = np.arange(K) < m
                classes = np.where(valid, rng.integers(self.num_classes, size=K), -1)
            states = np.where(valid[:, None], rng.uniform(-1.5, 1.5, size=(K, n)), 0.0).astype(np.float32)
            if new_scene:
                theta = (rng.uniform(-1.0, 1.0, size=K) if theta_range is None
                         else rng.uniform(*theta_range, size=K) * rng.choice([-1.0, 1.0], size=K))
                theta = np.where(valid, theta, 0.0).astype(np.float32)
            for t in range(steps + 1):
                row = e * (steps + 1) + t
                out["objects"][row], out["valid"][row], out["classes"][row] = states, valid, classes
                out["theta"][row] = theta
                if t == steps:
                    break
                action = np.concatenate([rng.uniform(-PICK_RANGE, PICK_RANGE, 2), rng.uniform(-1, 1, self.effect_dim)])
                action = action.astype(np.float32)
                states, reward, target, contacts = self.step(states, classes, valid, theta, action, rng)
                out["actions"][row], out["rewards"][row] = action, reward
                out["action_targets"][row], out["contacts"][row] = target, contacts
                out["truncated"][row] = t == steps - 1
        out["episode_ends"] = np.arange(1, episodes + 1, dtype=np.int64) * (steps + 1)
        out["episodes_per_scene"] = np.asarray(episodes_per_scene)
        return out


def render(objects: np.ndarray, valid: np.ndarray, classes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of objects as squares at their positions: ``(images (N, S, S, 3) uint8, masks (N, S, S) uint8)``."""
    palette = np.array([[230, 60, 60], [60, 160, 230], [90, 200, 90], [230, 200, 60], [180, 90, 220]], np.uint8)
    N, K = valid.shape
    images = np.zeros((N, IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
    masks = np.zeros((N, IMAGE_SIZE, IMAGE_SIZE), np.uint8)
    pixels = np.clip(((objects[..., :2] + BOX) / (2 * BOX) * (IMAGE_SIZE - 1)).round().astype(int), 1, IMAGE_SIZE - 2)
    for row, k in zip(*np.nonzero(valid)):
        x, y = pixels[row, k]
        masks[row, IMAGE_SIZE - 1 - y - 1 : IMAGE_SIZE - y + 1, x - 1 : x + 2] = k + 1
        images[row][masks[row] == k + 1] = palette[classes[row, k] % len(palette)]
    return images, masks


def write_hdf5(path: str | Path, world: SyntheticWorld, arrays: dict[str, np.ndarray], seed: int) -> None:
    """Write ``generate`` output as a daft-rl trajectory file (``data/datasets/schema.py``), with rendered frames.

    The per-object latent parameters go in the extra dataset ``theta`` (N, K), the true graphs in the file
    attribute ``true_graphs`` (JSON) and the scene size in ``generator`` (JSON: ``episodes_per_scene``).
    """
    images, masks = render(arrays["objects"], arrays["valid"], arrays["classes"])
    per_scene = int(arrays.get("episodes_per_scene", 1))
    rows = {"images": images, "masks": masks,
            **{k: v for k, v in arrays.items() if k not in ("episode_ends", "episodes_per_scene")}}
    bounds = np.concatenate([[0], arrays["episode_ends"]])
    episodes = [{key: value[a:b] for key, value in rows.items()} for a, b in zip(bounds[:-1], bounds[1:])]
    attrs = {
        "schema_version": SCHEMA_VERSION, "env_id": "daft/Synthetic-v0", "seed": seed,
        "env_options": json.dumps({"num_classes": world.num_classes, "num_attributes": world.num_attributes}),
        "attribute_names": json.dumps(world.attribute_names), "class_names": json.dumps(world.class_names),
        "true_graphs": json.dumps(world.graphs().to_dict()),
        "generator": json.dumps({"policy": "uniform-pick-and-effect", "episodes": len(episodes), "episodes_per_scene": per_scene}),
    }
    write_dataset(path, episodes, attrs)
