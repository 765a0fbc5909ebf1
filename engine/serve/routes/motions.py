"""The routes of the stored motions: list them, show one, add an upload, remove one, download a file.

A listing page is filtered by label and paged by ``offset``/``limit``; one motion comes with
its keyframe poses for the page's stick figures; an upload is added through the library's
write path (:func:`~engine.database.writes.add_file_bytes`) and answered 201 when added, 200
when the same bytes were stored already; a source file is handed out only where the
database keeps it (:func:`~engine.database.sources.offers_source_file`).
"""

from __future__ import annotations

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from engine.database import writes
from engine.database.sources import offers_source_file
from engine.serve import poses, uploads
from engine.serve.context import ServeContext
from engine.serve.handling import (READ, SECURITY_HEADERS, WRITE, HTTPError, Params, ok, parsed_upload,
                                   upload_of)
from engine.store import shown_text

#: Motions one listing page holds by default, and at most.
PAGE_DEFAULT, PAGE_MAX = 100, 1000


def motion_id(request: Request) -> int:
    """The ``{motion_id}`` of the path; 404 for anything but a plain decimal id."""
    text = request.path_params["motion_id"]
    if not text.isascii() or not text.isdigit() or len(text) > 18:
        raise HTTPError(404, f"no motion with id {text!r}: ids are positive integers")
    return int(text)


async def list_motions(context: ServeContext, request: Request) -> Response:
    params = Params(request, ("label", "offset", "limit"))
    label = params.text("label")
    offset = params.integer("offset", 0, 0, 2**62)
    limit = params.integer("limit", PAGE_DEFAULT, 1, PAGE_MAX)
    rows = await context.shared.read(lambda db: db.list())
    if label is not None:
        rows = [r for r in rows if r.label == label]
    shown = [row_of(r) for r in rows[offset: offset + limit]]
    return ok({"total": len(rows), "offset": offset, "limit": limit, "motions": shown})


async def one_motion(context: ServeContext, request: Request) -> Response:
    params = Params(request, ("poses",))
    with_poses = params.flag("poses", True)
    wanted = motion_id(request)

    def read(db):
        stored = db.get(wanted)
        row = db.indexed_rows().get(wanted)  # the rows of the state read (file kept or not)
        found = motion_of(stored, row is not None and offers_source_file(row))
        if with_poses:
            found["poses"] = poses.stored_poses(stored)
        return found

    return ok(await context.shared.read(read))


async def download(context: ServeContext, request: Request) -> Response:
    Params(request, ())
    wanted = motion_id(request)
    found = await context.shared.read(lambda db: db.source_file(wanted))
    quoted = found.name.encode("ascii", "replace").decode().replace('"', "_").replace("?", "_")
    return Response(found.data, media_type="application/octet-stream",
                    headers={**SECURITY_HEADERS, "content-disposition": f'attachment; filename="{quoted}"'})


async def add_motion(context: ServeContext, request: Request) -> Response:
    params = Params(request, ("label", "name", "amc_fps"))
    label = params.text("label", "")
    amc_fps = params.number("amc_fps", 1e-6, 1e6)
    upload = await upload_of(context, request, params.text("name"))
    loaded = await parsed_upload(context, upload, amc_fps)
    new_id, added = await stored(context, loaded, upload, label)
    return ok({"id": new_id, "added": added, "duplicate_of": None if added else new_id}, 201 if added else 200)


async def stored(context: ServeContext, loaded, upload: uploads.Upload, label: str) -> tuple[int, bool]:
    """Store an upload's motion through the library's write path
    (:func:`~engine.database.writes.add_file_bytes`): (its id, whether it was added rather
    than found stored). It is encoded in a worker thread with no lock held, for the
    database's state read just before under the read lock; only the store's transaction
    and the index update take the write lock, so queries go on meanwhile. With
    ``store.keep_files`` the uploaded bytes are kept, so the upload can be downloaded."""
    shared = context.shared
    return await run_in_threadpool(writes.add_file_bytes, shared.read_now, shared.write_now,
                                   lambda db: uploads.motion_of(loaded, upload.name, db, label=label),
                                   upload.data, upload.name)


async def remove_motion(context: ServeContext, request: Request) -> Response:
    Params(request, ())
    wanted = motion_id(request)

    def remove(db):
        db.get(wanted)  # 404 for a motion that is not stored
        db.remove(wanted)

    await context.shared.write(remove)
    return ok({"removed": wanted})


def row_of(row) -> dict:
    """A listing row as JSON (the file shown as text)."""
    return {"id": row.id, "name": row.name, "label": row.label, "file": shown_text(row.file),
            "keyframes": row.n_keyframes, "codewords": row.n_codewords, "added_at": row.added_at,
            "downloadable": offers_source_file(row)}


def motion_of(stored, downloadable: bool) -> dict:
    """One stored motion as JSON, without its arrays but its keyframe times; ``downloadable``:
    whether its source file may be handed out (:func:`~engine.database.sources.offers_source_file`)."""
    record = stored.record
    return {"id": stored.id, "name": record.name, "label": record.label, "file": shown_text(record.file),
            "downloadable": downloadable, "skeleton": record.skeleton.name,
            "feature": record.feature.get("kind"), "keyframes": int(len(record.times_s)),
            "codewords": int(len(record.codewords)), "times_s": [float(t) for t in record.times_s]}


ROUTES = {
    "/api/motions": {"GET": (list_motions, READ), "POST": (add_motion, WRITE)},
    "/api/motions/{motion_id}": {"GET": (one_motion, READ), "DELETE": (remove_motion, WRITE)},
    "/api/motions/{motion_id}/file": {"GET": (download, READ)},
}
