"""glTF 2.0 binary (``.glb``): the container of glTF 2.0 §4.4, a 12-byte
header (magic ``glTF``, version 2, length), a JSON chunk and an optional BIN
chunk that buffer 0 may use. The content is then glTF; `ccm_cli.importers.gltf`
reads it."""

from __future__ import annotations

import struct

from ccm_cli.errors import InputError
from ccm_cli.importers import Importer, ImportResult, gltf
from ccm_cli.importers.source import Source, parse_json

MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942


def detect(source: Source) -> bool:
    return source.data[:4] == MAGIC


def chunks(source: Source) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the BIN chunk (None if there is none)."""
    raw, file = source.data, source.file
    if raw[:4] != MAGIC:
        raise InputError("not a .glb file (it does not start with 'glTF')", file=file)
    if len(raw) < 20:
        raise InputError("truncated .glb header", file=file)
    _, version, length = struct.unpack_from("<4sII", raw, 0)
    if version != 2:
        raise InputError(f"GLB container version {version}, expected 2", file=file)
    pos, text, binary = 12, None, None
    while pos + 8 <= min(length, len(raw)):
        size, kind = struct.unpack_from("<II", raw, pos)
        chunk = raw[pos + 8 : pos + 8 + size]
        if len(chunk) != size:
            raise InputError("truncated .glb chunk", file=file)
        if kind == _JSON_CHUNK and text is None:
            text = chunk
        elif kind == _BIN_CHUNK and binary is None:
            binary = chunk
        pos += 8 + size
    if text is None:
        raise InputError(".glb without a JSON chunk", file=file)
    return text, binary


def import_glb(source: Source, *, animation=None, fps=None) -> ImportResult:
    """Import a ``.glb`` file: its JSON chunk as glTF, its BIN chunk as buffer 0."""
    text, binary = chunks(source)
    doc = parse_json(text, file=source.file, what="glTF JSON")
    return gltf.import_document(gltf.Document(source, doc, bin_chunk=binary), animation, fps)


IMPORTER = Importer("glTF 2.0 binary", (".glb",), detect, import_glb)
