"""The query routes: ``GET /api/query`` by a stored motion, ``POST /api/query`` by an uploaded file.

Both read the query's options once into a :class:`~engine.database.query.QueryRequest`
(:meth:`~engine.serve.handling.Params.query`) and run it as a read of the shared database in
a worker thread; with ``segments=true`` the hits are windows of stored motions and the
window index is brought up to date first. ``radius=auto`` is resolved to the calibrated
radius before the read (:meth:`~engine.serve.session.SharedDatabase.auto_radius_now`).
"""

from __future__ import annotations

from dataclasses import replace

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from engine.database.query import QueryRequest
from engine.serve import poses, uploads
from engine.serve.context import ServeContext
from engine.serve.handling import READ, HTTPError, Params, ok, parsed_upload, upload_of
from engine.store import shown_text

#: The parameters of a query, on both routes.
QUERY_PARAMS = ("k", "radius", "segments", "from", "to", "per_motion")


def resolved(context: ServeContext, asked: QueryRequest) -> QueryRequest:
    """``asked`` ready to run: a whole-motion ``radius=auto`` as the calibrated radius,
    measured under the write lock (:mod:`engine.serve.session`)."""
    if asked.segments or asked.radius != "auto":
        return asked
    return replace(asked, radius=context.shared.auto_radius_now())


async def query_by_id(context: ServeContext, request: Request) -> Response:
    params = Params(request, ("id", *QUERY_PARAMS, "include_self"))
    wanted = params.integer("id", None, 0, 2**62)
    if wanted is None:
        raise HTTPError(400, "GET /api/query needs id=N (a stored motion); to query by a file, POST it")
    asked = params.query(include_self=True)

    def run():
        ready = resolved(context, asked)
        return context.shared.read_now(lambda db: db.answer(ready, motion_id=wanted), windows=asked.segments)

    return ok((await run_in_threadpool(run)).to_dict())


async def query_by_file(context: ServeContext, request: Request) -> Response:
    params = Params(request, (*QUERY_PARAMS, "name", "amc_fps", "poses"))
    asked = params.query()
    with_poses = params.flag("poses", False)
    amc_fps = params.number("amc_fps", 1e-6, 1e6)
    upload = await upload_of(context, request, params.text("name"))
    loaded = await parsed_upload(context, upload, amc_fps)

    def run():
        ready = resolved(context, asked)

        def answer(db):
            motion = uploads.motion_of(loaded, upload.name, db)
            found = db.answer(ready, motion=motion).to_dict()
            found["query"] = {"name": shown_text(motion.name), "keyframes": len(motion.times_s)}
            if with_poses:
                found["query"]["poses"] = poses.motion_poses(motion, db)
            return found

        return context.shared.read_now(answer, windows=asked.segments)

    return ok(await run_in_threadpool(run))


ROUTES = {
    "/api/query": {"GET": (query_by_id, READ), "POST": (query_by_file, READ)},
}
