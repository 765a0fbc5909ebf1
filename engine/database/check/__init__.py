"""Consistency check and repair of a motion database (what ``biped check`` runs).

:func:`check_database` reads the file in one snapshot and reports :class:`Finding` s:

* **integrity** — the store's own check: SQLite's ``PRAGMA integrity_check`` (pages, b-trees,
  table indexes); on PostgreSQL the schema's tables and constraints, and b-trees by
  ``amcheck`` where installed (:meth:`engine.store.postgres.PostgresSnapshot.integrity`);
* **whole motions** — every ``animation`` row has its skeleton, its ``codebook`` row and its
  codewords numbered 0..n-1; no ``codebook``, ``representation``, ``rig`` or ``source`` row belongs to a
  motion that does not exist (orphans, which outside SQL with foreign keys off can leave);
* **shapes and dtypes** — keyframe times float64 (n,) strictly increasing, state vectors
  float64 (n, D) with D the layout's dimension, codewords float32 (D,), the index sequence
  int32 (n,) with values in 0..n_codewords-1; every value finite;
* **codebook parameters** — the quantizer JSON makes valid parameters, the stored distortion
  is the one the stored codewords give the stored state vectors, and every keyframe's
  codeword is a nearest one (what every quantizer guarantees when it stores a codebook);
* **text** — every ``animation`` text value is UTF-8 (a flipped byte, or outside SQL, can
  leave one that is not; reads show it escaped instead of failing);
* **meta** — database id, generation counter, and the layout (skeleton, feature, dimension)
  every motion must share;
* **index files** kept beside the database (``DB.<backend>.index``) — readable (magic, version,
  SHA-256), current (same database id and generation), and equal *by content* to the
  database: the same motions with exactly the same codewords. The content comparison is
  what catches edits made by outside SQL, which do not bump the generation and so leave a
  saved index that looks current.

Severity: a *problem* is something the program would not notice or cannot work around
(a broken motion, an orphan, an index that looks current but is wrong); a *note* is a state
the program already handles (a stale or corrupt index file is rebuilt when the database is
next opened; a temporary file left by a killed save is ignored).

``repair=True`` fixes what it can in one write transaction (``BEGIN IMMEDIATE``): a motion
whose state vectors are sound but whose codebook is broken or missing is quantized again
(with its stored parameters when they are valid: the codebook comes back bit for bit, as
quantizing is deterministic); a motion whose keyframe times or state vectors are broken is
rebuilt from its source file (kept in the database, or at its recorded path) when that still
has the motion's SHA-256 (:mod:`engine.database.check.rebuild`); a motion whose own data
is broken otherwise (or whose file is gone or changed) cannot be made whole and is removed
with its codebook; a text value that is not UTF-8 is mended in its row alone; orphan rows are
deleted; a missing layout or generation is restored; table indexes that disagree with their
tables (and nothing else the integrity check names) are rebuilt first (``REINDEX``). A backup
(written as ``DB.backup-<time>.partial``, renamed when complete) is taken before anything
is deleted or rebuilt. Then every index file that is not current and equal to the database
is rebuilt, leftover temporary files are removed, and the check runs again:
:attr:`CheckReport.remaining` is what is still wrong (other SQLite-level corruption is never
"repaired" here: restore a backup or use ``sqlite3 DB .recover``).

While a check has found integrity errors, the file ``DB.integrity-errors``
(:data:`~engine.store.DAMAGED_SUFFIX`) says so and the store refuses writes that add or remove
motions; a check that finds the integrity sound removes it.

Every read goes through the store: one consistent :class:`~engine.store.protocol.Snapshot`
(``store.snapshot()``, or ``store.repair()`` under the repair's write lock) with typed
accessors, and every write through the store's ``repair_*`` methods. What an index file
holds is read by :func:`engine.database.index_cache.read_saved`.
"""

from __future__ import annotations

import os
from pathlib import Path

from engine.settings import Settings
from engine.database.check.index_files import index_findings
from engine.database.check.repair import CANNOT_MEND, REINDEXED, predict_files, repair_database, repair_files
from engine.database.check.report import CheckReport, Finding
from engine.database.check.scan import Scan, scan_snapshot, snapshot_scan
from engine.errors import CorruptDatabaseError, MotionError
from engine.store import DAMAGED_SUFFIX, MotionStore, is_server_location, open_store, shown_location

