"""The routes of ``biped serve``, by resource; :func:`engine.serve.app.create_app` mounts them.

Each module holds plain handlers of ``(context, request)`` (:mod:`engine.serve.context`) and
a ``ROUTES`` table, path -> method -> (handler, who may call it), in the order they are mounted:

* :mod:`.meta` — the page, health, the OpenAPI document, the database's info;
* :mod:`.motions` — list, one motion, add an upload, remove, download the source file;
* :mod:`.query` — queries by a stored motion and by an upload, whole motions or segments.
"""
