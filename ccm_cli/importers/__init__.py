"""Importers: rigs and animations from engines, as ccm files (the README's Formats, §6).

Each source format is a module of this package defining ``IMPORTER``, an
`Importer`: its name, its file extensions, a detector that looks at the
file's content and the function that imports it (trimesh's
``exchange/load.py`` maps file types to loaders the same way). `IMPORTERS`
lists those modules, so a new format is one module and one line there.
`import_file` reads the source once (`Source`), asks every detector, and falls
back on the extension only when no content matched; an unknown file is an
error naming the formats ccm imports. A format that is recognised but not
imported yet (``load`` None) is refused by its name.

An import returns an `ImportResult`: a rig dict, one anim dict per animation
and the warnings about what ccm cannot represent. `write_result` validates
them with `ccm_cli.formats` and writes them atomically; nothing here prints.
"""

from __future__ import annotations

import functools
import importlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli import files
from ccm_cli.errors import InputError, UsageError
from ccm_cli.importers.mesh import clean, file_stem
from ccm_cli.importers.source import Source

#: The importer modules, each defining ``IMPORTER``; detectors are asked in this order.
IMPORTERS = (
    "ccm_cli.importers.gltf",
    "ccm_cli.importers.glb",
    "ccm_cli.importers.godot",
    "ccm_cli.importers.dragonbones",
    "ccm_cli.importers.spine",
)


@dataclass
class ImportResult:
    """What an import produced.

    Attributes
    ----------
    name : str
        The rig's name (and the stem of the files written).
    rig : dict
        A ccm-rig document.
    animations : dict
        Animation file stem -> ccm-anim document, in the source's order.
    warnings : list of str
        One line each, for what ccm cannot represent.
    """

    name: str
    rig: dict
    animations: dict[str, dict] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Importer:
    """One source format.

    Attributes
    ----------
    name : str
        As messages say it: ``"glTF 2.0 binary"``.
    extensions : tuple of str
        How the file names end, lower case: ``(".glb",)``, ``("_ske.json",)``.
    detect : (Source) -> bool
        Whether the file's content is in this format (its extension aside).
    load : (Source, *, animation, fps) -> ImportResult, or None
        The import; None for a format recognised only to be refused by name.
    takes_armature : bool
        Whether the format holds several armatures, one chosen by ``armature``
        (then ``load`` takes that keyword too).
    """

    name: str
    extensions: tuple[str, ...]
    detect: Callable[[Source], bool]
    load: Callable[..., ImportResult] | None = None
    takes_armature: bool = False

    def describe(self) -> str:
        """``glTF 2.0 binary (.glb)``."""
        return f"{self.name} ({', '.join(self.extensions)})"


class FormatError(InputError):
    """The source is not in a format ccm imports (unknown, or not supported yet)."""


@functools.cache
def importers() -> tuple[Importer, ...]:
    """The registered importers, in `IMPORTERS` order (modules imported on first use)."""
    return tuple(importlib.import_module(name).IMPORTER for name in IMPORTERS)


def supported() -> str:
    """The formats ccm imports, for messages."""
    return ", ".join(imp.describe() for imp in importers() if imp.load is not None)


def detect(source: Source) -> Importer:
    """The importer for ``source``: by its content, else by its extension."""
    for imp in importers():
        if imp.detect(source):
            if imp.load is None:
                raise FormatError(
                    f"{imp.name} is not supported yet; ccm imports {supported()}",
                    file=source.file,
                )
            return imp
    # Content that no detector knows, in a file whose extension names a format,
    # is left to that importer, which says what is wrong with it ("not valid
    # glTF JSON", "no [gd_scene] header") better than a list of formats would.
    name = source.path.name.lower()
    for imp in importers():
        if imp.load is not None and name.endswith(imp.extensions):
            return imp
    raise FormatError(f"unknown file format; ccm imports {supported()}", file=source.file)


