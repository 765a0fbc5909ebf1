"""The rules of a query's options, one a parameter: what a ``k``, a ``radius``, a
``per_motion`` and a stretch's times may be, wherever they are given (a config file's
defaults, a library call, a flag, a URL parameter).

Each rule takes the error class to raise, so a config file's default is refused as a
:class:`~engine.errors.ConfigError` and a query's option as a
:class:`~engine.errors.QueryError`, with the same words. Options given as text (a command
line, a URL) are read by the ``*_from_text`` functions, which refuse text that is no number
with the same message as a number out of range.
"""

from __future__ import annotations

import math
import numbers
from typing import Callable, TypeVar

import numpy as np

from engine.errors import MotionError, QueryError
from engine.limits import MAX_K, MAX_RADIUS, bounded

AUTO = "auto"
"""The radius that is calibrated to the database (:meth:`MotionDatabase.calibrated_radius`)."""

MAX_TIME_S = 86_400.0
"""Latest time of a segment query's stretch (``from``/``to``), in seconds: a keyframe clock
starts at 0, and no take is longer than a day."""

_T = TypeVar("_T")
_RADIUS_RANGE = f"a number >= 0 or \"{AUTO}\" (at most {MAX_RADIUS:g})"


def checked_k(k: object, error: type[MotionError] = QueryError) -> int:
    """``k``: an integer from 1 to :data:`~engine.limits.MAX_K`."""
    if isinstance(k, np.integer):
        k = int(k)
    return int(bounded("k", k, low=1, high=MAX_K, integer=True, error=error))


def checked_radius(radius: object, error: type[MotionError] = QueryError) -> float | str:
    """``radius``: a finite number from 0 to :data:`~engine.limits.MAX_RADIUS`, or ``"auto"``."""
    if radius == AUTO:
        return AUTO
    if isinstance(radius, bool) or not isinstance(radius, numbers.Real) or not math.isfinite(radius) \
            or not 0 <= radius <= MAX_RADIUS:
        raise error(f"radius must be {_RADIUS_RANGE}, got {radius!r}")
    return float(radius)


def checked_per_motion(per_motion: object, error: type[MotionError] = QueryError) -> int:
    """``per_motion``: how many hits one motion may give, an integer from 1 to :data:`~engine.limits.MAX_K`."""
    if isinstance(per_motion, np.integer):
        per_motion = int(per_motion)
    return int(bounded("per_motion", per_motion, low=1, high=MAX_K, integer=True, error=error))


def checked_seconds(name: str, value: object) -> float:
    """A time of a segment query's stretch: a number of seconds from 0 to :data:`MAX_TIME_S`."""
    return float(bounded(name, value, low=0.0, high=MAX_TIME_S, unit="seconds", error=QueryError))


def _from_text(text: str, number: Callable[[str], int | float], check: Callable[[object], _T]) -> _T:
    """``text`` read as a ``number`` and checked; text that is no number is refused by ``check`` too."""
    try:
        value: object = number(text)
    except ValueError:
        value = text
    return check(value)


def k_from_text(text: str) -> int:
    """``k`` given as text (a flag, a URL parameter), checked by :func:`checked_k`."""
    return _from_text(text, int, checked_k)


def radius_from_text(text: str) -> float | str:
    """``radius`` given as text, checked by :func:`checked_radius`."""
    return AUTO if text == AUTO else _from_text(text, float, checked_radius)


def per_motion_from_text(text: str) -> int:
    """``per_motion`` given as text, checked by :func:`checked_per_motion`."""
    return _from_text(text, int, checked_per_motion)


def seconds_from_text(name: str, text: str) -> float:
    """A time given as text, checked by :func:`checked_seconds`."""
    return _from_text(text, float, lambda value: checked_seconds(name, value))
