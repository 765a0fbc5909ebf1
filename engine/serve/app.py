"""The HTTP API and the web page of ``biped serve``: one Starlette application, assembled.

:func:`create_app` builds the shared context (:mod:`.context`), mounts the routes of
:mod:`.routes` behind their token rule (:func:`~.handling.guarded`), maps the errors Starlette
raises itself (no route, wrong method, a failure) to JSON, and wraps it all in the Host check.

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
``segments=true`` asks a segment query (docs/segments.md): the hits are windows of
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

import logging

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route

from engine.serve.context import ServeContext, ServerConfig
from engine.serve.handling import Handler, error_response, guarded
from engine.serve.routes import meta, motions, query
from engine.serve.security import Access
from engine.serve.session import SharedDatabase

log = logging.getLogger(__name__)

#: The route tables mounted, in order.
ROUTE_MODULES = (meta, motions, query)


def create_app(shared: SharedDatabase, config: ServerConfig) -> HostCheck:
    """The application serving ``shared`` under ``config``'s rules."""
    context = ServeContext.create(shared, config)
    table: dict[str, dict[str, Handler]] = {
        path: {method: guarded(context, handler, needs) for method, (handler, needs) in methods.items()}
        for module in ROUTE_MODULES for path, methods in module.ROUTES.items()}
    routes = [Route(path, by_method(handlers), methods=[*handlers, "HEAD"] if "GET" in handlers else list(handlers))
              for path, handlers in table.items()]
    app = Starlette(routes=routes, exception_handlers={HTTPException: http_error, Exception: internal_error})
    app.state.routes_table = {path: sorted(handlers) for path, handlers in table.items()}
    return HostCheck(app, config.access)


def by_method(handlers: dict[str, Handler]) -> Handler:
    """One endpoint for a path: the handler of the request's method (HEAD as GET), so a
    405's ``Allow`` header lists every method of the path."""
    async def endpoint(request: Request) -> Response:
        return await handlers["GET" if request.method == "HEAD" else request.method](request)
    return endpoint


async def http_error(request: Request, exc: HTTPException) -> Response:
    """Starlette's own errors (no such route, a method the path does not take) as JSON."""
    message = {404: f"no route {request.url.path}", 405: f"method {request.method} is not allowed on"
               f" {request.url.path}"}.get(exc.status_code, str(exc.detail))
    return error_response(exc.status_code, message, dict(exc.headers or {}))


async def internal_error(request: Request, exc: Exception) -> Response:
    """Any other failure: logged with its traceback, answered 500 naming only its type."""
    log.exception("%s %s failed", request.method, request.url.path)
    return error_response(500, f"internal error ({type(exc).__name__})")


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
