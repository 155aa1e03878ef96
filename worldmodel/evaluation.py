"""Scoring shared by the world-model benchmarks: the step-2.2 synthetic worlds and their held-out splits, episode
reshaping, the linear read-out of theta that every theta score is set against, and open-loop errors per attribute.
No Lightning: everything here works on ``DAFTWorldModel`` and plain arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from einops import rearrange, reduce

from worldmodel.api import DAFTWorldModel
from worldmodel.metrics import theta_correlation
from worldmodel.spec import DataSpec
from worldmodel.synthetic import SyntheticWorld, write_hdf5

CLASSES, ATTRIBUTES, STEPS = 2, 4, 20  # per world; steps per episode
WINDOW3, BATCH3 = 8, 64  # step 2.2's training windows: steps per window, windows per batch
UNSEEN_THETA = (1.0, 1.5)  # |theta| of the held-out split with unseen parameter values
FEW = 3  # trajectories per scene of the held-out split that infer reads together
ABLATIONS = {"DAFT": {}, "no dynamic graph": {"dynamic_edges": False},
             "no pattern factorisation": {"pattern_factorisation": False}, "no latent parameters": {"latent_parameters": False}}

def episodes_per_scene(split: str) -> int:
    """Trajectories per scene of a file written by ``make_world``: ``FEW`` for ``test_few``, else one."""
    return FEW if split == "test_few" else 1


def by_episode(arrays: dict[str, np.ndarray], episodes: int, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The generator's flat per-frame ``arrays`` of ``keys``, split into ``episodes`` equal episodes (E, T + 1, ...)."""
    return {key: rearrange(arrays[key], "(e t) ... -> e t ...", e=episodes) for key in keys}


