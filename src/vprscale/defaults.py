"""Stage configs are dicts merged over their defaults (hloc's ``default_conf`` pattern)."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any


def merge_defaults(defaults: Mapping[str, Any], conf: Mapping[str, Any] | None, what: str) -> dict:
    """A deep copy of ``defaults`` with ``conf`` laid over it (top-level keys).

    Raises ``ValueError`` naming every key of ``conf`` that ``defaults`` does not have, and the
    keys that are allowed; ``what`` names the config in the message (e.g. ``"SeqSLAM"``).
    """
    conf = dict(conf or {})
    unknown = sorted(set(conf) - set(defaults))
    if unknown:
        raise ValueError(
            f"unknown {what} config key(s) {', '.join(map(repr, unknown))}; expected one of "
            f"{', '.join(defaults)}"
        )
    merged = copy.deepcopy(dict(defaults))
    merged.update(copy.deepcopy(conf))
    return merged


def as_int(value: Any, key: str, minimum: int | None = None) -> int:
    """``value`` as an int: an int, or a float with no fractional part; never a bool or a string.

    Raises ``ValueError`` naming ``key`` (so ``n_frames: 12.9`` or ``seed: true`` is refused
    rather than truncated to 12 or taken as 1).
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be an integer, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"{key} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{key} must be at least {minimum}, got {value!r}")
    return int(value)


def as_float(value: Any, key: str) -> float:
    """``value`` as a float: an int or a float, never a bool or a string; raises naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be a number, got {value!r}")
    return float(value)
