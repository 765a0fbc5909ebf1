"""Repair: the fixes of one scan in one write transaction (after a backup, when anything is
deleted), then the index files rebuilt from the repaired database."""

from __future__ import annotations

import json
import os
import re
import time
import uuid
from dataclasses import replace
from pathlib import Path

from engine.codebook.quantize import quantize
from engine.settings import Settings
from engine.database.check.index_files import PARTIAL_BACKUP, torn_backups, check_index, check_window_index, leftover_young, window_indexes
from engine.database.check.report import PROBLEM, CheckReport
from engine.database.check.scan import Scan, snapshot_scan
from engine.database.index_cache import IndexCache, index_file, read_saved, saved_indexes, saved_leftovers
from engine.errors import ConfigError, IndexFileError, MotionError
from engine.store import MotionStore, open_store

CANNOT_MEND = ("nothing changed in the database: SQLite reports corruption, which a check cannot mend"
                " (restore a backup, or salvage with: sqlite3 DB .recover)")

REINDEXED = "rebuilt the table indexes from their tables (REINDEX): they disagreed with the tables, which hold the data"


def _saved_tokens(store: MotionStore) -> list[tuple[str, int]]:
    """(database id, generation) of every readable index file beside the database."""
    tokens = []
    for file in saved_indexes(store).values():
        try:
            saved = read_saved(file)
        except IndexFileError:
            continue
        database_id, generation = saved.database_id, saved.generation
        if re.fullmatch(r"[0-9a-f]{32}", database_id) and generation.isdigit():
            tokens.append((database_id, int(generation)))
    return tokens


def _backup_path(store: MotionStore) -> Path:
    """A name for a backup beside the database that no file has: ``DB.backup-YYYYmmddTHHMMSS``
    (``-2``, ``-3``... when taken in the same second)."""
    stamp = time.strftime("%Y%m%dT%H%M%S")
    candidate, n = store.sidecar_path(f"backup-{stamp}"), 1
    while candidate.exists():
        n += 1
        candidate = store.sidecar_path(f"backup-{stamp}-{n}")
    return candidate


