"""The routes about the server itself: the web page, health, the OpenAPI document, the info.

The first three are open to all (a client learns what the server is before it has a token);
``/api/info`` is a read: the database's counts, labels, layout and back-end, and the rules
the server was started with, so the page knows whether to offer uploads.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from starlette.requests import Request
from starlette.responses import HTMLResponse, Response

from engine.serve.context import ServeContext
from engine.serve.handling import OPEN, READ, SECURITY_HEADERS, Params, ok, without_passwords
from engine.store import shown_text


@cache
def page_html() -> str:
    """The web page (package data of :mod:`engine.serve`), read once."""
    return resources.files("engine.serve").joinpath("page.html").read_text(encoding="utf-8")


async def index_page(context: ServeContext, request: Request) -> Response:
    Params(request, ())
    return HTMLResponse(page_html(), headers=SECURITY_HEADERS)


async def health(context: ServeContext, request: Request) -> Response:
    Params(request, ())
    return ok({"status": "ok"})


async def openapi_document(context: ServeContext, request: Request) -> Response:
    from engine.serve.openapi import openapi

    Params(request, ())
    return ok(openapi())


async def info(context: ServeContext, request: Request) -> Response:
    Params(request, ())
    found = await context.shared.read(lambda db: db.info())
    found["path"] = without_passwords(shown_text(str(found["path"])))
    config = context.config
    found["server"] = {"writes": config.access.token is not None, "read_token": config.access.read_token,
                       "max_upload_bytes": config.max_upload_bytes}
    return ok(found)


ROUTES = {
    "/": {"GET": (index_page, OPEN)},
    "/api/health": {"GET": (health, OPEN)},
    "/api/openapi.json": {"GET": (openapi_document, OPEN)},
    "/api/info": {"GET": (info, READ)},
}
