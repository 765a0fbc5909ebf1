"""What every route uses to read a request and answer it: parameters, errors as JSON, the guard.

:class:`Params` takes a request's query parameters by name and type and refuses the ones a
route does not know; :class:`HTTPError` and :func:`status_of` give each error its HTTP status,
and :func:`error_response` and :func:`ok` write the JSON bodies with the security headers
every response carries. :func:`guarded` puts a handler behind the token rule of its route
(open, read or write) and turns the errors it raises into those bodies. :func:`upload_of`
and :func:`parsed_upload` read a request's upload within the limit, a few at once.
"""

from __future__ import annotations

import logging
import math
import re
from typing import Awaitable, Callable, TypeVar

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import JSONResponse, Response

from engine import limits
from engine.settings import query as options
from engine.database.query import QueryRequest
from engine.errors import (CorruptDatabaseError, DatabaseBusyError, DatabaseReadOnlyError,
                           InvalidMotionError, MotionError, SourceChangedError, SourceUnavailableError, UnknownMotionError)
from engine.serve import uploads
from engine.serve.context import ServeContext
from engine.store import shown_text

log = logging.getLogger(__name__)
_T = TypeVar("_T")

#: Longest label an upload may set (a label is a word or a short phrase).
MAX_LABEL_CHARS = 255
#: What every response carries: no content sniffing, no framing, no referrer; the page's own
#: scripts and styles only (they are inline: no file of any other origin is ever loaded).
SECURITY_HEADERS = {
    "x-content-type-options": "nosniff", "x-frame-options": "DENY", "referrer-policy": "no-referrer",
    "content-security-policy": "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline';"
                               " img-src data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none';"
                               " form-action 'none'",
}
#: Who may call a route: anyone, a reader (the token when reads need it), a writer (the token).
OPEN, READ, WRITE = "open", "read", "write"

Handler = Callable[[Request], Awaitable[Response]]
#: A route's handler: what it answers to a request, given the shared state.
RouteHandler = Callable[[ServeContext, Request], Awaitable[Response]]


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


def guarded(context: ServeContext, handler: RouteHandler, needs: str) -> Handler:
    """``handler`` behind the token rule ``needs`` (:data:`OPEN`, :data:`READ` or
    :data:`WRITE`) and the error mapping, given ``context``."""
    write = needs == WRITE

    async def run(request: Request) -> Response:
        if needs != OPEN:
            refused = context.config.access.check(request.headers.get("authorization"), write=write)
            if refused:
                status, message = refused
                return error_response(status, message, {"www-authenticate": "Bearer"} if status == 401 else None)
        try:
            return await handler(context, request)
        except (MotionError, HTTPError) as exc:
            status = status_of(exc)
            if status >= 500:
                log.error("%s %s: %s", request.method, request.url.path, exc)
            return error_response(status, shown_text(str(exc)))
    return run


# -- parameters ---------------------------------------------------------------------------------
class Params:
    """A request's query parameters, each taken once by name and type; unknown or repeated
    ones are refused when it is made (400, naming them and the valid ones)."""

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
        number = self.parsed(name, lambda text: _integer_within(name, text, low, high))
        return default if number is None else number

    def number(self, name: str, low: float, high: float) -> float | None:
        return self.parsed(name, lambda text: _finite_within(name, text, low, high))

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


def _integer_within(name: str, text: str, low: int, high: int) -> int:
    """Parameter ``name``'s ``text`` as an integer in ``[low, high]``."""
    try:
        number = int(text)
    except ValueError:
        raise HTTPError(400, f"{name} must be an integer from {low} to {high}, got {text!r}") from None
    return int(limits.bounded(name, number, low=low, high=high, integer=True, error=InvalidMotionError))


def _finite_within(name: str, text: str, low: float, high: float) -> float:
    """Parameter ``name``'s ``text`` as a finite number in ``[low, high]``."""
    try:
        number = float(text)
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        raise HTTPError(400, f"{name} must be a finite number from {low:g} to {high:g}, got {text!r}")
    return float(limits.bounded(name, number, low=low, high=high, error=InvalidMotionError))


# -- uploads ------------------------------------------------------------------------------------
async def upload_of(context: ServeContext, request: Request, name: str | None) -> uploads.Upload:
    """The request's upload, within the limit, parsed in memory (in one of the context's
    upload slots, so only a few bodies are held at once)."""
    limit = context.config.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared is not None:
        if not declared.isdigit():
            raise HTTPError(400, f"Content-Length must be a number of bytes, got {declared!r}")
        if int(declared) > limit:
            raise uploads.too_large(limit)
    async with context.upload_slots:
        chunks, total = [], 0
        async for chunk in request.stream():
            total += len(chunk)
            if total > limit:
                raise uploads.too_large(limit)
            chunks.append(chunk)
        body = b"".join(chunks)
        del chunks
        return uploads.parse_body(body, request.headers.get("content-type", ""), name)


async def parsed_upload(context: ServeContext, upload: uploads.Upload, amc_fps: float | None):
    """The upload read by its format's reader, in a worker thread (no database needed);
    ``amc_fps`` None: the server's."""
    return await run_in_threadpool(uploads.read_upload, upload,
                                   amc_fps=context.config.amc_fps if amc_fps is None else amc_fps)
