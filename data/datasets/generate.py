"""Generate a trajectory dataset, resumably and in parallel.

Every finished episode is written to its own ``.npz`` file in ``OUT.parts/`` (written to a temporary name, then
renamed, so a kill never leaves a half-written episode behind). When all episodes exist they are merged, in
episode order, into ``OUT`` (again through a temporary file and a rename), and the parts are removed. A rerun of
the same command after a kill skips the episodes already on disk; since each episode's randomness comes from
``(seed, episode index)`` alone, the result equals an uninterrupted run with any number of workers. A run holds
the output's lock (:class:`data.output.OutputLock`) from its first check to the merge, so a second run on the same
``OUT`` (and its ``OUT.parts``) is refused instead of mixing its episodes in.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import data  # noqa: F401  (registers the scene ids in spawned workers)
from data.datasets.episode import collect_episode, episode_seeds
from data.datasets.schema import SCHEMA_VERSION
from data.datasets.store import DatasetError, read_attrs, write_dataset
from data.errors import UserError, worker_pool
from data.output import OutputError, OutputLock


@dataclass(frozen=True)
class GenerationSettings:
    """Everything that determines a dataset's content; two runs with equal settings give equal files."""

    env_id: str
    options: dict[str, Any]
    episodes: int
    steps: int
    seed: int
    #: Options sampled per episode from these values (e.g. ``{"num_blocks": [2, 3, 4]}``), on top of ``options``.
    #: A key naming several options, ``"a,b"``, draws them jointly from value lists, e.g. ``[[1, 0], [0, 1]]``.
    option_choices: dict[str, list] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.steps < 1:
            raise UserError(f"--episodes and --steps must be at least 1, got {self.episodes} and {self.steps}")
        json.dumps(asdict(self))  # options must survive a round trip through the file's attributes

    def options_of(self, episode: int) -> dict[str, Any]:
        """The scene options of one episode (``options`` plus one draw from each of ``option_choices``)."""
        _, _, option_rng = episode_seeds(self.seed, episode)
        drawn = {k: values[option_rng.integers(len(values))] for k, values in sorted(self.option_choices.items())}
        return {**self.options, **_spread(drawn)}

    def largest_options(self) -> dict[str, Any]:
        largest = {k: [max(column) for column in zip(*v)] if "," in k else max(v) for k, v in self.option_choices.items()}
        return {**self.options, **_spread(largest)}


def _spread(drawn: dict[str, Any]) -> dict[str, Any]:
    """``{"a,b": [1, 2]}`` -> ``{"a": 1, "b": 2}``; single keys unchanged."""
    out = {}
    for key, value in drawn.items():
        out.update(zip(key.split(","), value, strict=True) if "," in key else {key: value})
    return out


_SCENES: dict[str, gym.Env] = {}  # one scene per option set in each worker process


def _scene(env_id: str, options: dict[str, Any]) -> gym.Env:
    key = json.dumps([env_id, options], sort_keys=True)
    if key not in _SCENES:
        _SCENES[key] = gym.make(env_id, disable_env_checker=True, **options)
    return _SCENES[key]


def _part_path(parts: Path, episode: int) -> Path:
    return parts / f"episode_{episode:07d}.npz"


def _write_episode(job: tuple[GenerationSettings, int, int, str]) -> int:
    settings, episode, max_objects, parts = job
    scene_seed, policy_rng, _ = episode_seeds(settings.seed, episode)
    env = _scene(settings.env_id, settings.options_of(episode))
    rows = collect_episode(env, scene_seed, policy_rng, settings.steps, max_objects)
    final = _part_path(Path(parts), episode)
    tmp = final.with_name(final.stem + f".tmp{os.getpid()}.npz")
    np.savez(tmp, **rows)
    os.replace(tmp, final)
    return len(rows["images"])


def _load_episode(path: Path) -> dict[str, np.ndarray] | None:
    """The episode stored at ``path``, or None if it is missing or unreadable (it is then generated again)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return None


def _is_finished(path: Path) -> bool:
    """Whether ``path`` holds a readable episode; reads the zip directory and one small array, not the images."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return len(npz["rewards"]) > 0
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
        return False


