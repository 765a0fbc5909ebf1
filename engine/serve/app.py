"""The HTTP API and the web page of ``biped serve``: one Starlette application.

Routes (all JSON but the page and the file download; :mod:`.openapi` describes them):

=======  ==========================  ==================================================  =====
method   path                        what                                                auth
=======  ==========================  ==================================================  =====
GET      ``/``                       the web page (:mod:`engine.serve` package data)     no
GET      ``/api/health``             ``{"status": "ok"}``: the process answers             no
GET      ``/api/openapi.json``       the OpenAPI 3.1 description                         no
GET      ``/api/info``               counts, labels, layout, back-end, the server's rules read
GET      ``/api/motions``            motions, ``label`` filter, ``offset``/``limit`` paging read
POST     ``/api/motions``            add an uploaded file (``label``, ``name``)          write
GET      ``/api/motions/{id}``       one motion with its keyframe poses (``poses=0``: without) read
DELETE   ``/api/motions/{id}``       remove one motion                                   write
GET      ``/api/motions/{id}/file``  its source file (``MotionDatabase.source_file``)    read
GET      ``/api/query``              query by a stored motion: ``id``, ``k`` | ``radius`` read
POST     ``/api/query``              query by an uploaded file: ``k`` | ``radius``       read
(both)   ``/api/query?segments=1``   segment hits, ``from``/``to``/``per_motion``       read
=======  ==========================  ==================================================  =====

A query takes ``k`` (1 to :data:`~engine.limits.MAX_K`) or ``radius`` (a distance or
``auto``), not both; without either, the database's configured default. Every parameter a
route does not know is refused (400), so a misspelt one never silently does nothing.
``segments=true`` asks a segment query (issue 16, docs/segments.md): the hits are windows of
stored motions, each with ``start_s``/``end_s``, and ``from``/``to`` (seconds on the query's
own clock) choose the stretch of the query searched with, ``per_motion`` how many
non-overlapping hits one motion may give; these three go only with ``segments=true``. A
database that keeps no windows answers 400 with the library's message (how to cut them), as
does ``radius=auto`` (calibrated on whole motions). An upload is the file's bytes as the body
(``name`` says what it is called) or a ``multipart/form-data`` form with a ``file`` part and,
for AMC, an ``asf`` part (:mod:`.uploads`).

Errors are ``{"error": {"status": N, "message": "..."}}`` with the status: 400 bad input
(a malformed file, a NaN parameter, a skeleton that does not fit), 401 no token, 403 wrong
token or a request for another host, 404 no such motion or route or no source file, 405
method, 410 a source file that changed, 413 a body above the limit, 503 busy, 500 otherwise.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
from dataclasses import dataclass, replace
from importlib import resources
from typing import Awaitable, Callable, TypeVar

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.routing import Route

from engine import limits
from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseReadOnlyError,
                           InvalidMotionError, MotionError, SourceChangedError, SourceUnavailableError, UnknownMotionError)
from engine.database import writes
from engine.settings import query as options
from engine.database.query import QueryRequest
from engine.database.sources import offers_source_file
from engine.serve import poses, uploads
from engine.serve.security import Access
from engine.serve.session import SharedDatabase
from engine.store import shown_text

log = logging.getLogger(__name__)
_T = TypeVar("_T")

#: Uploads read and parsed at once; more wait their turn, so memory stays within this many
#: times the upload limit whatever the number of clients.
UPLOADS_IN_FLIGHT = 4
#: Motions one listing page holds by default, and at most.
PAGE_DEFAULT, PAGE_MAX = 100, 1000
#: Longest label an upload may set (a label is a word or a short phrase).
MAX_LABEL_CHARS = 255
QUERY_PARAMS = ("k", "radius", "segments", "from", "to", "per_motion")
#: What every response carries: no content sniffing, no framing, no referrer; the page's own
#: scripts and styles only (they are inline: no file of any other origin is ever loaded).
SECURITY_HEADERS = {
    "x-content-type-options": "nosniff", "x-frame-options": "DENY", "referrer-policy": "no-referrer",
    "content-security-policy": "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline';"
                               " img-src data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none';"
                               " form-action 'none'",
}


class HTTPError(Exception):
    """An error with its HTTP status (what :func:`status_of` gives library errors)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def status_of(exc: BaseException) -> int:
    """The HTTP status of an exception of the library."""
    if isinstance(exc, HTTPError):
        return exc.status
    if isinstance(exc, uploads.TooLargeError):
        return 413
    if isinstance(exc, SourceChangedError):
        return 410
    if isinstance(exc, (UnknownMotionError, SourceUnavailableError)):
        return 404
    if isinstance(exc, DatabaseBusyError):
        return 503
    if isinstance(exc, DatabaseReadOnlyError):
        return 403
    if isinstance(exc, CorruptDatabaseError):
        return 500
    if isinstance(exc, MotionError):
        return 400 if exc.exit_code == 2 else 500
    return 500


