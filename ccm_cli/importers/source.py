"""The file being imported, as every importer sees it: read once, as a regular
file within the size limit (``CCM_MAX_FILE_MB``, `ccm_cli.limits`), so that a
FIFO or a device is a clear error rather than a hang, with its JSON (when it
is JSON) parsed once, for the detectors and the importer alike."""

from __future__ import annotations

import codecs
import json
import os
import re
import stat
from pathlib import Path

from ccm_cli import files, limits
from ccm_cli.errors import InputError

_CONTENT = re.compile(rb"[^ \t\r\n]")


def limit_bytes() -> int:
    """The size limit in force for one file read by an import, in bytes."""
    return int(limits.FILE_MB.value() * 1e6)


def read_file(path, *, file: str) -> bytes:
    """The bytes of the regular file ``path``, refused over the size limit
    (before it is read) and when it is a FIFO, a device or a socket."""
    limit = limit_bytes()
    try:
        info = os.stat(path)
    except OSError:
        info = None  # read_regular says why
    if info is not None and stat.S_ISREG(info.st_mode) and info.st_size > limit:
        shown = f"{info.st_size / 1e6:.4g} MB"
        raise InputError("file of " + limits.FILE_MB.message(None, shown=shown), file=file)
    return files.read_regular(path, limit=limit)


def parse_json(data: bytes, *, file: str, what: str = "JSON"):
    """The JSON value of ``data`` (UTF-8, a byte order mark allowed)."""
    try:
        return _decode(data)
    except _NotJson as exc:
        raise InputError(f"not valid {what}: {exc}", file=file) from None


class _NotJson(ValueError):
    pass


def _decode(data: bytes):
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _NotJson(str(exc)) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _NotJson(str(exc)) from None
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

    def json(self, what: str = "JSON"):
        """The content's JSON value; an error saying it is not valid ``what``."""
        if not self._parsed:
            try:
                self._json = _decode(self.data)
            except _NotJson as exc:
                self._json_error = str(exc)
            self._parsed = True
        if self._json_error is not None:
            raise InputError(f"not valid {what}: {self._json_error}", file=self.file)
        return self._json

    def json_object(self) -> dict | None:
        """For detectors: the content's JSON object, or None when the content is
        not a JSON object."""
        if not self.starts_with(b"{"):
            return None
        try:
            value = self.json()
        except InputError:
            return None
        return value if isinstance(value, dict) else None
