"""The one parser of ``i`` / ``a:b`` arguments: episode selections (``--episodes`` of every ``show``) and counts
(``--objects`` of ``daft-worldmodel synthetic``), and :func:`count`, the argparse type of a count with a least value."""

from __future__ import annotations

import argparse

from data.errors import UserError


class RangeError(argparse.ArgumentTypeError, UserError):
    """A one-line parse error: argparse prints it as the option's error, other callers catch a UserError."""


def parse_range(text: str) -> int | tuple[int | None, int | None]:
    """``"i"`` -> ``i``; ``"a:b"`` -> ``(a, b)`` with None for a left-out end. The caller says whether ``b`` is
    included (object counts) or not (episode slices)."""
    try:
        if ":" not in text:
            return int(text)
        start, stop = text.split(":")
        return (int(start) if start else None, int(stop) if stop else None)
    except ValueError:
        raise RangeError(f"expected a number or a range like 0:2, got {text!r}") from None


def count(least: int):
    """An argparse type: a whole number of at least ``least`` (``count(1)`` for episodes, steps, sizes)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise RangeError(f"expected a whole number, got {text!r}") from None
        if value < least:
            raise RangeError(f"must be at least {least}, got {value}")
        return value
    return parse


def episode_slice(text: str) -> slice:
    """``"i"`` -> episode i; ``"a:b"`` -> episodes a to b - 1; ``"a:"`` / ``":b"`` open ends (an argparse type)."""
    parsed = parse_range(text)
    if isinstance(parsed, int):
        if parsed < 0:
            raise RangeError(f"episodes are numbered from 0, got {text!r}")
        return slice(parsed, parsed + 1)
    start, stop = parsed
    if (start or 0) < 0 or (stop is not None and stop < 0):
        raise RangeError(f"episodes are numbered from 0, got {text!r}")
    return slice(start or 0, stop)


def chosen_episodes(episodes: slice, num_episodes: int, path: object = "the file") -> list[int]:
    """The episode indices ``episodes`` selects among ``num_episodes``; a one-line ValueError when it asks for an
    episode the file does not have."""
    stop = num_episodes if episodes.stop is None else episodes.stop
    if episodes.start >= min(stop, num_episodes):
        raise RangeError(f"episodes {episodes.start}:{stop} select no episode of the {num_episodes} in {path}")
    if stop > num_episodes:
        raise RangeError(f"episodes {episodes.start}:{stop} ask for episodes past the {num_episodes} in {path}")
    return list(range(episodes.start, stop))