def import_file(
    source,
    *,
    animation: str | None = None,
    fps: float | None = None,
    armature: str | None = None,
) -> ImportResult:
    """Read ``source`` and convert it; ``animation`` keeps only that one
    (by its source name or its file stem), ``fps`` sets the frame rate,
    ``armature`` picks one of a DragonBones file's armatures."""
    if fps is not None and not fps > 0:
        raise UsageError(f"--fps must be positive, got {fps}")
    src = Source(source)
    imp = detect(src)
    options = {}
    if armature is not None:
        if not imp.takes_armature:
            raise UsageError(f"--armature: {imp.name} files have no armatures to choose from")
        options["armature"] = armature
    try:
        return imp.load(src, animation=animation, fps=fps, **options)
    except (
        KeyError,
        IndexError,
        TypeError,
        ValueError,
        AttributeError,
        np.linalg.LinAlgError,
    ) as exc:
        # A reference or a value of the wrong kind somewhere deep in the file.
        raise InputError(
            f"malformed {imp.name}: {type(exc).__name__}: {exc}", file=src.file
        ) from None


def select_animation(names: list[str], wanted: str | None, *, file: str) -> list[str]:
    """The source animation names to convert: all, or the one asked for."""
    if wanted is None:
        return names
    for name in names:
        if wanted in (name, file_stem(name)):
            return [name]
    known = ", ".join(names) if names else "none"
    raise UsageError(f"{file}: no animation named {wanted!r} (the file has: {known})")


def key(t: float, value, curve="linear") -> dict:
    """One ccm key, numbers cleaned; ``curve`` omitted when linear."""
    if isinstance(value, list | tuple):
        value = [clean(v) for v in value]
    else:
        value = clean(value)
    out = {"t": clean(t), "value": value}
    if curve != "linear":
        out["curve"] = curve if isinstance(curve, str) else [clean(c) for c in curve]
    return out


def _flat(value) -> bool:
    if isinstance(value, list | tuple):
        return len(value) <= 8 and all(not isinstance(x, dict | list | tuple) for x in value)
    return not isinstance(value, dict)


def dumps(doc: dict) -> str:
    """JSON with two-space indentation but short numeric arrays on one line,
    so a mesh reads as one vertex per line."""

    def enc(v, depth):
        pad = "  " * (depth + 1)
        end = "  " * depth
        if isinstance(v, dict):
            if not v:
                return "{}"
            items = [f"{pad}{json.dumps(k)}: {enc(x, depth + 1)}" for k, x in v.items()]
            return "{\n" + ",\n".join(items) + "\n" + end + "}"
        if isinstance(v, list | tuple):
            if not v:
                return "[]"
            flat = all(not isinstance(x, dict | list | tuple) for x in v)
            if flat and len(v) <= 8:
                return "[" + ", ".join(enc(x, depth + 1) for x in v) + "]"
            small = all(isinstance(x, dict) and all(_flat(y) for y in x.values()) for x in v)
            if small:
                items = [pad + json.dumps(x, separators=(", ", ": ")) for x in v]
            else:
                items = [pad + enc(x, depth + 1) for x in v]
            return "[\n" + ",\n".join(items) + "\n" + end + "]"
        return json.dumps(v, allow_nan=False)

    return enc(doc, 0) + "\n"


def validate(result: ImportResult) -> None:
    """Check the documents with `ccm_cli.formats` (when it is there)."""
    try:
        from ccm_cli.formats import parse_anim, parse_rig
    except ImportError:  # pragma: no cover - the formats module is being written
        return
    rig = parse_rig(result.rig, file=f"{result.name}.rig.json")
    for stem, anim in result.animations.items():
        parse_anim(anim, file=f"{result.name}.{stem}.anim.json", rig=rig)


def write_result(result: ImportResult, out_dir, *, source=None) -> list[Path]:
    """Validate, then write ``DIR/<name>.rig.json`` and ``DIR/<name>.<anim>.anim.json``.

    Nothing is written unless every document is valid; the source is never
    overwritten. Returns the paths written.
    """
    validate(result)
    out = Path(out_dir)
    targets = [(out / f"{result.name}.rig.json", result.rig)]
    targets += [
        (out / f"{result.name}.{stem}.anim.json", doc) for stem, doc in result.animations.items()
    ]
    if source is not None:
        src = Path(source).resolve()
        for path, _ in targets:
            if path.resolve() == src:
                raise UsageError(f"{path}: would overwrite the source file")
    texts = [(path, dumps(doc)) for path, doc in targets]
    files.make_folder(out)
    for path, text in texts:
        # A temporary beside the target, renamed into place, with the user's umask.
        files.atomic_write(path, text.encode("utf-8"))
    return [path for path, _ in texts]
