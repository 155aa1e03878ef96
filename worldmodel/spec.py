"""What a world model needs to know about its data: names, sizes, the action space and standardisation."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch

from data.errors import UserError

ACTION_KINDS = ("discrete", "continuous")
SPREAD_WARNING = 20.0  # std ratio (new data / training data) above which an attribute is flagged


@dataclass(frozen=True)
class DataSpec:
    """Layout of the symbolic (or per-object feature) inputs of a world model.

    Object states are ``n`` attributes of ``attribute_dim`` numbers each (1 for the ground-truth attributes of
    a dataset, e.g. 4 for a 64-d slot read as 16 attributes). Actions are ``action_size`` features: a one-hot
    of ``action_size`` choices for a discrete action space, the flattened vector for a continuous one.
    """

    attribute_names: tuple[str, ...]
    class_names: tuple[str, ...]
    attribute_dim: int
    action_kind: str
    action_size: int
    state_mean: tuple[float, ...]  # (n * attribute_dim,) in data units
    state_std: tuple[float, ...]  # (n * attribute_dim,)
    reward_mean: float
    reward_std: float
    #: The attributes each class has, in ``class_names`` order (a class's other attributes are padding that the
    #: model copies and no loss counts); empty: every class has every attribute.
    class_attributes: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "attribute_names", tuple(self.attribute_names))
        object.__setattr__(self, "class_names", tuple(self.class_names))
        object.__setattr__(self, "class_attributes", tuple(tuple(names) for names in self.class_attributes))
        if self.class_attributes:
            if len(self.class_attributes) != len(self.class_names):
                raise ValueError(f"class_attributes needs one list per class {self.class_names}")
            unknown = {a for names in self.class_attributes for a in names} - set(self.attribute_names)
            if unknown or not all(self.class_attributes):
                raise ValueError(f"class_attributes must name some of {self.attribute_names}, got {self.class_attributes}")
        object.__setattr__(self, "state_mean", tuple(float(x) for x in self.state_mean))
        object.__setattr__(self, "state_std", tuple(float(x) for x in self.state_std))
        if self.action_kind not in ACTION_KINDS:
            raise ValueError(f"action_kind must be one of {ACTION_KINDS}, got {self.action_kind!r}")
        if self.attribute_dim < 1 or self.action_size < 1 or not self.class_names or not self.attribute_names:
            raise ValueError(f"empty or non-positive sizes in {self}")
        if len(self.state_mean) != self.state_size or len(self.state_std) != self.state_size:
            raise ValueError(f"state_mean/state_std must have {self.state_size} entries")

    @property
    def num_attributes(self) -> int:
        return len(self.attribute_names)

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    def presence(self) -> torch.Tensor:
        """(k, n) bool: whether each class has each attribute."""
        if not self.class_attributes:
            return torch.ones(self.num_classes, self.num_attributes, dtype=torch.bool)
        return torch.tensor([[a in names for a in self.attribute_names] for names in self.class_attributes])

    @property
    def state_size(self) -> int:
        """Numbers per object: ``num_attributes * attribute_dim``."""
        return self.num_attributes * self.attribute_dim

    def to_dict(self) -> dict[str, Any]:
        """Primitive dict (checkpoint hyperparameters)."""
        data = {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}
        data["class_attributes"] = [list(names) for names in self.class_attributes]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DataSpec:
        return cls(**data)

    def compatible_with(self, other: DataSpec) -> None:
        """Raise UserError if ``other`` names different attributes, classes or actions (standardisation may differ)."""
        for key in ("attribute_names", "class_names", "attribute_dim", "action_kind", "action_size", "class_attributes"):
            if getattr(self, key) != getattr(other, key):
                raise UserError(f"data do not match the model: {key} {getattr(other, key)} in the data, "
                                f"{getattr(self, key)} in the model")

    def outgrown_by(self, other: DataSpec, factor: float = SPREAD_WARNING) -> list[str]:
        """Names of the attributes whose spread in ``other`` exceeds ``factor`` times their spread here.

        Their standardised values (with these statistics) are then ``factor`` times larger than any the model
        was trained on, e.g. a block's height, constant in single-block data, once blocks are stacked.
        """
        ratio = torch.tensor(other.state_std) / torch.tensor(self.state_std)  # (n * d,)
        per_attribute = ratio.view(self.num_attributes, self.attribute_dim).amax(-1)  # (n,)
        return [name for name, r in zip(self.attribute_names, per_attribute.tolist()) if r > factor]

    def action_features(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions ``(..., *action_shape)`` -> features ``(..., action_size)`` float32.

        Discrete actions are integer indices ``(...)``; continuous ones are ``(..., action_size)`` (any trailing
        shape whose size is ``action_size``).
        """
        if self.action_kind == "discrete":
            if actions.is_floating_point():
                raise ValueError("discrete actions must be integer indices, got floating point")
            if actions.numel() and (actions.min() < 0 or actions.max() >= self.action_size):
                raise ValueError(f"discrete action out of range [0, {self.action_size}): {actions.min()}..{actions.max()}")
            return torch.nn.functional.one_hot(actions.long(), self.action_size).float()
        flat = actions.float()
        if flat.shape[-1] != self.action_size:
            raise ValueError(f"continuous actions must end in size {self.action_size}, got shape {tuple(actions.shape)}")
        return flat

    def check_classes(self, classes: torch.Tensor) -> None:
        """Raise ValueError for a class id outside ``[-1, num_classes)`` (-1 marks padding)."""
        if classes.numel() and (classes.min() < -1 or classes.max() >= self.num_classes):
            raise ValueError(
                f"class id out of range: {int(classes.min())}..{int(classes.max())} for {self.num_classes} classes "
                f"{self.class_names} (-1 marks padding)"
            )
