"""Every bound on a number a user or a file controls, and the one helper that checks them.

A value beyond its bound is refused up front, before any memory or time is spent on it, with
the error of its origin (:class:`~engine.errors.ConfigError` for settings,
:class:`~engine.errors.FormatError` for files) naming the key, the value and the
valid range. Each limit below states why it is where it is; docs/configuration.md and
docs/robustness.md list them. The bounds on back-end options are the index layer's own
(:mod:`indexes.options`). This module imports nothing from the project but its errors,
so any module can use it.
"""

from __future__ import annotations

import math
import numbers

from engine.errors import ConfigError

# -- files ------------------------------------------------------------------------------------
#: Most joints (BVH) or bones (Milkshape) a file may declare: real rigs have tens to hundreds,
#: and a million-joint header would cost minutes and gigabytes before failing anywhere else.
MAX_JOINTS = 10_000

#: Children of the pelvis compared pairwise to find the hips (the mirror-image pair): a biped
#: has two to five; more are read (up to :data:`MAX_JOINTS`), only the first this many are
#: paired, so finding the forward axis stays linear in the number of children.
MAX_PAIRED_CHILDREN = 32

#: Seconds per frame a clip may have: a physical time, from a 1 MHz capture (far above any
#: motion-capture rate) to one frame an hour; outside it a frame rate overflows or means nothing.
FRAME_TIME_S = (1e-6, 3600.0)

#: Largest magnitude of any number in a motion file (angles, offsets, translations, times):
#: a bigger value is garbage that would overflow later (squared distances, float32 codewords).
MAX_ABS_VALUE = 1e9

# -- keyframes --------------------------------------------------------------------------------
#: Seconds between keyframes (0: every frame): at most an hour, the frame-time bound, so
#: ``step / frame time`` stays a representable frame count.
KEYFRAME_STEP_S = (0.0, 3600.0)

#: Keyframes per clip: an hour at 30 fps; every LBG iteration measures keyframes x codewords.
MAX_KEYFRAMES = 100_000

# -- quantizer --------------------------------------------------------------------------------
#: Iterations of one LBG run: LBG settles in tens (the default is 100); with
#: ``improvement_threshold = 0`` a run stops only here, so this bounds the time of one codebook.
MAX_ITERATIONS = 1000

#: Codewords of a fixed-size codebook (``quantizer.size``): a codebook summarizes one clip (the
#: paper's hold 4 to 40); one LBG iteration measures keyframes x size distances.
MAX_CODEBOOK_SIZE = 4096

#: Largest target distortion / improvement threshold, in the features' units: the file-number
#: bound; beyond it a codebook of one codeword always meets it.
MAX_DISTORTION = MAX_ABS_VALUE

# -- features ---------------------------------------------------------------------------------
#: ``positions`` scale and each column weight: beyond a million, float32 codewords of file-sized
#: values overflow their precision (and 1e9 x 1e6 squares past float32 range).
MAX_SCALE = 1e6

#: ``velocity_horizon_s``: an hour, the keyframe-step bound.
MAX_HORIZON_S = 3600.0

# -- search -----------------------------------------------------------------------------------
#: Top-k answers: a list a person (or a benchmark) reads; every search allocates k per query.
MAX_K = 100_000

#: Largest finite radius, in the features' units: squared, it stays far inside float64.
MAX_RADIUS = 1e12

# -- configuration files ------------------------------------------------------------------------
#: Nesting of arrays and tables in a TOML config, each part of a dotted key or a table header
#: a level: the schema nests four deep (the document, ``[features.keyframes]``, a list in
#: it); the TOML reader recurses once a level and costs more than linear time in a key's parts.
MAX_CONFIG_DEPTH = 16

#: Bytes of a config file or joint map, checked from the file's size before a byte is read:
#: every key of the schema with its comment fits in a few kilobytes, so 256 KiB is over fifty
#: times any real file, and the reading and parsing time, linear in the bytes, stays short.
MAX_CONFIG_BYTES = 256 * 2**10


def bounded(name: str, value, *, low: float | None = None, high: float | None = None, integer: bool = False,
            error: type[Exception] = ConfigError, low_open: bool = False, unit: str = "",
            what: str = "") -> int | float:
    """``value`` as an int (``integer``) or a float when it is a finite number within
    ``[low, high]`` (``(low, high]`` with ``low_open``; None: no bound on that side);
    otherwise ``error`` with a message naming ``name``, the value and the valid range
    (``"size must be a positive integer (at most 4096), got 0"``).

    A bool is never a number, and a float is not an integer (``8.0`` is refused). ``unit``
    names what the number counts (``"seconds"``); ``what``, if given, prefixes the message
    (a file and line)."""
    valid = _valid_range(low, high, integer, low_open, unit)

    def refuse():
        prefix = f"{what}: " if what else ""
        return error(f"{prefix}{name} must be {valid}, got {value!r}")

    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise refuse()
    if integer:
        if not isinstance(value, numbers.Integral):
            raise refuse()
        number = int(value)
    else:
        number = float(value)
        if not math.isfinite(number):
            raise refuse()
    if low is not None and (number < low or (low_open and number <= low)):
        raise refuse()
    if high is not None and number > high:
        raise refuse()
    return number


def _valid_range(low, high, integer: bool, low_open: bool, unit: str) -> str:
    """The words for a range: "a positive integer (at most 256)", "a number >= 0 (at most 3600)"."""
    kind = "integer" if integer else "number"
    of = f" of {unit}" if unit else ""
    fmt = (lambda x: str(int(x))) if integer else (lambda x: f"{x:g}")
    if low is None:
        phrase = f"a finite {kind}{of}"
    elif (low == 1 and integer and not low_open) or (low == 0 and low_open):
        phrase = f"a positive {kind}{of}"
    elif low == 0:
        phrase = f"a{'n' if integer else ''} {kind}{of} >= 0"
    elif high is not None:
        return f"a{'n' if integer else ''} {kind}{of} {'above' if low_open else 'from'} {fmt(low)} to {fmt(high)}"
    else:
        phrase = f"a{'n' if integer else ''} {kind}{of} {'>' if low_open else '>='} {fmt(low)}"
    return phrase + (f" (at most {fmt(high)})" if high is not None else "")


def nesting_depth(value) -> int:
    """How deep lists and dicts nest in ``value`` (0 for a scalar), without recursion."""
    depth = 0
    stack = [(value, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        depth = max(depth, level)
        stack.extend((child, level + 1) for child in children)
    return depth
