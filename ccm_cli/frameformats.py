"""The registry of output formats (``--format``), as trimesh keeps its
exporters: each format says how its files are named, whether it needs the
animation's view box, how a frame is encoded and how `ccm check` compares two
versions of a file. A new format is one entry here (and, where it needs one,
its encoder and comparator in their modules).

Encoders and comparators are named as ``"module:function"`` and imported on
first use, so that listing the formats (``ccm --help``, ``ccm check``) loads
neither matplotlib nor the engine.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class FrameFormat:
    """One output format.

    Attributes
    ----------
    name : str, as given to ``--format``
    ext : str, the file extension (no dot)
    per_frame : bool, one file per frame (``frame_NNNNN.<ext>``, written in the
        drawing pass) rather than one file per run (``vertices.npy``, written
        while the frames are checked)
    drawn : bool, drawn in the view box of the whole animation, so a run that
        writes it checks every frame first
    encode : str, ``"module:function"`` with ``function(writer, frame, positions,
        segments) -> bytes`` (`parallel.FrameWriter` is ``writer``); per-frame
        formats only
    compare : str, ``"module:function"`` with ``function(baseline: bytes,
        output: bytes, tolerance, **where) -> check.compare.Comparison``, where
        ``where`` is what the file's name tells (``first_frame`` of a
        ``vertices_AAAAA-BBBBB.npy`` shard)
    help : str, one line for ``--help``
    """

    name: str
    ext: str
    per_frame: bool
    drawn: bool
    encode: str | None
    compare: str
    help: str

    def encoder(self):
        return _resolve(self.encode)

    def comparator(self):
        return _resolve(self.compare)


def _resolve(ref: str):
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


#: Name -> format, in the order files of one frame are written.
FORMATS: dict[str, FrameFormat] = {}


def register(fmt: FrameFormat) -> FrameFormat:
    FORMATS[fmt.name] = fmt
    return fmt


register(
    FrameFormat(
        "svg",
        "svg",
        per_frame=True,
        drawn=True,
        encode="ccm_cli.parallel:encode_svg",
        compare="ccm_cli.check.compare:compare_svg",
        help="an SVG drawing per frame",
    )
)
register(
    FrameFormat(
        "png",
        "png",
        per_frame=True,
        drawn=True,
        encode="ccm_cli.parallel:encode_png",
        compare="ccm_cli.check.compare:compare_png",
        help="a PNG picture per frame",
    )
)
register(
    FrameFormat(
        "csv",
        "csv",
        per_frame=True,
        drawn=False,
        encode="ccm_cli.parallel:encode_csv",
        compare="ccm_cli.check.compare:compare_vertex_csv",
        help="a vertex CSV per frame (part,vertex,x,y)",
    )
)
register(
    FrameFormat(
        "npy",
        "npy",
        per_frame=False,
        drawn=False,
        encode=None,
        compare="ccm_cli.check.compare:compare_npy",
        help="one vertices.npy array (frames, vertices, 2) per method",
    )
)


def names() -> tuple[str, ...]:
    return tuple(FORMATS)


def by_extension(ext: str) -> FrameFormat | None:
    """The format whose files end in ``.ext``, if any."""
    for fmt in FORMATS.values():
        if fmt.ext == ext:
            return fmt
    return None
