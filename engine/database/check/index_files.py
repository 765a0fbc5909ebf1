"""The index files kept beside a database, held against one scan of it: readable, current
(database id and generation), and equal by content to the database's codebooks; window
index files and leftovers of interrupted saves."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.database.check.report import NOTE, PROBLEM, Finding
from engine.database.check.scan import Scan
from engine.database.index_cache import read_saved, saved_indexes, saved_leftovers
from engine.errors import IndexFileError
from engine.store import MotionStore

#: A temporary index file younger than this may belong to a save in progress: left alone.
LEFTOVER_AGE_S = 10.0


#: What a repair's backup is written as until it is complete: ``DB.backup-<time>.partial`` (and
#: the ``-journal`` SQLite keeps beside it while writing), renamed to ``DB.backup-<time>`` at the end.
PARTIAL_BACKUP = ".partial"


def torn_backups(store: MotionStore) -> list[Path]:
    """Backups a killed repair left half-written (their temporary names)."""
    return list(store.sidecar_files(f"backup-*{PARTIAL_BACKUP}*").values())


def leftover_young(file: Path, now: float) -> bool:
    """Whether a temporary index file is young enough to belong to a save in progress."""
    return now - file.stat().st_mtime < LEFTOVER_AGE_S


@dataclass(frozen=True)
class IndexState:
    backend: str
    path: Path
    current: bool           # current token and equal to the database by content
    finding: Finding | None
    options: dict


def check_index(backend: str, file: Path, scan: Scan) -> IndexState:
    shown = file.name

    def state(severity: str | None, message: str = "", options: dict | None = None) -> IndexState:
        finding = None if severity is None else Finding(severity, "index", message, path=str(file))
        return IndexState(backend, file, severity is None, finding, options or {})

    try:
        saved = read_saved(file)
    except IndexFileError as exc:
        return state(NOTE, f"{exc}; it is rebuilt when the database is next opened")
    database_id, saved_generation, options = saved.database_id, saved.generation, saved.options
    if database_id != scan.database_id:
        return state(NOTE, f"{shown} belongs to another database (id {database_id[:12] or '?'}..., this one is"
                           f" {(scan.database_id or '?')[:12]}...); it is rebuilt when the database is next opened",
                     options)
    if saved_generation != str(scan.generation):
        return state(NOTE, f"{shown} is stale (saved at generation {saved_generation}, the database is at"
                           f" {scan.generation}); it is rebuilt when the database is next opened", options)
    if saved.backend != backend:
        return state(NOTE, f"{shown} holds a {saved.backend!r} index; it is rebuilt when the database"
                           " is next opened", options)
    if any(f.severity == PROBLEM for f in scan.findings):
        return state(NOTE, f"{shown} was not compared with the database, which has problems of its own", options)
    mismatch = _compare_index(saved.vectors, saved.ids, scan.codebooks)
    if mismatch:
        return state(PROBLEM, f"{shown} looks current (generation {saved_generation}) but {mismatch}: the"
                              " database was edited outside this program; --repair rebuilds it", options)
    return state(None, options=options)


def window_indexes(store: MotionStore) -> list[Path]:
    """The saved window index files (``DB.<backend>.window-index``)."""
    from engine.database.segments import WINDOW_INDEX_SUFFIX

    return [f for f in store.sidecar_files(f"*{WINDOW_INDEX_SUFFIX}").values() if f.is_file()]


def check_window_index(file: Path, scan: Scan) -> Finding | None:
    """What is wrong with a window index file (None: current). Stale or unreadable is a note
    (the next segment query rebuilds it); current by token but not by content is a problem."""
    try:
        saved = read_saved(file)
    except IndexFileError as exc:
        return Finding(NOTE, "index", f"{exc}; it is rebuilt at the next segment query", path=str(file))
    if saved.database_id != scan.database_id or saved.generation != str(scan.generation):
        return Finding(NOTE, "index", f"{file.name} is stale (saved at generation {saved.generation or '?'}, the database"
                                      f" is at {scan.generation}); it is rebuilt at the next segment query", path=str(file))
    if saved.content != scan.window_digest:
        return Finding(PROBLEM, "index", f"{file.name} looks current (generation {saved.generation}) but was saved for"
                                         " other windows: the database was edited outside this program; --repair"
                                         " removes it", path=str(file))
    return None


def _compare_index(vectors: np.ndarray | None, ids: np.ndarray | None, codebooks: dict[int, np.ndarray]) -> str:
    """How an index file's codeword table differs from the database's codebooks ("" when it
    does not). The search structures saved beside it come from the same in-memory index in
    the same checksummed file, and a loaded index that lacks them rebuilds them from this table."""
    from indexes.table import codeword_ids, split_codeword_ids

    expected_rows = sum(len(c) for c in codebooks.values())
    if vectors is None or ids is None or vectors.ndim != 2 or ids.shape != (len(vectors),):
        return "its codeword table is malformed"
    motions, _ = split_codeword_ids(ids)
    held = set(np.unique(motions).tolist())
    missing, extra = sorted(set(codebooks) - held), sorted(held - set(codebooks))
    if missing:
        return f"it lacks motion(s) {missing[:5]}"
    if extra:
        return f"it holds motion(s) {extra[:5]} that the database does not"
    if len(ids) != expected_rows:
        return f"it holds {len(ids)} codewords, the database {expected_rows}"
    dims = {c.shape[1] for c in codebooks.values()}
    if codebooks and dims != {vectors.shape[1]}:
        return f"its codewords have {vectors.shape[1]} numbers, the database's {sorted(dims)}"
    order = sorted(codebooks)
    want_ids = np.concatenate([codeword_ids(m, len(codebooks[m])) for m in order]) if order else ids[:0]
    want = np.concatenate([codebooks[m] for m in order]) if order else vectors[:0]
    position = np.argsort(ids, kind="stable")
    if not np.array_equal(ids[position], want_ids):
        return "its codewords are numbered differently from the database's"
    differs = np.flatnonzero(np.any(vectors[position] != want, axis=1)) if len(want) else []
    if len(differs):
        return f"its codewords of motion {int(split_codeword_ids(want_ids[differs[:1]])[0][0])} differ from the database's"
    return ""


def index_findings(store: MotionStore, scan: Scan) -> list[Finding]:
    """What is wrong with the index files, window index files and leftovers beside the store."""
    findings = []
    for backend, file in saved_indexes(store).items():
        finding = check_index(backend, file, scan).finding
        if finding is not None:
            findings.append(finding)
    for file in window_indexes(store):
        finding = check_window_index(file, scan)
        if finding is not None:
            findings.append(finding)
    now = time.time()
    for file in saved_leftovers(store):
        findings.append(Finding(NOTE, "leftover", f"{file.name} is left from an interrupted index save"
                                + (" (or one in progress)" if leftover_young(file, now) else "; --repair removes it"),
                                path=str(file)))
    for file in torn_backups(store):
        findings.append(Finding(NOTE, "leftover", f"{file.name} is a backup left half-written by an interrupted"
                                " repair (or one in progress); --repair removes it", path=str(file)))
    return findings
