"""The file being imported, as every importer sees it: read once, as a regular
file within the size limit (``CCM_MAX_FILE_MB``, `ccm_cli.limits`), so that a
FIFO or a device is a clear error rather than a hang, with its JSON (when it
is JSON) parsed once, for the detectors and the importer alike.

The files a source names (glTF buffers) are read by `read_relative`: only
inside the source's own folder (no absolute path, no ``..`` out of it, no
symlink out of it), each as a regular file within the same limit; ``data:``
URIs are decoded by `decode_data_uri`, within the limit too.
"""

from __future__ import annotations

import base64
import binascii
import codecs
import json
import os
import posixpath
import re
import stat
import urllib.parse
from pathlib import Path, PureWindowsPath

import numpy as np

from ccm_cli import files, limits
from ccm_cli.errors import InputError

_CONTENT = re.compile(rb"[^ \t\r\n]")


def limit_bytes() -> int:
    """The size limit in force for one file read by an import, in bytes."""
    return int(limits.FILE_MB.value() * 1e6)


def read_file(path, *, file: str, follow: bool = True) -> bytes:
    """The bytes of the regular file ``path``, refused over the size limit
    (before it is read) and when it is a FIFO, a device or a socket (or, with
    ``follow=False``, a symlink)."""
    limit = limit_bytes()
    try:
        info = os.stat(path)
    except OSError:
        info = None  # read_regular says why
    if info is not None and stat.S_ISREG(info.st_mode) and info.st_size > limit:
        raise InputError(_over_limit(info.st_size), file=file)
    return files.read_regular(path, limit=limit, follow=follow)


def _over_limit(size: int) -> str:
    return "file of " + limits.FILE_MB.message(None, shown=f"{size / 1e6:.4g} MB")


def read_relative(source: Source, uri, *, what: str) -> bytes:
    """The bytes of the file that the relative URI ``uri`` names, in the folder
    of ``source`` or below it; ``what`` (``buffers[0]``) starts the errors."""
    file, name = source.file, source.path.name
    if not isinstance(uri, str):
        raise InputError(f"{what}.uri: expected a string, got {type(uri).__name__}", file=file)
    parts = urllib.parse.urlsplit(uri)
    if parts.scheme or parts.netloc:
        raise InputError(
            f"{what}: {short(uri)!r}: only data: URIs and paths relative to {name} are read",
            file=file,
        )
    rel = urllib.parse.unquote(uri)
    if "\0" in rel or not rel:
        raise InputError(f"{what}: {short(uri)!r}: not a file name", file=file)
    if rel.startswith(("/", "\\")) or PureWindowsPath(rel).drive:
        raise InputError(
            f"{what}: {short(rel)!r} is an absolute path; ccm reads only files in the folder "
            f"of {name}",
            file=file,
        )
    if posixpath.normpath(rel).split("/")[0] == "..":
        raise InputError(
            f"{what}: {short(rel)!r} leads out of the folder of {name}; ccm reads only files in it",
            file=file,
        )
    folder = os.path.realpath(source.path.parent)
    target = os.path.realpath(os.path.join(folder, rel))
    if os.path.commonpath([folder, target]) != folder:
        raise InputError(
            f"{what}: {short(rel)!r} is a symlink out of the folder of {name}; ccm reads only "
            "files in it",
            file=file,
        )
    try:
        # The path is resolved: a symlink now in its place was put there since.
        return read_file(target, file=file, follow=False)
    except InputError as exc:
        raise InputError(f"{what}: {short(rel)!r}: {exc.message}", file=file) from None


def decode_data_uri(uri: str, *, file: str, what: str) -> bytes:
    """The bytes of a base64 ``data:`` URI, refused over the size limit
    before it is decoded."""
    head, comma, payload = uri.partition(",")
    if not comma or not head.endswith(";base64"):
        raise InputError(f"{what}: data URI is not base64", file=file)
    size = len(payload) // 4 * 3
    if size > limit_bytes():
        shown = f"{size / 1e6:.4g} MB"
        raise InputError(
            f"{what}: data URI of {limits.FILE_MB.message(None, shown=shown)}", file=file
        )
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InputError(f"{what}: bad base64 data: {exc}", file=file) from None


