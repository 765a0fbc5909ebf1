"""What ``biped info`` prints of a database: counts, layout, index, kept files, windows, settings."""

from __future__ import annotations

from engine.settings import Settings
from engine.database.index_cache import IndexCache
from engine.settings import WindowSpec
from engine.store import MotionStore


def described(store: MotionStore, cache: IndexCache, window_spec: WindowSpec | None, settings: Settings) -> dict:
    """The summary of the database on ``store``, searched through ``cache`` under ``settings``,
    whose windows were cut by ``window_spec`` (None: it keeps none)."""
    rows = store.rows()
    labels: dict[str, int] = {}
    for row in rows:
        labels[row.label] = labels.get(row.label, 0) + 1
    layout = store.layout()
    index, path = cache.index, cache.path
    return {
        "path": store.path, "database_id": store.database_id, "generation": store.generation,
        "motions": len(rows), "codewords": sum(r.n_codewords for r in rows),
        "keyframes": sum(r.n_keyframes for r in rows), "labels": labels,
        "layout": None if layout is None else layout.to_dict(), "rigs": store.rigs(),
        "preset": store.meta("preset"), "backend": settings.backend,
        "index": index.describe() if index is not None else f"{settings.backend}: empty",
        "index_file": str(path) if path else None, "index_status": cache.status,
        "kept_files": dict(zip(("count", "bytes"), store.kept_files())),
        "segments": _segments(store, window_spec, settings),
    }


def _segments(store: MotionStore, window_spec: WindowSpec | None, settings: Settings) -> dict:
    """Windows kept (count and spec) and the segment-query settings."""
    asked = settings.segments
    return {"windows": store.window_count(), "window_spec": None if window_spec is None else window_spec.to_dict(),
            "asked": {"windows": asked.windows, "window_s": asked.window_s, "hop_s": asked.hop_s,
                      "per_motion": asked.per_motion}}