def by_scene(arrays: dict[str, np.ndarray], scenes: int, per_scene: int, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``by_episode`` grouped into scenes of ``per_scene`` consecutive episodes: (scenes, per_scene, T + 1, ...)."""
    return {key: rearrange(value, "(e n) ... -> e n ...", n=per_scene)
            for key, value in by_episode(arrays, scenes * per_scene, keys).items()}


def trajectory_features(objects: np.ndarray) -> np.ndarray:
    """Trajectories (..., T + 1, K, n) -> per-object features (..., K, F): the means over time of
    ``[s, s' - s, tanh s]``, the standard deviations of ``[s, tanh s]``, and a bias."""
    s, after = objects[..., :-1, :, :], objects[..., 1:, :, :]
    bias = np.ones((*objects.shape[:-3], objects.shape[-2], 1))
    return np.concatenate([np.concatenate([s, after - s, np.tanh(s)], -1).mean(-3),
                           np.concatenate([s, np.tanh(s)], -1).std(-3), bias], -1)


def linear_reference(train: tuple[np.ndarray, ...], test: tuple[np.ndarray, ...]) -> dict[int, float]:
    """Per-class correlation (``theta_correlation``) on ``test`` of a least-squares read-out fitted on ``train``;
    each is ``(features (n, F), true parameter (n,), class (n,))`` of the present objects."""
    (x, y, c), (x_test, y_test, c_test) = train, test
    predicted = np.zeros_like(y_test)
    for k in np.unique(c_test):
        weights = np.linalg.lstsq(x[c == k], y[c == k], rcond=None)[0]
        predicted[c_test == k] = x_test[c_test == k] @ weights
    return theta_correlation(predicted, y_test, c_test)


def make_world(
    seed: int, out: Path, episodes: int, test_episodes: int, scene_episodes: int = 1, episodes3: int | None = None
) -> tuple[SyntheticWorld, dict, dict]:
    """The seed's world and its files (written once): ``(world, paths, held-out arrays)``; training files of 2 to 3
    objects, held out ``test`` (2 to 3 objects, new scenes), ``test4`` (4 objects, a count never trained on),
    ``test_theta`` (2 to 3 objects whose |theta| is in [1, 1.5], values never trained on: training draws [-1, 1])
    and ``test_few`` (2 to 3 objects, ``FEW`` episodes per scene). ``paths["step22"]`` is step 2.2's training
    file: ``multi`` itself, or with ``scene_episodes > 1`` or ``episodes3`` other than ``episodes`` a file of
    ``episodes3`` episodes in scenes of ``scene_episodes``."""
    out.mkdir(parents=True, exist_ok=True)
    world = SyntheticWorld.sample(seed, num_classes=CLASSES, num_attributes=ATTRIBUTES, theta=True, interactions=True)
    # name: (objects, data seed, theta range, episodes, episodes per scene)
    specs = {"single": (1, 1000, None, episodes, 1), "multi": ((2, 3), 2000, None, episodes, 1),
             "test": ((2, 3), 3000, None, test_episodes, 1), "test4": (4, 4000, None, test_episodes, 1),
             "test_theta": ((2, 3), 5000, UNSEEN_THETA, test_episodes, 1),
             "test_few": ((2, 3), 6000, None, test_episodes * FEW, FEW)}
    episodes3 = episodes if episodes3 is None else episodes3
    scenes = f"multi_{episodes3}_scenes{scene_episodes}"  # named by its size, so that --resume never reads another
    if (episodes3, scene_episodes) != (episodes, 1):
        specs[scenes] = ((2, 3), 2000, None, episodes3, scene_episodes)
    files, test_arrays = {}, {}
    for name, (objects, data_seed, theta_range, count, per_scene) in specs.items():
        arrays = world.generate(count, STEPS, objects, data_seed + seed, max_objects=4 if name == "test4" else 3,
                                theta_range=theta_range, episodes_per_scene=per_scene)
        files[name] = str(out / f"{name}.h5")
        if name.startswith("test"):
            test_arrays[name] = arrays
        if not Path(files[name]).exists():
            write_hdf5(files[name], world, arrays, data_seed + seed)
    files["step22"] = files.get(scenes, files["multi"])
    return world, files, test_arrays


def scene_theta(model: DAFTWorldModel, ep: dict[str, torch.Tensor], context: int) -> torch.Tensor | None:
    """Each scene's theta (E, K, D) from its first ``context`` steps (``infer``), None without latent parameters."""
    if not (model.has_interactions and model.core.latent_parameters):
        return None
    classes = ep["classes"][:, context]
    return torch.stack([model.infer(ep["objects"][e, None, : context + 1], classes[e], ep["valid"][e, None, : context + 1],
                                    ep["actions"][e, None, :context]).theta for e in range(len(classes))])


def attribute_errors(predicted: torch.Tensor, ep: dict[str, torch.Tensor], context: int, horizon: int, spec: DataSpec) -> torch.Tensor:
    """(n,) per attribute: the squared error of the last predicted state (E, K, S), standardised with ``spec``,
    over the attribute's numbers and the objects present at both ends of the open loop (slots can come and go in
    pixel mode)."""
    error = ((predicted - ep["objects"][:, context + horizon]) / torch.tensor(spec.state_std)) ** 2  # (E, K, S)
    present = ep["valid"][:, context] & ep["valid"][:, context + horizon]  # (E, K)
    return reduce(error[present], "o (n d) -> n", "mean", d=spec.attribute_dim)


def final_error(predicted: torch.Tensor, ep: dict[str, torch.Tensor], context: int, horizon: int, spec: DataSpec) -> float:
    """The mean of ``attribute_errors``, every number of the state weighed alike."""
    return float(attribute_errors(predicted, ep, context, horizon, spec).mean())


def predicted_state(model: DAFTWorldModel, ep: dict[str, torch.Tensor], context: int, horizon: int) -> torch.Tensor:
    """(E, K, S) in data units: the state ``horizon`` steps after the first ``context`` steps of the episodes
    ``ep`` (E, T + 1, ...), predicted open loop from the actions."""
    classes, valid = ep["classes"][:, context], ep["valid"][:, context]  # (E, K)
    predicted, _ = model.rollout(ep["objects"][:, context], classes, ep["actions"][:, context : context + horizon], valid,
                                 theta=scene_theta(model, ep, context))
    return predicted[:, -1]