_URL_PASSWORD = re.compile(r"(\b[a-z][a-z0-9+.-]*://[^:/@\s]*):[^@\s]*@", re.I)


def without_passwords(text: str) -> str:
    """``text`` with the password of any URL in it (a server store's location) masked:
    messages and info name the database, and reach every reader."""
    return _URL_PASSWORD.sub(r"\1:***@", text)


def error_response(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"error": {"status": status, "message": without_passwords(message)}}, status_code=status,
                        headers={**SECURITY_HEADERS, **(headers or {})})


def ok(document, status: int = 200) -> JSONResponse:
    return JSONResponse(document, status_code=status, headers=SECURITY_HEADERS)


# -- parameters ---------------------------------------------------------------------------------
class Params:
    """A request's query parameters, each taken once by name and type; :meth:`done` refuses
    the ones no route read (400, naming them and the valid ones)."""

    def __init__(self, request: Request, valid: tuple[str, ...]) -> None:
        self.items = request.query_params
        self.valid = valid
        unknown = sorted(set(self.items) - set(valid))
        if unknown:
            raise HTTPError(400, f"unknown parameter(s) {', '.join(unknown)}; valid here: {', '.join(valid) or 'none'}")
        repeated = sorted(key for key in set(self.items) if len(self.items.getlist(key)) > 1)
        if repeated:
            raise HTTPError(400, f"parameter(s) {', '.join(repeated)} given more than once")

    def text(self, name: str, default: str | None = None, max_chars: int = MAX_LABEL_CHARS) -> str | None:
        value = self.items.get(name)
        if value is None:
            return default
        if len(value) > max_chars or any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise HTTPError(400, f"{name} must be at most {max_chars} printable characters")
        return value

    def integer(self, name: str, default: int | None, low: int, high: int) -> int | None:
        value = self.items.get(name)
        if value is None:
            return default
        try:
            number = int(value)
        except ValueError:
            raise HTTPError(400, f"{name} must be an integer from {low} to {high}, got {value!r}") from None
        return int(limits.bounded(name, number, low=low, high=high, integer=True, error=InvalidMotionError))

    def number(self, name: str, low: float, high: float) -> float | None:
        value = self.items.get(name)
        if value is None:
            return None
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise HTTPError(400, f"{name} must be a finite number from {low:g} to {high:g}, got {value!r}")
        return float(limits.bounded(name, number, low=low, high=high, error=InvalidMotionError))

    def flag(self, name: str, default: bool) -> bool:
        value = self.items.get(name)
        if value is None:
            return default
        if value.lower() in ("1", "true", "yes"):
            return True
        if value.lower() in ("0", "false", "no"):
            return False
        raise HTTPError(400, f"{name} must be true or false (1 or 0), got {value!r}")

    def parsed(self, name: str, parse: Callable[[str], _T]) -> _T | None:
        """Parameter ``name`` read by ``parse`` (None when it is not given)."""
        value = self.items.get(name)
        return None if value is None else parse(value)

    def query(self, *, include_self: bool = False) -> QueryRequest:
        """The query the parameters ask for (``include_self``: whether the route takes it),
        checked by :class:`~engine.database.query.QueryRequest`: ``k`` or ``radius``, and with
        ``segments=true`` the stretch ``from``/``to`` and ``per_motion``, which go only with it."""
        return QueryRequest(
            k=self.parsed("k", options.k_from_text), radius=self.parsed("radius", options.radius_from_text),
            segments=self.flag("segments", False),
            start_s=self.parsed("from", lambda text: options.seconds_from_text("from", text)),
            end_s=self.parsed("to", lambda text: options.seconds_from_text("to", text)),
            per_motion=self.parsed("per_motion", options.per_motion_from_text),
            include_self=self.flag("include_self", False) if include_self else False)


# -- the application -----------------------------------------------------------------------------
@dataclass
class ServerConfig:
    """What ``biped serve`` was started with, beyond the database."""

    access: Access
    max_upload_bytes: int = uploads.DEFAULT_MAX_UPLOAD_BYTES
    amc_fps: float | None = None


Handler = Callable[[Request], Awaitable[Response]]


