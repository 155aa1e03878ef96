"""The one parser of ``i`` / ``a:b`` arguments (``--episodes`` of ``show``, ``--objects`` of ``synthetic``)."""

from __future__ import annotations


def parse_range(text: str) -> int | tuple[int | None, int | None]:
    """``"i"`` -> ``i``; ``"a:b"`` -> ``(a, b)`` with None for a left-out end; a one-line ValueError otherwise.
    The caller says whether ``b`` is included (object counts) or not (episode slices)."""
    try:
        if ":" not in text:
            return int(text)
        start, stop = text.split(":")
        return (int(start) if start else None, int(stop) if stop else None)
    except ValueError:
        raise ValueError(f"expected a number or a range like 0:2, got {text!r}") from None
