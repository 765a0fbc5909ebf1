"""Segment search inside long takes: windows, their codebooks, the window search, hits with
time ranges. docs/segments.md says how windows are made and what a hit means; what a database
does with its windows (keeping them, their index, the queries) is :mod:`engine.database.segments`.

* :mod:`.windows` — cutting a motion into overlapping windows and quantizing each; the
  ``[segments]`` settings and the query range (``--from``/``--to``);
* :mod:`.search` — the exact window search with non-maximum suppression;
* :mod:`.hits` — :class:`SegmentHit`, :class:`SegmentResult`.
"""

from engine.segments.hits import SegmentHit, SegmentResult
from engine.segments.windows import Window, WindowRecord, spans, window_records
from engine.settings import SegmentSettings, WindowSpec

__all__ = ["SegmentHit", "SegmentResult", "SegmentSettings", "Window", "WindowRecord", "WindowSpec", "spans",
           "window_records"]
