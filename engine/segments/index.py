"""The window index: a second codeword index, keyed by window id, beside the motions' one.

It lives under the same rules as the main index (:class:`engine.database.index_cache.IndexCache`):
saved as ``DB.<backend>.window-index``, loaded when its token (database id, generation,
back-end options) and its content digest (the store's ``window_digest``) match, rebuilt from
the ``motion_window`` table otherwise, and kept current by every committed add and remove.
"""

from __future__ import annotations

from engine.database.index_cache import IndexSource

WINDOW_INDEX_SUFFIX = ".window-index"
"""``DB.<backend>.window-index``: not ``*.index``, so nothing that reads the motions' index files takes it for one."""

WINDOWS = IndexSource("windows", WINDOW_INDEX_SUFFIX, lambda store: store.window_state(),
                      lambda store: store.window_count(), lambda store: store.window_codebooks(),
                      lambda store: store.written_window_digest,
                      lambda store: {row.id: row for row in store.window_rows()})
"""The windows of segment search (issue 16)."""
