"""``biped serve``: the motion database as an HTTP JSON API and a web page.

Built on **Starlette** with **uvicorn**. Starlette is a small ASGI toolkit (routing,
requests, responses, streaming bodies) with few dependencies and a steady release history
under the Encode project, which also maintains uvicorn and httpx; it needs no data-model
library. FastAPI, built on top of it, adds pydantic models and a generated OpenAPI
document: for a dozen routes whose inputs are query parameters and a file, that is a second
large dependency to describe what a short hand-written schema (:mod:`.openapi`) says.

* :mod:`.app` — the application assembled: routes mounted, Starlette's errors as JSON, the Host check;
* :mod:`.routes` — the route handlers by resource (meta, motions, query);
* :mod:`.context` — the state the handlers share: the database, the server's rules, the upload slots;
* :mod:`.handling` — parameters, errors as JSON, the token guard, reading an upload;
* :mod:`.session` — one database shared by worker threads: reads together, writes alone;
* :mod:`.security` — the bearer token, loopback binding, which requests need what;
* :mod:`.uploads` — request bodies to motions in memory, within the upload limit;
* :mod:`.poses` — keyframe poses as JSON for the page's stick figures;
* :mod:`.openapi` — the API description; ``page.html`` — the web page (package data);
* :mod:`.server` — binding the socket and running uvicorn.
"""
