"""TOML files of a few kilobytes (config files, joint maps), read within bounds.

* :func:`read_toml_file` reads regular files only (a FIFO, a device or a folder is refused
  from its status, without opening it for a blocking read) and at most
  :data:`~engine.limits.MAX_CONFIG_BYTES`, refused from the file's size before reading.
* :func:`parse_toml` counts the document's nesting before parsing it, every part of a dotted
  key or a table header a level (:func:`nesting_bound`), and refuses a document deeper
  than :data:`~engine.limits.MAX_CONFIG_DEPTH`: the TOML reader recurses once a level and
  costs more than linear time in the parts of one key.

Every failure is one :class:`~engine.errors.ConfigError` naming the file and the bound.
"""

from __future__ import annotations

import os
import re
import stat
import tomllib

from engine.errors import ConfigError
from engine.limits import MAX_CONFIG_BYTES, MAX_CONFIG_DEPTH, nesting_depth


def read_toml_file(path: str | os.PathLike, what: str = "config file") -> dict:
    """The document of the TOML file at ``path``, a ``what`` ("config file", "joint map") in
    messages; a ConfigError if the file is missing, unreadable, not a regular file, larger
    than :data:`~engine.limits.MAX_CONFIG_BYTES`, not UTF-8, not TOML or nested too deep."""
    label = f"{what} {path}"
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise ConfigError(f"{label} is not a regular file")
        # non-blocking, so a file swapped for a FIFO after the check cannot hang the open
        with open(os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)), "rb") as handle:
            status = os.fstat(handle.fileno())
            if not stat.S_ISREG(status.st_mode):
                raise ConfigError(f"{label} is not a regular file")
            if status.st_size > MAX_CONFIG_BYTES:
                raise _too_big(label, status.st_size)
            data = handle.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{label} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"{label} cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_CONFIG_BYTES:  # the file grew after its size was read
        raise _too_big(label, len(data))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{label} is not UTF-8 text: {exc}") from None
    return parse_toml(text, str(path), what)


def _too_big(label: str, size: int) -> ConfigError:
    return ConfigError(f"{label} is {size} bytes or more; at most {MAX_CONFIG_BYTES} bytes are read")


def parse_toml(text: str, source: str, what: str = "config file") -> dict:
    """A TOML document whose arrays and tables nest at most :data:`~engine.limits.MAX_CONFIG_DEPTH`
    deep; ConfigError otherwise. The depth is counted before parsing (:func:`nesting_bound`),
    and again on the parsed document, so a form the count misses is still refused, and a
    reader that runs out of stack is a ConfigError, never a RecursionError."""
    too_deep = ConfigError(f"{what} {source}: arrays and tables nest too deep; at most {MAX_CONFIG_DEPTH}"
                           f" levels are read")
    if nesting_bound(text, MAX_CONFIG_DEPTH) > MAX_CONFIG_DEPTH:
        raise too_deep
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise too_deep from None
    if nesting_depth(document) > MAX_CONFIG_DEPTH:
        raise too_deep
    return document


_NAME = r'''(?: """(?:[^"\\]|\\.|"(?!""))*"""      # multi-line basic string
             | \'\'\'(?:[^']|'(?!''))*\'\'\'      # multi-line literal string
             | "(?:[^"\\\n]|\\.)*"                # basic string
             | '[^'\n]*'                          # literal string
             | [^\s\[\]{}=,.\#"']+ )              # a bare key, a number, a date, a word
'''
_PARTS = re.compile(_NAME, re.S | re.X)
_TOKENS = re.compile(rf'''
    (?P<chain> {_NAME} (?: [ \t]*\.[ \t]* {_NAME} )* ) (?P<equals> [ \t]*= )?
  | (?P<comment> \#[^\n]* )
  | (?P<newline> \n\s* )
  | (?P<punct> [\[\]{{}}=,] )
''', re.S | re.X)


def nesting_bound(text: str, limit: int) -> int:
    """How deep the TOML ``text`` nests, counted as :func:`~engine.limits.nesting_depth` counts
    the parsed document (the document itself is 1; each table, array, inline table and each
    part of a dotted key or a table header adds one), without parsing it; an array of tables
    inside another counts one level short, which the check of the parsed document catches.
    The count stops as soon as it passes ``limit``, so its time is linear in the text.

    Strings and comments are skipped whole; dotted names (keys, and numbers: ``1.5``) are
    one token each, and a chain of more than ``limit`` names counts as too deep wherever it
    stands, so a key the count misplaces is still bounded."""
    open_brackets: list[tuple[str, int]] = []  # "[" or "{" and the level of what it opened
    table = 1  # level of the current [table]
    reading_key = True  # at a line's start, or after "{" or "," in an inline table
    header: int | None = None  # names in a [table] header being read
    header_open = 0  # its "[": one, or two for an array of tables
    value_level = 1  # level of the table that holds the value being read
    deepest = 1
    for token in _TOKENS.finditer(text):
        kind = token.lastgroup
        lexeme = token.group()
        if kind == "comment":
            continue
        if kind == "equals" or (kind == "chain" and token.group("equals") is not None):
            kind = "chain"
        if kind == "chain":
            chain = token.group("chain")
            parts = 1 if "." not in chain else len(_PARTS.findall(chain))
            if parts > limit:
                return parts
            if header is not None:
                header += parts
            elif reading_key and token.group("equals") is not None:
                base = open_brackets[-1][1] if open_brackets else table
                value_level = base + parts - 1
                deepest = max(deepest, value_level)
                reading_key = False
        elif kind == "newline":
            if not open_brackets:
                reading_key, header = True, None
        elif header is not None:
            if lexeme == "[" and header == 0:
                header_open += 1
            elif lexeme == "]":
                table = 1 + header + (header_open > 1)  # an array of tables adds its list
                deepest = max(deepest, table)
                header, reading_key = None, False  # the rest of the line is no key
        elif lexeme == "[" and reading_key and not open_brackets:
            header, header_open = 0, 1
        elif lexeme in ("[", "{"):
            outer = open_brackets[-1][1] if open_brackets and open_brackets[-1][0] == "[" else value_level
            open_brackets.append((lexeme, outer + 1))
            deepest = max(deepest, outer + 1)
            reading_key = lexeme == "{"
        elif lexeme in ("]", "}"):
            if open_brackets:
                open_brackets.pop()
        elif lexeme == "," and open_brackets and open_brackets[-1][0] == "{":
            reading_key = True
        if deepest > limit:
            return deepest
    return deepest
