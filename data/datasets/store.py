"""Writing and checked opening of trajectory files (layout in ``schema.py``)."""

from __future__ import annotations

import json
import os
from importlib.metadata import PackageNotFoundError, version
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from data.errors import UserError
from data.datasets.schema import EPISODE_ENDS, OPTIONAL_KEYS, ROW_KEYS, SCHEMA_VERSION


class DatasetError(UserError):
    """A trajectory file that is missing, unreadable, of another schema, or inconsistent."""


def _package_version() -> str:
    try:
        return version("daft-rl")
    except PackageNotFoundError:
        return "unknown"


def _chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    # About 64 KiB per chunk along time: small enough that a random frame costs little to decompress.
    row_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * itemsize)
    return (max(1, min(shape[0], 65536 // row_bytes)), *shape[1:])


def write_dataset(path: str | os.PathLike, episodes: Sequence[Mapping[str, np.ndarray]], attrs: dict[str, Any]) -> None:
    """Concatenate ``episodes`` (mappings of per-row arrays, read one at a time) into ``path``, atomically.

    The file is written under a temporary name and renamed when complete, so an existing ``path`` survives a
    kill mid-write. Missing parent folders are created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = episodes[0]
    lengths = np.array([len(ep["rewards"]) for ep in episodes], np.int64)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w", rdcc_nbytes=64 << 20) as f:
        dsets = {}
        for key in first:
            shape = (int(lengths.sum()), *first[key].shape[1:])
            dtype = first[key].dtype
            dsets[key] = f.create_dataset(key, shape=shape, dtype=dtype, chunks=_chunks(shape, dtype.itemsize), compression="gzip", compression_opts=1, shuffle=True)
        starts = np.concatenate([[0], np.cumsum(lengths)])
        for start, stop, ep in zip(starts[:-1], starts[1:], episodes):
            for key, dset in dsets.items():
                dset[start:stop] = ep[key]
        f.create_dataset(EPISODE_ENDS, data=starts[1:])
        f.attrs.update({"package_version": _package_version(), **attrs})
    os.replace(tmp, path)


def open_checked(path: str | os.PathLike) -> h5py.File:
    """Open a trajectory file read-only, raising ``DatasetError`` with a one-line reason if it is not valid."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise DatasetError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {err}") from None
    try:
        _validate(f)
    except DatasetError as err:
        f.close()
        raise DatasetError(f"{path}: {err}") from None
    return f


def read_attrs(path: str | os.PathLike) -> dict[str, Any]:
    """The file attributes of a valid trajectory file."""
    with open_checked(path) as f:
        return dict(f.attrs)


def _validate(f: h5py.File) -> None:
    found = f.attrs.get("schema_version")
    if found is None:
        raise DatasetError("not a daft-rl trajectory file (no schema_version attribute)")
    if int(found) != SCHEMA_VERSION:
        raise DatasetError(f"schema version {int(found)}, this daft-rl reads version {SCHEMA_VERSION}")
    missing = [k for k in (*ROW_KEYS, EPISODE_ENDS) if k not in f and k not in OPTIONAL_KEYS]
    if missing:
        raise DatasetError(f"missing datasets {missing}")
    try:
        ends = f[EPISODE_ENDS][()]
        rows = {k: f[k].shape[0] for k in f if k != EPISODE_ENDS}
        json.loads(f.attrs["attribute_names"]), json.loads(f.attrs["class_names"]), json.loads(f.attrs["env_options"])
    except (OSError, KeyError, ValueError) as err:
        raise DatasetError(f"unreadable metadata (truncated or corrupt?): {err}") from None
    if len(set(rows.values())) != 1:
        raise DatasetError(f"datasets disagree on the number of rows: {rows}")
    if len(ends) == 0 or np.any(np.diff(ends) <= 0) or ends[-1] != next(iter(rows.values())):
        raise DatasetError("episode_ends does not match the rows")
