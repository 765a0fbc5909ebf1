"""Which format a motion file is in, told once, by its content.

A BVH file starts with ``HIERARCHY``; a Milkshape 3D ASCII file has ``Frames:`` and ``Bones:``
lines, usually after a ``// MilkShape 3D ASCII`` comment; an ASF skeleton's first line is one of
its ``:version``, ``:name``, ``:units``, ... sections, an AMC motion's ``:FULLY-SPECIFIED``,
``:DEGREES``/``:RADIANS`` or a frame number (:mod:`engine.formats.asfamc`). What a file is called does not
matter: a suffix only decides which files of a folder are tried (:data:`MOTION_SUFFIXES`).
"""

from __future__ import annotations

from engine.errors import FormatError
from engine.formats.text import is_ascii_digits

FORMATS = ("bvh", "milkshape", "asf", "amc")
#: Suffixes of the files taken from a folder, with what such files usually are (for
#: messages); files named one by one are read whatever their suffix: the content decides.
MOTION_SUFFIXES = {".bvh": "BVH", ".txt": "Milkshape 3D ASCII", ".amc": "AMC (its .asf is found beside it)"}
#: Bytes of a file's start that detection looks at.
SNIFF_BYTES = 1 << 16


def detect_format(data: bytes, label: str = "<text>") -> str:
    """``"bvh"``, ``"milkshape"``, ``"asf"`` or ``"amc"`` from a file's content; anything else
    is a :class:`~engine.errors.FormatError` naming the file and the first line."""
    head = data[:SNIFF_BYTES]
    first_line, first_text = 0, ""
    lines = head.split(b"\n")
    for number, raw in enumerate(lines, start=1):
        text = raw.decode("latin-1").strip().lstrip("\ufeff").lstrip("\xef\xbb\xbf").strip()
        if text:
            first_line, first_text = number, text
            break
    if first_text.upper() == "HIERARCHY":
        return "bvh"
    keys = set()
    for raw in lines:
        text = raw.decode("latin-1").strip()
        if text.lower().startswith("// milkshape 3d ascii"):
            keys.add("comment")
        key = text.partition(":")[0].strip().lower() if ":" in text else ""
        if key in ("frames", "bones", "meshes", "materials"):
            keys.add(key)
    if "bones" in keys or ("comment" in keys and "frames" in keys) or {"frames", "meshes"} <= keys:
        return "milkshape"
    asf_or_amc = _asf_or_amc(lines)
    if asf_or_amc:
        return asf_or_amc
    if b"\x00" in head:
        what = "binary data"
    elif not first_text:
        what = "an empty file"
    else:
        what = f"it starts with {first_text[:40]!r}"
    raise FormatError(f"{label} line {max(first_line, 1)}: not a motion file (BVH or Milkshape 3D ASCII): {what}")


_ASF_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata", ":hierarchy")
_AMC_HEADERS = (":fully-specified", ":degrees", ":radians")


def _asf_or_amc(lines: list[bytes]) -> str | None:
    """``"asf"`` or ``"amc"`` when the first line that is no ``#`` comment starts one."""
    for raw in lines[:200]:
        text = raw.decode("latin-1").split("#", 1)[0].strip().lstrip("\ufeff").lstrip("\xef\xbb\xbf")
        if not text:
            continue
        word = text.split()[0].lower()
        if word in _ASF_SECTIONS:
            return "asf"
        if word in _AMC_HEADERS or is_ascii_digits(word):
            return "amc"
        return None
    return None
