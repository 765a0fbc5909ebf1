"""What a segment query returns: hits with the time range of the window that matched."""

from __future__ import annotations

from dataclasses import dataclass, field

from indexes.search import SearchStats


@dataclass(frozen=True)
class SegmentHit:
    """One retrieved segment: a window of motion ``id`` from ``start_s`` to ``end_s`` (seconds
    on the motion's own keyframe clock) at codebook ``distance`` from the query."""

    id: int
    name: str
    label: str
    start_s: float
    end_s: float
    distance: float
    window_id: int = 0

    def to_dict(self) -> dict:
        return {"id": self.id, "name": self.name, "label": self.label, "start_s": self.start_s,
                "end_s": self.end_s, "distance": self.distance, "window_id": self.window_id}


@dataclass(frozen=True)
class SegmentResult:
    """Ranked segment hits of one query, the range of the query that was searched with, the
    back-end that answered and how long it took."""

    hits: list[SegmentHit]
    backend: str
    elapsed_ms: float
    query_start_s: float
    query_end_s: float
    stats: SearchStats = field(default_factory=SearchStats)
    radius: float | None = None

    def to_dict(self) -> dict:
        found = {"hits": [h.to_dict() for h in self.hits], "backend": self.backend, "elapsed_ms": self.elapsed_ms,
                 "segments": True, "query_start_s": self.query_start_s, "query_end_s": self.query_end_s}
        if self.radius is not None:
            found["radius"] = self.radius
        return found