class _Parts(Sequence):
    """The finished episodes of a run, read from disk one at a time while merging."""

    def __init__(self, parts: Path, episodes: int) -> None:
        self.parts, self.episodes = parts, episodes

    def __len__(self) -> int:
        return self.episodes

    def __getitem__(self, episode: int) -> dict[str, np.ndarray]:
        if not 0 <= episode < self.episodes:
            raise IndexError(episode)
        rows = _load_episode(_part_path(self.parts, episode))
        if rows is None:
            raise DatasetError(f"episode {episode} in {self.parts} is missing or damaged; delete it and rerun to regenerate it")
        return rows


def _check_resumable(out: Path, parts: Path, settings: GenerationSettings, overwrite: bool) -> bool:
    """Prepare ``parts`` for this run; return True if ``out`` is already the finished dataset."""
    wanted = json.loads(json.dumps(asdict(settings)))
    if out.exists() and not overwrite:
        try:
            existing = json.loads(read_attrs(out).get("generator", "{}")).get("settings")
        except DatasetError:
            existing = None
        if existing == wanted:
            return True
        raise DatasetError(f"{out} exists and was made with other settings; pass --overwrite to replace it")
    manifest = parts / "settings.json"
    if parts.exists():
        previous = json.loads(manifest.read_text()) if manifest.exists() else None
        if previous != wanted:
            if not overwrite:
                raise DatasetError(f"{parts} holds an interrupted run with other settings; pass --overwrite to discard it")
            shutil.rmtree(parts)
    parts.mkdir(parents=True, exist_ok=True)
    if not manifest.exists():
        tmp = manifest.with_suffix(".tmp")
        tmp.write_text(json.dumps(wanted, indent=1))
        os.replace(tmp, manifest)
    return False


def generate_dataset(settings: GenerationSettings, out: str | os.PathLike, workers: int = 1, overwrite: bool = False, progress: bool = True) -> Path:
    """Generate (or finish generating) the dataset ``out`` described by ``settings``; return its path."""
    out = Path(out)
    if out.is_dir():
        raise OutputError(f"--out {out} is a folder; give the .h5 file to write")
    try:  # bad options fail here, before any write
        largest = _scene(settings.env_id, settings.largest_options()).unwrapped
    except (ValueError, gym.error.Error) as error:
        raise UserError(f"{settings.env_id}: {error}") from None
    with OutputLock(out):
        return _generate(settings, out, largest, workers, overwrite, progress)


def _generate(settings: GenerationSettings, out: Path, largest: gym.Env, workers: int, overwrite: bool, progress: bool) -> Path:
    parts = out.with_name(out.name + ".parts")
    if _check_resumable(out, parts, settings, overwrite):
        print(f"{out} is already complete")
        return out
    max_objects = largest.max_objects
    todo = [e for e in range(settings.episodes) if not _is_finished(_part_path(parts, e))]
    jobs = [(settings, e, max_objects, str(parts)) for e in todo]
    # a with block: the bar is closed before an interruption's message, not printed again after it
    with tqdm(total=settings.episodes, initial=settings.episodes - len(todo), unit="episode", desc=out.name,
              disable=not progress) as bar:
        if workers > 1 and len(jobs) > 1:
            with worker_pool(workers) as pool:
                for _ in pool.imap_unordered(_write_episode, jobs):
                    bar.update()
        else:
            for job in jobs:
                _write_episode(job)
                bar.update()
    attrs = {
        "schema_version": SCHEMA_VERSION,
        "env_id": settings.env_id,
        "env_options": json.dumps(largest.options()),
        "seed": settings.seed,
        "generator": json.dumps({"policy": "exploration_action", "settings": asdict(settings)}),
        "attribute_names": json.dumps(list(largest.attribute_names)),
        "class_names": json.dumps(list(largest.class_names)),
        "class_attributes": json.dumps({c: list(a) for c, a in getattr(largest, "class_attributes", {}).items()}),
        "colour_names": json.dumps(list(getattr(largest, "colour_names", ()))),
    }
    write_dataset(out, _Parts(parts, settings.episodes), attrs)
    shutil.rmtree(parts)
    return out