def short(text: str) -> str:
    """``text``, cut so that a message stays one readable line."""
    return text if len(text) <= 80 else f"{text[:60]}...({len(text)} characters)"


#: Arrays and objects (JSON), or arrays, dictionaries and constructors (.tscn),
#: nested deeper than this are refused: no engine file comes near it, and the
#: parsers recurse, so a file nested 100,000 deep would end in a RecursionError.
MAX_NESTING = 200
#: A JSON string (brackets in it do not nest).
_JSON_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
#: Byte -> its change of nesting depth.
_DEPTH_STEP = np.zeros(256, dtype=np.int64)
_DEPTH_STEP[[ord("["), ord("{")]] = 1
_DEPTH_STEP[[ord("]"), ord("}")]] = -1
_CHUNK = 1 << 22


def nested_too_deep(data: bytes) -> bool:
    """Whether JSON text nests arrays and objects deeper than `MAX_NESTING`,
    found without parsing it (strings removed, then a running count of
    brackets, a chunk at a time)."""
    bare = np.frombuffer(_JSON_STRING.sub(b"", data), dtype=np.uint8)
    depth = 0
    for start in range(0, len(bare), _CHUNK):
        levels = depth + np.cumsum(_DEPTH_STEP[bare[start : start + _CHUNK]])
        if levels.max() > MAX_NESTING:
            return True
        depth = int(levels[-1])
    return False


def too_deep(what: str) -> str:
    """The refusal of a file nested deeper than `MAX_NESTING`."""
    return f"{what} nested more than {MAX_NESTING} levels deep; ccm reads no deeper"


def parse_json(data: bytes, *, file: str, what: str = "JSON"):
    """The JSON value of ``data`` (UTF-8, a byte order mark allowed)."""
    try:
        return _decode(data, file=file)
    except _NotJson as exc:
        raise InputError(f"not valid {what}: {exc}", file=file) from None


class _NotJson(ValueError):
    pass


def _decode(data: bytes, *, file: str):
    """The JSON value of ``data``; `_NotJson` if it is not JSON, an InputError
    if it nests too deep."""
    if nested_too_deep(data):
        raise InputError(too_deep("JSON arrays and objects"), file=file)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _NotJson(str(exc)) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _NotJson(str(exc)) from None
    except RecursionError:  # not reached after the check above; kept as the last guard
        raise InputError(too_deep("JSON arrays and objects"), file=file) from None
    except ValueError as exc:  # an integer too long for Python to convert
        raise _NotJson(str(exc)) from None


class Source:
    """A file to import, read once.

    Attributes
    ----------
    path : Path, as given
    file : str, the name errors give
    data : bytes, its content
    """

    def __init__(self, path):
        self.path = Path(path)
        self.file = os.fsdecode(path)
        self.data = read_file(self.path, file=self.file)
        self._json = None
        self._json_error: str | None = None
        self._parsed = False

    def starts_with(self, prefix: bytes) -> bool:
        """Whether the content starts with ``prefix`` (after a byte order mark
        and whitespace)."""
        start = len(codecs.BOM_UTF8) if self.data.startswith(codecs.BOM_UTF8) else 0
        first = _CONTENT.search(self.data, start)
        return first is not None and self.data.startswith(prefix, first.start())

    def text(self, what: str) -> str:
        """The content as UTF-8 text (a byte order mark allowed)."""
        try:
            return self.data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise InputError(f"not {what}: {exc}", file=self.file) from None

    def _parse(self) -> None:
        # A file nested too deep is an error here, for the detectors too.
        if not self._parsed:
            try:
                self._json = _decode(self.data, file=self.file)
            except _NotJson as exc:
                self._json_error = str(exc)
            self._parsed = True

    def json(self, what: str = "JSON"):
        """The content's JSON value; an error saying it is not valid ``what``."""
        self._parse()
        if self._json_error is not None:
            raise InputError(f"not valid {what}: {self._json_error}", file=self.file)
        return self._json

    def json_object(self) -> dict | None:
        """For detectors: the content's JSON object, or None when the content is
        not a JSON object."""
        if not self.starts_with(b"{"):
            return None
        self._parse()
        ok = self._json_error is None and isinstance(self._json, dict)
        return self._json if ok else None
