"""The perception feature file: per-object features of a trajectory file, written by ``daft-perception encode``.

A feature file is a trajectory file (``schema.py``) with every dataset of its source copied as it is, plus:

===================  ======================  ============================================================
dataset              shape / dtype           meaning
===================  ======================  ============================================================
``slots``            (N, K, D) float32       feature vector of slot k: ``D / attribute_dim`` attributes
``slot_masks``       (N, K, H, W) float16    mask of slot k, summing to ~1 over K; the largest slot of a
                                             pixel is the model's (ties broken as the model broke them)
``slot_classes``     (N, K) int64            predicted class (index into ``class_names``), -1 empty
``matched_objects``  (N, K) int64            ground-truth object matched to slot k (Hungarian on mask IoU),
                                             -1 none (or no ground truth in the source)
===================  ======================  ============================================================

File attributes: the source's, and ``format`` (``FEATURES_FORMAT``), ``format_version``, and the fields of
``FeatureLayout``: ``num_slots``, ``slot_dim``, ``attribute_dim``, ``resolution`` (H, W), ``encoding``
(``frame``: each frame alone, slot order arbitrary; ``sequence``: each episode as one sequence, slot k follows one
object through it), ``model_class``, ``checkpoint``, ``source`` and ``has_ground_truth``.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import h5py
import numpy as np

from data.datasets.schema import EPISODE_ENDS
from data.datasets.store import DatasetError, open_checked

FEATURES_FORMAT = "daft-perception-features"
FEATURES_VERSION = 3

SLOTS, SLOT_MASKS, SLOT_CLASSES, MATCHED_OBJECTS = "slots", "slot_masks", "slot_classes", "matched_objects"
#: The datasets a feature file adds to its source, with their dtypes.
FEATURE_DTYPES = {SLOTS: np.float32, SLOT_MASKS: np.float16, SLOT_CLASSES: np.int64, MATCHED_OBJECTS: np.int64}
FEATURE_KEYS = tuple(FEATURE_DTYPES)
#: What makes the objects of a world model the slots (``worldmodel`` pixel mode).
SLOT_KEYS = (SLOT_CLASSES, MATCHED_OBJECTS)
#: How the slots were encoded: each frame alone (slot order arbitrary), or each episode as one sequence.
ENCODINGS = {"frame": "each frame alone, slot order arbitrary", "sequence": "each episode as a sequence, slot k following one object"}


def default_attribute_dim(slot_dim: int) -> int:
    """Four numbers per attribute (a 64-d slot read as 16 attributes) where four divide the slot, else one."""
    return 4 if slot_dim % 4 == 0 else 1


@dataclass(frozen=True)
class FeatureLayout:
    """What a feature file holds and how its slot vectors split into attributes."""

    num_slots: int
    slot_dim: int
    attribute_dim: int
    resolution: tuple[int, int]  # (H, W) of the slot masks
    encoding: str  # one of ENCODINGS
    model_class: str
    checkpoint: str = ""
    source: str = ""
    has_ground_truth: bool = False

    def __post_init__(self) -> None:
        if self.encoding not in ENCODINGS:
            raise DatasetError(f"encoding {self.encoding!r} is none of {sorted(ENCODINGS)}")
        if self.attribute_dim < 1 or self.slot_dim % self.attribute_dim:
            raise DatasetError(f"slots of {self.slot_dim} numbers do not split into attributes of {self.attribute_dim}; "
                               f"pick an attribute_dim that divides {self.slot_dim}")

    @property
    def num_attributes(self) -> int:
        return self.slot_dim // self.attribute_dim

    def shapes(self, rows: int) -> dict[str, tuple[int, ...]]:
        """The shape of each feature dataset in a file of ``rows`` rows."""
        k = self.num_slots
        return {SLOTS: (rows, k, self.slot_dim), SLOT_MASKS: (rows, k, *self.resolution), SLOT_CLASSES: (rows, k), MATCHED_OBJECTS: (rows, k)}

    def to_attrs(self) -> dict:
        return {"format": FEATURES_FORMAT, "format_version": FEATURES_VERSION, **asdict(self), "resolution": list(self.resolution)}

    @classmethod
    def from_attrs(cls, attrs: dict) -> FeatureLayout:
        try:
            return cls(int(attrs["num_slots"]), int(attrs["slot_dim"]), int(attrs["attribute_dim"]),
                       tuple(int(v) for v in attrs["resolution"]), str(attrs["encoding"]), str(attrs["model_class"]),
                       str(attrs.get("checkpoint", "")), str(attrs.get("source", "")), bool(attrs.get("has_ground_truth", False)))
        except KeyError as err:
            raise DatasetError(f"feature file without the layout attribute {err}") from None


def argmax_safe(masks: np.ndarray) -> np.ndarray:
    """Masks (..., K, H, W) in float16, with every pixel's largest slot still strictly the largest.

    Rounding alone would tie near-equal slots (at 8 bits the top two of an untrained model tie on about a third of
    the foreground), and an argmax over the stored masks would then score another segmentation than the model's.
    """
    masks = np.asarray(masks, np.float32)
    winner = masks.argmax(-3)[..., None, :, :]  # (..., 1, H, W)
    stored = masks.astype(np.float16)
    top = np.take_along_axis(stored, winner, -3)
    rest = stored.copy()
    np.put_along_axis(rest, winner, -np.inf, -3)
    runner_up = rest.max(-3, keepdims=True)
    # A winner that rounded onto (or below) the runner-up moves up by one float16 step above it.
    fixed = np.where(top > runner_up, top, np.nextafter(runner_up, np.float16(np.inf)))
    np.put_along_axis(stored, winner, fixed, -3)
    return stored


def slot_ids(masks: np.ndarray) -> np.ndarray:
    """(..., H, W) int64 the slot owning each pixel of stored masks (..., K, H, W), as the model assigned it."""
    return np.asarray(masks).argmax(-3)


class FeatureWriter:
    """Writes a feature file beside a copy of its source, atomically.

    ``with FeatureWriter(out, source, layout) as w: w.write(start, slots, masks, classes, matched)`` for each run of
    rows; on leaving the block the source's datasets and attributes are copied and the file is renamed into place,
    so a kill or an error never leaves a partial ``out`` (an existing one survives).
    """

    def __init__(self, out: str | os.PathLike, source: str | os.PathLike, layout: FeatureLayout) -> None:
        self.out, self.source, self.layout = Path(out), Path(source), layout
        self.tmp = self.out.with_name(self.out.name + ".tmp")

    def __enter__(self) -> FeatureWriter:
        with open_checked(self.source) as src:
            rows = int(src[EPISODE_ENDS][-1])
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.file = h5py.File(self.tmp, "w")
        for key, shape in self.layout.shapes(rows).items():
            # Chunks of a few rows: the world model reads slots whole, views read a few frames of masks.
            self.file.create_dataset(key, shape, FEATURE_DTYPES[key], chunks=(min(rows, 16 if key == SLOT_MASKS else 64), *shape[1:]),
                                     compression="lzf" if key == SLOT_MASKS else None)
        return self

    def write(self, start: int, slots: np.ndarray, masks: np.ndarray, classes: np.ndarray, matched: np.ndarray) -> None:
        """Rows ``start`` on: ``slots`` (T, K, D), ``masks`` (T, K, H, W) in [0, 1], ``classes`` and ``matched`` (T, K)."""
        stop = start + len(slots)
        self.file[SLOTS][start:stop] = slots
        self.file[SLOT_MASKS][start:stop] = argmax_safe(masks)
        self.file[SLOT_CLASSES][start:stop] = classes
        self.file[MATCHED_OBJECTS][start:stop] = matched

    def __exit__(self, kind, error, traceback) -> None:
        try:
            if error is None:
                with h5py.File(self.source, "r") as src:
                    for key in src:
                        if key not in FEATURE_KEYS:  # an encoded source's own slots are replaced
                            src.copy(src[key], self.file, name=key)  # as stored, without decoding in memory
                    self.file.attrs.update(src.attrs)
                self.file.attrs.update(self.layout.to_attrs())
        finally:
            self.file.close()
        if error is None:
            os.replace(self.tmp, self.out)
        else:
            self.tmp.unlink(missing_ok=True)


def feature_layout(f: h5py.File) -> FeatureLayout | None:
    """The layout of an open trajectory file that is a feature file, None for one that is not (no ``format``).

    Raises ``DatasetError`` for a file of another kind or version, or whose datasets disagree with its layout.
    """
    kind = f.attrs.get("format")
    if kind is None:
        return None
    if kind != FEATURES_FORMAT:
        raise DatasetError(f"{f.filename}: a {kind!r} file, not a {FEATURES_FORMAT!r} one")
    version = int(f.attrs.get("format_version", -1))
    if version != FEATURES_VERSION:
        raise DatasetError(f"{f.filename}: feature format version {version}, this daft-rl reads version {FEATURES_VERSION}; "
                           "encode it again with daft-perception encode")
    layout = FeatureLayout.from_attrs(dict(f.attrs))
    rows = int(f[EPISODE_ENDS][-1])
    for key, shape in layout.shapes(rows).items():
        if key not in f or f[key].shape != shape or f[key].dtype != FEATURE_DTYPES[key]:
            found = (f[key].shape, str(f[key].dtype)) if key in f else "nothing"
            raise DatasetError(f"{f.filename}: {key} should be {shape} {np.dtype(FEATURE_DTYPES[key])}, found {found}")
    return layout


def open_features(path: str | os.PathLike, encoding: str | None = None) -> tuple[h5py.File, FeatureLayout]:
    """Open a feature file read-only with its layout; ``encoding`` (if given) is the one the caller needs.

    Raises ``DatasetError`` with a one-line reason for anything that is not such a file.
    """
    f = open_checked(path)
    try:
        layout = feature_layout(f)
        if layout is None:
            raise DatasetError(f"{path}: a trajectory file without features; write them with daft-perception encode")
        if encoding is not None and layout.encoding != encoding:
            raise DatasetError(f"{path}: encoded {ENCODINGS[layout.encoding]}; this needs {ENCODINGS[encoding]}")
    except DatasetError:
        f.close()
        raise
    return f, layout


def read_layout(path: str | os.PathLike) -> FeatureLayout:
    """The layout of the feature file at ``path`` (checked as ``open_features`` does)."""
    f, layout = open_features(path)
    f.close()
    return layout

