"""Reading text formats: the one line reader and the one number parser of every reader.

:class:`LineReader` hands out a file's meaningful lines one at a time, straight from its
bytes (a list of every line would take several times the file's size in memory before the
first count could be refused), with their 1-based numbers; every problem it reports is a
:class:`~engine.errors.FormatError` starting ``"FILE line N:"``. :func:`parse_number` reads one
number the way every reader accepts numbers: finite and within
:data:`~engine.limits.MAX_ABS_VALUE`.
"""

from __future__ import annotations

import math

from engine.errors import FormatError
from engine.limits import MAX_ABS_VALUE


def decode_line(raw: bytes) -> str:
    """One line of a text file as str: UTF-8 if it is valid, else Latin-1 (never fails)."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def shown(text: str, limit: int = 40) -> str:
    """``text`` quoted for a message, cut after ``limit`` characters (saying how long it was)."""
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit] + '...'!r} ({len(text)} characters)"


def cut(text: str, limit: int = 40) -> str:
    """``text`` as it is for a message, cut after ``limit`` characters (saying how long it was)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


#: Longest message a reader raises: file content quoted in one is cut (:func:`shown`), and a
#: message still longer (a long name repeated) is cut here, so an error stays one readable line.
MAX_MESSAGE_CHARS = 500


def cut_message(message: str) -> str:
    """``message`` cut to :data:`MAX_MESSAGE_CHARS`, saying how long it was."""
    if len(message) <= MAX_MESSAGE_CHARS:
        return message
    return f"{message[:MAX_MESSAGE_CHARS]}... (a message of {len(message)} characters, cut)"


def is_ascii_digits(text: str) -> bool:
    """Whether ``text`` is one or more ASCII digits (``str.isdigit`` also takes ``"²"`` and
    other scripts' digits, which no file format means as numbers)."""
    return text.isascii() and text.isdigit()


def parse_int(text: str) -> int:
    """The int a token spells in ASCII (``int()`` also reads other scripts' digits);
    ValueError otherwise."""
    if not text.isascii():
        raise ValueError(text)
    return int(text)


def parse_float(text: str) -> float:
    """The float a token spells in ASCII (``float()`` also reads other scripts' digits);
    ValueError otherwise. :func:`parse_number` adds the bounds of a file's values."""
    if not text.isascii():
        raise ValueError(text)
    return float(text)


class NumberError(ValueError):
    """A token that is not a number a file may hold; ``problem`` says why:
    ``"syntax"``, ``"not finite"`` or ``"out of range"``."""

    def __init__(self, problem: str) -> None:
        super().__init__(problem)
        self.problem = problem


def parse_number(text: str, *, underscores: bool = True) -> float:
    """The float a token spells, finite and at most :data:`~engine.limits.MAX_ABS_VALUE` in
    magnitude, else :class:`NumberError`. ``underscores=False`` refuses Python's digit
    separators (``1_000``), as numpy's reader of frame data does."""
    try:
        if not underscores and "_" in text:
            raise ValueError(text)
        value = parse_float(text)
    except ValueError:
        raise NumberError("syntax") from None
    if not math.isfinite(value):
        raise NumberError("not finite")
    if abs(value) > MAX_ABS_VALUE:
        raise NumberError("out of range")
    return value


class LineReader:
    """The meaningful lines of a text file: stripped, not blank, and with ``comment`` given,
    not starting with it; a byte-order mark before the first line is dropped.

    ``pos`` is the byte offset of the first line not read yet (a reader may hand the rest to
    a faster parser) and ``line`` the number of the last line read. A line holding a NUL byte
    is binary data, refused as not being a ``format_name`` text file; with
    ``scan_binary=True`` the whole file is checked at once, before any line is read.
    """

    def __init__(self, data: bytes, label: str, format_name: str, *, comment: str | None = None,
                 scan_binary: bool = False) -> None:
        self.data, self.label, self.format_name, self.comment = data, label, format_name, comment
        self.pos = 0
        self.line = 0
        self.peeked: tuple[int, str] | None = None
        if scan_binary:
            nul = data.find(b"\x00")
            if nul >= 0:
                raise self._binary(data.count(b"\n", 0, nul) + 1)

    def error(self, line: int, message: str) -> FormatError:
        return FormatError(cut_message(f"{self.label} line {line}: {message}"))

    def _binary(self, line: int) -> FormatError:
        return self.error(line, f"binary data (NUL bytes); this is not a {self.format_name} text file")

    @property
    def last_line(self) -> int:
        """Number of the file's last line (at least 1), for errors at its end."""
        pieces = self.data.count(b"\n") + 1
        return max(pieces - 1 if self.data.endswith(b"\n") else pieces, 1)

    def _read(self) -> tuple[int, str] | None:
        data = self.data
        while self.pos < len(data):
            end = data.find(b"\n", self.pos)
            end = len(data) if end < 0 else end
            raw, self.pos = data[self.pos:end], end + 1
            self.line += 1
            if b"\x00" in raw:
                raise self._binary(self.line)
            text = decode_line(raw).strip()
            if self.line == 1:
                text = text.lstrip("\ufeff").strip()
            if text and not (self.comment and text.startswith(self.comment)):
                return self.line, text
        return None

    def more(self) -> bool:
        """Whether a meaningful line is left."""
        if self.peeked is None:
            self.peeked = self._read()
        return self.peeked is not None

    def next(self, expecting: str) -> tuple[int, str]:
        """The next meaningful line and its number; the end of the file is an error saying
        that ``expecting`` was expected there."""
        item, self.peeked = (self.peeked, None) if self.peeked is not None else (self._read(), None)
        if item is None:
            raise self.error(self.last_line, f"the file ends where {expecting} was expected")
        return item

    def remaining(self, enough: int) -> int:
        """Meaningful lines left, counted exactly only when fewer than ``enough`` may be left
        (a line count bounds them cheaply); otherwise ``enough``."""
        if self.data.count(b"\n", self.pos) + 2 < enough:
            saved = (self.pos, self.line, self.peeked)
            count = int(self.more())
            self.peeked = None
            while self._read() is not None:
                count += 1
            self.pos, self.line, self.peeked = saved
            return count
        return enough

    def numbers_in(self, line: int, fields: list[str], what: str, count: int | None = None,
                   at_least: bool = False) -> list[float]:
        """The numbers of ``fields`` (from line ``line``), ``count`` of them (or at least
        ``count``) when given; any problem names ``what``."""
        if count is not None and ((len(fields) < count) if at_least else (len(fields) != count)):
            need = f"at least {count}" if at_least else f"{count}"
            raise self.error(line, f"{what} needs {need} numbers, found {len(fields)}")
        values = []
        for item in fields:
            try:
                values.append(parse_number(item))
            except NumberError as exc:
                if exc.problem == "syntax":
                    raise self.error(line, f"{what}: {shown(item)} is not a number") from None
                if exc.problem == "not finite":
                    raise self.error(line, f"{what}: {cut(item)} is not a finite number") from None
                raise self.error(line, f"{what}: {cut(item)} is out of range (beyond ±{MAX_ABS_VALUE:g})") from None
        return values