__all__ = ["CheckReport", "Finding", "check_database"]


def check_database(path: str | os.PathLike, *, repair: bool = False, settings: Settings | None = None,
                   backends: tuple[str, ...] = (), dry_run: bool = False) -> CheckReport:
    """Check the database at ``path`` (and its index files); with ``repair``, fix what can be
    fixed and check again.

    Parameters
    ----------
    path
        A database file or server URL. A missing one, or one that is not a motion database,
        raises the error :func:`~engine.store.open_store` raises; nothing is created or changed then.
    repair
        Fix what the module docstring lists, saying what was done in
        :attr:`CheckReport.actions`.
    settings
        Quantizer parameters for a motion whose own are lost, back-end options for rebuilt
        indexes (default: :class:`Settings`).
    backends
        Back-ends whose index file should exist; a repair builds any that is missing.
    dry_run
        With ``repair``: say in :attr:`CheckReport.actions` what the repair would do, and
        change nothing (no file is written, removed or created).

    Returns
    -------
    CheckReport
        ``healthy`` is true when no problem is left (notes may remain).
    """
    settings = settings or Settings()
    if str(path) == ":memory:":
        raise MotionError("biped check needs a database file; an in-memory database has nothing to check")
    path = str(path) if is_server_location(path) else Path(path)
    try:
        store = open_store(path)  # refuses what is not a motion database, changing nothing
    except CorruptDatabaseError as exc:
        raise CorruptDatabaseError(_unreadable(shown_location(path), str(exc))) from None
    report = CheckReport(shown_location(path))
    try:
        first = snapshot_scan(store)
        if not dry_run:
            _mark_integrity(store, first)
        if repair and dry_run:
            report.dry_run = True
            _fill(report, first, store)
            repair_database(store, first, settings, report, write=False)
            predict_files(store, first, backends, report)
        elif repair and (first.integrity_ok or first.only_indexes_damaged):
            with store.repair() as snapshot:
                scan = scan_snapshot(snapshot)  # again, under the write lock: the state the repair acts on
                _fill(report, scan, store)
                reindexed = scan.only_indexes_damaged
                if reindexed:
                    store.repair_reindex()
                    report.actions.append(REINDEXED)
                    scan = scan_snapshot(snapshot)
                repair_database(store, scan, settings, report, write=True)
                report.database_changed |= reindexed
            report.repaired = True
        else:
            _fill(report, first, store)
            if repair:  # never write to a file SQLite calls corrupt
                report.actions.append(CANNOT_MEND)
        if not report.repaired:
            report.remaining = list(report.findings)
            return report
        repair_files(store, path, settings, backends, report)
    finally:
        store.close()
    again = check_database(path, settings=settings)
    report.remaining = again.findings
    report.system = again.system
    report.motions, report.codewords, report.generation = again.motions, again.codewords, again.generation
    return report


def _mark_integrity(store: MotionStore, scan: Scan) -> None:
    """Keep the store's integrity marker (:data:`~engine.store.DAMAGED_SUFFIX`) as the check found
    it: present, naming the first error, while the integrity is damaged (writes that change
    motions are refused), gone once it is sound. A folder that cannot be written keeps none."""
    marker = store.sidecar_path(DAMAGED_SUFFIX)
    if marker is None:
        return
    try:
        if scan.integrity_ok:
            marker.unlink(missing_ok=True)
        else:
            marker.write_text(f"{scan.database_id or ''}\n{scan.integrity[0][:200]}\n", encoding="utf-8")
    except OSError:
        pass  # the refusal is a safeguard; the check's report says the same


def _unreadable(shown: str, message: str) -> str:
    """What a check says of a store too damaged to open: the store's own words without its hint
    to run this very check, and what can be done instead."""
    if "see what is damaged with" not in message:
        return message
    said = message.split("; nothing was changed", 1)[0]
    salvage = "" if is_server_location(shown) else f", or salvage what is left with: sqlite3 {shown} .recover"
    return (f"{said}; a check cannot read it (its schema or first pages are lost); nothing was changed;"
            f" restore a backup{salvage}")


def _fill(report: CheckReport, scan: Scan, store: MotionStore) -> None:
    report.system = scan.system
    report.motions, report.codewords, report.generation = scan.motions, scan.codewords, scan.generation
    report.integrity = scan.integrity
    report.findings = list(scan.findings) + index_findings(store, scan)
