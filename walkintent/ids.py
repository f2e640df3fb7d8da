"""Participant ids as people write them: ``"1-4,6"``, ``[1, 2, "3"]`` or ``7``.

The config's ``split.*`` keys and the ``--val``/``--test`` options take this syntax, and so do
the splits of :mod:`walkintent.data.splits`; it imports nothing heavy, so the config reads ids
with the same parser as the data layer below it.
"""

from __future__ import annotations

from collections.abc import Sequence

from walkintent.errors import ConfigError

__all__ = ["parse_ids"]


def parse_ids(value: str | int | Sequence[int | str]) -> tuple[int, ...]:
    """``"1-4,6"`` / ``[1, 2, "3"]`` / ``7`` → sorted unique participant ids."""
    if isinstance(value, bool):
        raise ConfigError(f"participant ids must be integers, got {value!r}")
    if isinstance(value, int):
        return (value,)
    items = value.split(",") if isinstance(value, str) else list(value)
    out: set[int] = set()
    for item in items:
        text = str(item).strip()
        if not text:
            continue
        try:
            if "-" in text.lstrip("-"):
                lo, hi = (int(v) for v in text.split("-", 1))
                if hi < lo:
                    raise ValueError
                out.update(range(lo, hi + 1))
            else:
                out.add(int(text))
        except ValueError:
            raise ConfigError(f"bad participant id or range {text!r}") from None
    return tuple(sorted(out))
