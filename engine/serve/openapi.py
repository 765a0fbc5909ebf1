"""The OpenAPI 3.1 description of the API, written by hand (``GET /api/openapi.json``).

Written out rather than generated: the routes are few, and Starlette keeps no schema of its
own. tests/serve checks that every route of :func:`engine.serve.app.create_app` is described
here and that nothing else is.
"""

from __future__ import annotations

ERROR = {"$ref": "#/components/schemas/Error"}


def _param(name: str, where: str, schema: dict, description: str, required: bool = False) -> dict:
    return {"name": name, "in": where, "required": required, "schema": schema, "description": description}


_ID = _param("motion_id", "path", {"type": "integer", "minimum": 0}, "a stored motion's id", True)
_K = _param("k", "query", {"type": "integer", "minimum": 1, "maximum": 100000}, "return the k nearest")
_RADIUS = _param("radius", "query", {"oneOf": [{"type": "number", "minimum": 0}, {"const": "auto"}]},
                 "return every motion within this distance, or 'auto' (calibrated); not with k")
_SEGMENTS = [
    _param("segments", "query", {"type": "boolean"}, "search inside the stored motions: the hits are"
           " windows, each with start_s and end_s; a database without windows answers 400 (default false)"),
    _param("from", "query", {"type": "number", "minimum": 0}, "with segments: query with the keyframes from this"
           " time (seconds on the query's clock; default its start)"),
    _param("to", "query", {"type": "number", "minimum": 0}, "with segments: ... up to this time (default its end)"),
    _param("per_motion", "query", {"type": "integer", "minimum": 1}, "with segments: hits one motion may give,"
           " none overlapping (default [segments] per_motion)")]
_NAME = _param("name", "query", {"type": "string", "maxLength": 255},
               "the uploaded file's name (a raw body has none); only shown and stored, never opened")
_AMC_FPS = _param("amc_fps", "query", {"type": "number", "exclusiveMinimum": 0},
                  "frame rate of an AMC motion (default 120)")
_UPLOAD = {"required": True, "content": {
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
        "file": {"type": "string", "format": "binary", "description": "the motion file (BVH, Milkshape, AMC)"},
        "asf": {"type": "string", "format": "binary", "description": "the ASF skeleton of an AMC motion"}}}}}}


def _json(description: str, schema: dict | None = None) -> dict:
    return {"description": description, "content": {"application/json": {"schema": schema or {"type": "object"}}}}


def _errors(*statuses: int) -> dict:
    words = {400: "bad input", 401: "no bearer token", 403: "wrong token, no writes, or another host",
             404: "no such motion", 410: "the source file changed", 413: "body above the upload limit",
             503: "busy: try again"}
    return {str(s): {"description": words[s], "content": {"application/json": {"schema": ERROR}}} for s in statuses}


def openapi() -> dict:
    """The OpenAPI document."""
    return {
        "openapi": "3.1.0",
        "info": {"title": "biped serve", "version": "1",
                 "description": "Query, browse, add and remove the motions of one motion database."},
        "paths": _paths(),
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": _schemas(),
        },
    }


def _paths() -> dict:
    """Each route's path item: its methods, parameters, bodies and answers."""
    hits = {"type": "object", "properties": {
        "hits": {"type": "array", "items": {"$ref": "#/components/schemas/Hit"}}, "backend": {"type": "string"},
        "elapsed_ms": {"type": "number"}, "radius": {"type": "number"},
        "segments": {"type": "boolean", "description": "true: a segment query, its hits have start_s and end_s"},
        "query_start_s": {"type": "number", "description": "segments: the stretch of the query searched with"},
        "query_end_s": {"type": "number"}}}
    read = {"security": [{}, {"bearer": []}]}
    write = {"security": [{"bearer": []}]}
    return {
        "/": {"get": {"summary": "the web page", "responses": {"200": {"description": "HTML"}}}},
        "/api/health": {"get": {"summary": "the server answers", "responses": {"200": _json("ok")}}},
        "/api/openapi.json": {"get": {"summary": "this document", "responses": {"200": _json("OpenAPI")}}},
        "/api/info": {"get": {"summary": "counts, labels, layout, back-end, server rules", **read,
                              "responses": {"200": _json("info"), **_errors(401, 403)}}},
        "/api/motions": {
            "get": {"summary": "list motions", **read, "parameters": [
                _param("label", "query", {"type": "string"}, "only motions with this label"),
                _param("offset", "query", {"type": "integer", "minimum": 0}, "skip this many"),
                _param("limit", "query", {"type": "integer", "minimum": 1, "maximum": 1000}, "page size")],
                "responses": {"200": _json("a page of motions"), **_errors(400, 401, 403)}},
            "post": {"summary": "add an uploaded motion file", **write, "requestBody": _UPLOAD, "parameters": [
                _param("label", "query", {"type": "string", "maxLength": 255}, "label to store"), _NAME, _AMC_FPS],
                "responses": {"201": _json("added: {id, added: true}"),
                              "200": _json("the same bytes are stored: {id, added: false, duplicate_of}"),
                              **_errors(400, 401, 403, 413, 503)}}},
        "/api/motions/{motion_id}": {
            "get": {"summary": "one motion, with its keyframe poses", **read, "parameters": [
                _ID, _param("poses", "query", {"type": "boolean"}, "include the stick-figure poses (default true)")],
                "responses": {"200": _json("the motion"), **_errors(400, 401, 403, 404)}},
            "delete": {"summary": "remove a motion", **write, "parameters": [_ID],
                       "responses": {"200": _json("{removed: id}"), **_errors(401, 403, 404, 503)}}},
        "/api/motions/{motion_id}/file": {
            "get": {"summary": "the motion's source file", **read, "parameters": [_ID],
                    "responses": {"200": {"description": "the file's bytes",
                                          "content": {"application/octet-stream": {}}},
                                  **_errors(401, 403, 404, 410)}}},
        "/api/query": {
            "get": {"summary": "query by a stored motion", **read, "parameters": [
                _param("id", "query", {"type": "integer", "minimum": 0}, "the query motion", True), _K, _RADIUS,
                _param("include_self", "query", {"type": "boolean"}, "keep the query motion in the hits"),
                *_SEGMENTS],
                "responses": {"200": _json("hits", hits), **_errors(400, 401, 403, 404, 503)}},
            "post": {"summary": "query by an uploaded motion file", **read, "requestBody": _UPLOAD,
                     "parameters": [_K, _RADIUS, _NAME, _AMC_FPS, _param(
                         "poses", "query", {"type": "boolean"}, "include the query's poses (default false)"),
                         *_SEGMENTS],
                     "responses": {"200": _json("hits", hits), **_errors(400, 401, 403, 413, 503)}}},
    }


def _schemas() -> dict:
    """The shared schemas: an error body and a hit."""
    return {
        "Error": {"type": "object", "required": ["error"], "properties": {"error": {
            "type": "object", "properties": {"status": {"type": "integer"}, "message": {"type": "string"}}}}},
        "Hit": {"type": "object", "required": ["id", "name", "label", "distance"], "properties": {
            "id": {"type": "integer"}, "name": {"type": "string"}, "label": {"type": "string"},
            "distance": {"type": "number"}, "stage": {"type": "string"},
            "start_s": {"type": "number", "description": "a segment hit: where its window starts (s)"},
            "end_s": {"type": "number", "description": "... and ends, on the hit motion's clock"},
            "window_id": {"type": "integer", "description": "a segment hit: the window's id"}}},
    }