def _write_backup(store: MotionStore) -> Path:
    """Write the backup under a temporary name and rename it when complete: a repair killed
    midway leaves no file that looks like a backup. Called under the repair's write lock, so
    no other repair is writing one (:func:`repair_database` removes torn ones first)."""
    while True:
        target = _backup_path(store)
        partial = target.with_name(target.name + PARTIAL_BACKUP)
        try:  # claim the name: two repairs in the same second never share a file
            os.close(os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        store.repair_backup(partial)
        os.replace(partial, target)
    except BaseException:
        for file in (partial, partial.with_name(partial.name + "-journal")):
            file.unlink(missing_ok=True)
        raise
    return target


def repair_database(store: MotionStore, scan: Scan, settings: Settings, report: CheckReport, *,
                     write: bool) -> None:
    """Apply the fixes of one scan inside its write transaction (``write`` false: a dry run,
    which says the same and writes nothing)."""
    if not scan.integrity_ok and not scan.only_indexes_damaged:
        report.actions.append(CANNOT_MEND)
        return
    if not scan.integrity_ok:  # a dry run: the repair rebuilds the indexes first (check_database)
        report.actions.append(REINDEXED)
    if scan.refuse:
        report.actions.append(f"nothing was removed or changed: cannot decide the database layout ({scan.refuse})")
        return
    for torn in torn_backups(store):  # under the write lock: no repair is writing it
        if write:
            torn.unlink(missing_ok=True)
        report.actions.append(f"removed {torn.name}, a backup left half-written by an interrupted repair")
    changed = False
    if scan.remove or scan.rebuild or scan.orphan_codebooks or scan.orphan_codewords or scan.orphan_rigs or scan.orphan_sources \
            or scan.orphan_windows:
        # before anything is deleted: a copy of the state the repair acts on
        target = _write_backup(store) if write else _backup_path(store)
        report.backup = str(target)
        report.actions.append(f"wrote a backup of the database to {target} before deleting or rebuilding anything")
    if scan.layout_fix is not None:
        if write:
            store.repair_set_meta("layout", json.dumps(scan.layout_fix, sort_keys=True))
        report.actions.append(f"restored the meta layout from the motions ({scan.layout_fix['skeleton']!r},"
                              f" {scan.layout_fix['dimension']} numbers per state vector)")
        changed = True
    for key in scan.meta_delete:
        if write:
            store.repair_delete_meta(key)
        report.actions.append(f"removed the unreadable meta {key} (no motion is left to restore it from)")
        changed = True
    for skeleton_id, layout_hash in sorted(scan.skeleton_fix.items()):
        if write:
            store.repair_skeleton_hash(skeleton_id, layout_hash)
        report.actions.append(f"recomputed the layout hash of skeleton row {skeleton_id} from its definition")
        changed = True
    for (motion_id, column), value in sorted(scan.text_fix.items()):
        if motion_id in scan.remove:
            continue  # the whole row goes
        if write:
            store.repair_text(motion_id, column, value)
        report.actions.append(f"mended the {column} of motion {motion_id}, which was not valid UTF-8 text")
        changed = True
    tokens = _saved_tokens(store)
    if scan.database_id is None:
        ids = {database_id for database_id, _ in tokens}
        if len(ids) == 1:  # the saved indexes remember it
            (new_id,) = ids
            report.actions.append("restored the database id from the saved index file(s)")
        else:
            new_id = uuid.uuid4().hex
            report.actions.append("gave the database a new id")
        if write:
            store.repair_set_meta("database_id", new_id)
        changed = True
    for motion_id, name in scan.remove.items():
        if write:
            store.repair_remove_motion(motion_id)
        report.actions.append(f"removed motion {motion_id} ({name!r}), which could not be made whole")
        changed = True
    for motion_id, (what, rebuilt) in sorted(scan.rebuild.items()):
        if write:
            store.repair_replace_states(motion_id, rebuilt.times_s, rebuilt.state_vectors)
        report.actions.append(f"rebuilt the keyframes and state vectors of {what} from its source file"
                              f" {rebuilt.source}{' (kept in the database)' if rebuilt.kept else ''}")
        changed = True
    for motion_id, (what, params) in scan.requantize.items():
        used = params or settings.quantizer
        book = quantize(scan.states[motion_id], used)
        if write:
            store.repair_replace_codebook(motion_id, quantizer=book.params.to_dict(), codewords=book.codewords,
                                          index_sequence=book.assignment, distortion=float(book.distortion))
        report.actions.append(f"quantized {what} again ({len(book.codewords)} codewords, "
                              + ("its stored parameters)" if params else "the configured parameters: its own were lost)"))
        changed = True
    for motion_id in sorted(set(scan.orphan_codebooks) | set(scan.orphan_codewords) | set(scan.orphan_rigs)
                            | set(scan.orphan_sources) | set(scan.orphan_windows)):
        if write:
            store.repair_remove_orphans(motion_id)
        report.actions.append(f"deleted the orphan rows of missing motion {motion_id}")
        changed = True
    if scan.generation is None:
        # past every generation a saved index of this database was written at: each is stale
        generation = 1 + max([g for database_id, g in tokens] + [0])
        if write:
            store.repair_set_meta("generation", str(generation))
        report.actions.append(f"reset the generation counter to {generation} (every saved index is now stale)")
    elif changed and write:
        store.repair_bump_generation()
    report.database_changed = changed or scan.generation is None


def predict_files(store: MotionStore, scan: Scan, backends: tuple[str, ...], report: CheckReport) -> None:
    """What :func:`repair_files` would do after the database repair of ``scan`` (a dry run)."""
    from indexes.registry import available_backends

    now = time.time()
    for file in saved_leftovers(store):
        if not leftover_young(file, now):
            report.actions.append(f"removed {file.name}, left from an interrupted index save")
    if (not scan.integrity_ok and not scan.only_indexes_damaged) or scan.refuse or scan.kept:
        report.actions.append("no index rebuilt: the database still has problems")
        return
    empty = scan.motions - len(scan.remove) - len(scan.kept) <= 0
    states = {b: check_index(b, f, scan) for b, f in saved_indexes(store).items()}
    for backend in dict.fromkeys(list(states) + list(backends)):
        state = states.get(backend)
        if state is not None and state.current and not report.database_changed:
            continue
        file = state.path if state else index_file(store, backend)
        if backend not in available_backends():
            report.actions.append(f"left {file.name}: no back-end is named {backend!r}")
        elif empty:
            report.actions.append((f"removed {file.name}: " if state else f"did not build {file.name}: ")
                                  + "the database is empty, so there is no index to keep")
        else:
            report.actions.append(f"{'rebuilt' if state else 'built'} {file.name} from the database")


def repair_files(store: MotionStore, path: Path | str, settings: Settings, backends: tuple[str, ...],
                  report: CheckReport) -> None:
    """Rebuild every index file that is not current and equal to the database (and any of
    ``backends`` that is missing); remove old leftovers of interrupted saves."""
    from indexes.registry import available_backends

    now = time.time()
    for file in saved_leftovers(store):
        if not leftover_young(file, now):
            file.unlink(missing_ok=True)
            report.actions.append(f"removed {file.name}, left from an interrupted index save")
    scan = snapshot_scan(store)
    for file in window_indexes(store):  # a window index not current is rebuilt at its first use
        if check_window_index(file, scan) is not None or report.database_changed:
            file.unlink(missing_ok=True)
            report.actions.append(f"removed {file.name}; the window index is rebuilt from the database at the next"
                                  " segment query")
    if any(f.severity == PROBLEM for f in scan.findings):
        report.actions.append("no index rebuilt: the database still has problems")
        return
    states = {b: check_index(b, f, scan) for b, f in saved_indexes(store).items()}
    for backend in dict.fromkeys(list(states) + list(backends)):
        state = states.get(backend)
        if state is not None and state.current:
            continue
        file = state.path if state else index_file(store, backend)
        if backend not in available_backends():
            report.actions.append(f"left {file.name}: no back-end is named {backend!r}")
            continue
        file.unlink(missing_ok=True)
        options = state.options if state else (settings.backend_options if backend == settings.backend else {})
        report.actions.append(_rebuild_index(path, replace(settings, backend=backend), options, file.name,
                                             existed=state is not None))


def _rebuild_index(path: Path | str, settings: Settings, options: dict, shown: str, *, existed: bool) -> str:
    """Build one back-end's index from the database and save it; what happened, in words.
    The index depends on the back-end and its options alone, so it is built on the store
    itself, as a database opened on it would build it."""
    for attempt in (options, {}):
        asked = replace(settings, backend_options=dict(attempt))
        try:
            store = open_store(path)
            try:
                cache = IndexCache(store, lambda: asked)
                cache.sync()
                if cache.index is None:
                    return (f"removed {shown}: " if existed else f"did not build {shown}: ") + \
                        "the database is empty, so there is no index to keep"
                cache.save()
            finally:
                store.close()
        except ConfigError:
            if attempt:
                continue
            raise
        except MotionError as exc:
            return f"removed {shown} but could not rebuild it: {exc}"
        return f"{'rebuilt' if existed else 'built'} {shown} from the database" + (
            "" if attempt == options else " (with default options: the saved ones are not valid)")
    return f"removed {shown}"
