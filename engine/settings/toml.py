"""TOML documents read with a bound on their nesting (config files, joint maps)."""

from __future__ import annotations

import tomllib

import numpy as np

from engine.errors import ConfigError
from engine.limits import MAX_CONFIG_DEPTH, nesting_depth


def parse_toml(text: str, source: str) -> dict:
    """A TOML document whose arrays and tables nest at most :data:`~engine.limits.MAX_CONFIG_DEPTH`
    deep; ConfigError otherwise. The TOML reader recurses once a level, so a document nested
    thousands deep is refused by its bracket depth before it is parsed (or, should the
    count miss a form, when the reader runs out of stack), never with a RecursionError."""
    too_deep = ConfigError(f"config file {source}: arrays and tables nest too deep; at most {MAX_CONFIG_DEPTH}"
                           f" levels are read")
    if _bracket_depth(text) > 4 * MAX_CONFIG_DEPTH:  # a quick bound: brackets in strings count too
        raise too_deep
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise too_deep from None
    if nesting_depth(document) > MAX_CONFIG_DEPTH:
        raise too_deep
    return document


def _bracket_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in ``text``, quotes ignored (an upper bound of the
    document's nesting, up to brackets inside strings), without a Python loop over the text."""
    codes = np.frombuffer(text.encode("utf-8", "replace"), dtype=np.uint8)
    steps = (np.isin(codes, (ord("["), ord("{"))).astype(np.int64)
             - np.isin(codes, (ord("]"), ord("}"))).astype(np.int64))
    return int(np.cumsum(steps).max(initial=0))