def create_app(shared: SharedDatabase, config: ServerConfig) -> Starlette:
    """The application serving ``shared`` under ``config``'s rules."""
    access = config.access
    upload_slots = asyncio.Semaphore(UPLOADS_IN_FLIGHT)
    page = resources.files("engine.serve").joinpath("page.html").read_text(encoding="utf-8")

    def guarded(handler: Handler, *, write: bool = False, read: bool = True) -> Handler:
        """``handler`` behind the token rule (``read=False``: open to all) and the error mapping."""
        async def run(request: Request) -> Response:
            if write or read:
                refused = access.check(request.headers.get("authorization"), write=write)
                if refused:
                    status, message = refused
                    return error_response(status, message, {"www-authenticate": "Bearer"} if status == 401 else None)
            try:
                return await handler(request)
            except (MotionError, HTTPError) as exc:
                status = status_of(exc)
                if status >= 500:
                    log.error("%s %s: %s", request.method, request.url.path, exc)
                return error_response(status, shown_text(str(exc)))
        return run

    def motion_id(request: Request) -> int:
        text = request.path_params["motion_id"]
        if not text.isascii() or not text.isdigit() or len(text) > 18:
            raise HTTPError(404, f"no motion with id {text!r}: ids are positive integers")
        return int(text)

    async def upload_of(request: Request, name: str | None) -> uploads.Upload:
        """The request's upload, within the limit, parsed in memory (one of a few at once)."""
        limit = config.max_upload_bytes
        declared = request.headers.get("content-length")
        if declared is not None:
            if not declared.isdigit():
                raise HTTPError(400, f"Content-Length must be a number of bytes, got {declared!r}")
            if int(declared) > limit:
                raise uploads.too_large(limit)
        async with upload_slots:
            chunks, total = [], 0
            async for chunk in request.stream():
                total += len(chunk)
                if total > limit:
                    raise uploads.too_large(limit)
                chunks.append(chunk)
            body = b"".join(chunks)
            del chunks
            return uploads.parse_body(body, request.headers.get("content-type", ""), name)

    async def parsed(upload: uploads.Upload, amc_fps: float | None):
        """The upload read by its format's reader, in a worker thread (no database needed)."""
        return await run_in_threadpool(uploads.read_upload, upload,
                                       amc_fps=config.amc_fps if amc_fps is None else amc_fps)

    # -- open routes --
    async def index_page(request: Request) -> Response:
        Params(request, ())
        return HTMLResponse(page, headers=SECURITY_HEADERS)

    async def health(request: Request) -> Response:
        Params(request, ())
        return ok({"status": "ok"})

    async def openapi_document(request: Request) -> Response:
        from engine.serve.openapi import openapi

        Params(request, ())
        return ok(openapi())

    # -- reads --
    async def info(request: Request) -> Response:
        Params(request, ())
        found = await shared.read(lambda db: db.info())
        found["path"] = without_passwords(shown_text(str(found["path"])))
        found["server"] = {"writes": access.token is not None, "read_token": access.read_token,
                           "max_upload_bytes": config.max_upload_bytes}
        return ok(found)

    async def list_motions(request: Request) -> Response:
        params = Params(request, ("label", "offset", "limit"))
        label = params.text("label")
        offset = params.integer("offset", 0, 0, 2**62)
        limit = params.integer("limit", PAGE_DEFAULT, 1, PAGE_MAX)
        rows = await shared.read(lambda db: db.list())
        if label is not None:
            rows = [r for r in rows if r.label == label]
        shown = [row_of(r) for r in rows[offset: offset + limit]]
        return ok({"total": len(rows), "offset": offset, "limit": limit, "motions": shown})

    async def one_motion(request: Request) -> Response:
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

        return ok(await shared.read(read))

    async def download(request: Request) -> Response:
        Params(request, ())
        wanted = motion_id(request)
        found = await shared.read(lambda db: db.source_file(wanted))
        quoted = found.name.encode("ascii", "replace").decode().replace('"', "_").replace("?", "_")
        return Response(found.data, media_type="application/octet-stream",
                        headers={**SECURITY_HEADERS, "content-disposition": f'attachment; filename="{quoted}"'})

    def resolved(asked: QueryRequest) -> QueryRequest:
        """``radius=auto`` as the calibrated radius, measured under the write lock (:mod:`.session`)."""
        return replace(asked, radius=shared.auto_radius_now()) if asked.radius == "auto" else asked

    async def query_by_id(request: Request) -> Response:
        params = Params(request, ("id", *QUERY_PARAMS, "include_self"))
        wanted = params.integer("id", None, 0, 2**62)
        if wanted is None:
            raise HTTPError(400, "GET /api/query needs id=N (a stored motion); to query by a file, POST it")
        asked = params.query(include_self=True)

        def run():
            ready = asked if asked.segments else resolved(asked)
            return shared.read_now(lambda db: db.answer(ready, motion_id=wanted), windows=asked.segments)

        return ok((await run_in_threadpool(run)).to_dict())

    async def query_by_file(request: Request) -> Response:
        params = Params(request, (*QUERY_PARAMS, "name", "amc_fps", "poses"))
        asked = params.query()
        with_poses = params.flag("poses", False)
        amc_fps = params.number("amc_fps", 1e-6, 1e6)
        upload = await upload_of(request, params.text("name"))
        loaded = await parsed(upload, amc_fps)

        def run():
            ready = asked if asked.segments else resolved(asked)

            def answer(db):
                motion = uploads.motion_of(loaded, upload.name, db)
                found = db.answer(ready, motion=motion).to_dict()
                found["query"] = {"name": shown_text(motion.name), "keyframes": len(motion.times_s)}
                if with_poses:
                    found["query"]["poses"] = poses.motion_poses(motion, db)
                return found

            return shared.read_now(answer, windows=asked.segments)

        return ok(await run_in_threadpool(run))

    # -- writes --
    async def add_motion(request: Request) -> Response:
        params = Params(request, ("label", "name", "amc_fps"))
        label = params.text("label", "")
        amc_fps = params.number("amc_fps", 1e-6, 1e6)
        upload = await upload_of(request, params.text("name"))
        loaded = await parsed(upload, amc_fps)
        new_id, added = await stored(loaded, upload, label)
        return ok({"id": new_id, "added": added, "duplicate_of": None if added else new_id}, 201 if added else 200)

    async def stored(loaded, upload: uploads.Upload, label: str) -> tuple[int, bool]:
        """Store an upload's motion through the library's write path
        (:func:`~engine.database.writes.add_file_bytes`): (its id, whether it was added rather
        than found stored). It is encoded in a worker thread with no lock held, for the
        database's state read just before under the read lock; only the store's transaction
        and the index update take the write lock, so queries go on meanwhile. With
        ``store.keep_files`` the uploaded bytes are kept, so the upload can be downloaded."""
        return await run_in_threadpool(writes.add_file_bytes, shared.read_now, shared.write_now,
                                       lambda db: uploads.motion_of(loaded, upload.name, db, label=label),
                                       upload.data, upload.name)

    async def remove_motion(request: Request) -> Response:
        Params(request, ())
        wanted = motion_id(request)

        def remove(db):
            db.get(wanted)  # 404 for a motion that is not stored
            db.remove(wanted)

        await shared.write(remove)
        return ok({"removed": wanted})

    table: dict[str, dict[str, Handler]] = {
        "/": {"GET": guarded(index_page, read=False)},
        "/api/health": {"GET": guarded(health, read=False)},
        "/api/openapi.json": {"GET": guarded(openapi_document, read=False)},
        "/api/info": {"GET": guarded(info)},
        "/api/motions": {"GET": guarded(list_motions), "POST": guarded(add_motion, write=True)},
        "/api/motions/{motion_id}": {"GET": guarded(one_motion), "DELETE": guarded(remove_motion, write=True)},
        "/api/motions/{motion_id}/file": {"GET": guarded(download)},
        "/api/query": {"GET": guarded(query_by_id), "POST": guarded(query_by_file)},
    }
    routes = [Route(path, by_method(handlers), methods=[*handlers, "HEAD"] if "GET" in handlers else list(handlers))
              for path, handlers in table.items()]

    async def http_error(request: Request, exc: HTTPException) -> Response:
        message = {404: f"no route {request.url.path}", 405: f"method {request.method} is not allowed on"
                   f" {request.url.path}"}.get(exc.status_code, str(exc.detail))
        return error_response(exc.status_code, message, dict(exc.headers or {}))

    async def internal_error(request: Request, exc: Exception) -> Response:
        log.exception("%s %s failed", request.method, request.url.path)
        return error_response(500, f"internal error ({type(exc).__name__})")

    app = Starlette(routes=routes, exception_handlers={HTTPException: http_error, Exception: internal_error})
    app.state.routes_table = {path: sorted(handlers) for path, handlers in table.items()}
    return HostCheck(app, access)


def by_method(handlers: dict[str, Handler]) -> Handler:
    """One endpoint for a path: the handler of the request's method (HEAD as GET), so a
    405's ``Allow`` header lists every method of the path."""
    async def endpoint(request: Request) -> Response:
        return await handlers["GET" if request.method == "HEAD" else request.method](request)
    return endpoint


class HostCheck:
    """ASGI middleware: a request addressed to a host name the server does not answer to is
    refused (403) before any route sees it (DNS rebinding, :mod:`.security`)."""

    def __init__(self, app: Starlette, access: Access) -> None:
        self.app = app
        self.access = access

    @property
    def routes_table(self) -> dict[str, list[str]]:
        """Path -> its methods: what the OpenAPI document must describe (tests/serve)."""
        return self.app.state.routes_table

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http":
            host = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
            if not self.access.host_allowed(host):
                response = error_response(403, f"this server does not answer to host {host!r}")
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)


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
