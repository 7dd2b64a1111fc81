"""SVG and PNG frames of a deformed rig.

A frame shows every part's outline (filled, by its ``triangles`` when it has
them, and stroked), the bones as head-to-tail segments with a dot at the head,
and the outline vertices by role (`layout.CLUSTER` filled squares, `layout.FREE`
hollow circles, `layout.RIGID` small dots; interior vertices are not marked).
Rig coordinates are y-up; both outputs map a method's view box (SPEC §5: one
box for every frame of a method) into the image with one uniform scale, the box
centred, so the SVG and the PNG show the same picture at the same place.

The SVG is written as text, coordinates in pixels (``viewBox="0 0 W H"``, y
down) with ``%.3f``, so ``ccm check`` can compare its geometry numerically. The
PNG is drawn by matplotlib's Agg into one figure per renderer whose artists are
built once and only get new data per frame; it is drawn under matplotlib's
built-in default style (never the user's matplotlibrc) and encoded here
(`encode_png`) without metadata, so equal inputs give equal bytes. A frame
costs ~5 ms at 512 px: the figure's artists are drawn by the renderer calls
their own draw methods end in, with what does not change between frames
worked out once (`_direct_draw`), and the title's glyphs are cached
(`_Title`); tests/test_render.py checks that the pixels are those of
``FigureCanvasAgg.draw`` on the same figure.

Sizes (stroke widths, markers, the title's font) are in pixels for a 512 px
image and scale with the image (down to `MIN_STYLE_SIZE`). `_FrameArtists`
draws one frame into any matplotlib figure or axes through a given transform,
which is what a side-by-side grid or an overlay of several methods needs.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path as FilePath
from xml.sax.saxutils import escape

import matplotlib
import numpy as np
from matplotlib import ft2font
from matplotlib.artist import Artist
from matplotlib.backends import backend_agg as _agg
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.path import Path
from matplotlib.transforms import Affine2D, IdentityTransform, Transform

from .layout import CLUSTER, FREE, RIGID, PartLayout

__all__ = ["STYLE", "FrameRenderer", "Style", "view_box"]

#: Image size the style's pixel sizes are given for.
REFERENCE_SIZE = 512
#: Below this image size the style stops shrinking, so thin lines stay visible.
MIN_STYLE_SIZE = 256
#: Agg resolution; sizes are converted from pixels to points through it.
DPI = 100
#: Decimals of SVG coordinates (pixels).
SVG_DECIMALS = 3
#: zlib level of PNG frames (3: ~1.5 ms less per 512 px frame than 6, ~15% larger).
PNG_COMPRESSION = 3
#: A view box side never falls below this fraction of its larger side.
MIN_ASPECT = 1e-3


@dataclass(frozen=True)
class Style:
    """Colours and sizes of a frame; sizes in pixels of a `REFERENCE_SIZE` image."""

    background: str = "#ffffff"
    fills: tuple[str, ...] = (
        "#d6e4f0",
        "#f3dfc8",
        "#d8ebd2",
        "#e6dbef",
        "#efe8c4",
        "#f1d4da",
        "#d2eaea",
        "#e4ddd3",
    )
    outline: str = "#34495e"
    outline_width: float = 1.5
    bone: str = "#7b5e3b"
    bone_width: float = 1.25
    bone_head: float = 5.0  # diameter
    cluster: str = "#d62728"
    cluster_side: float = 6.0
    free: str = "#1f77b4"
    free_diameter: float = 6.0
    free_width: float = 1.1
    rigid: str = "#34495e"
    rigid_diameter: float = 2.5
    text: str = "#222222"
    font_size: float = 12.0
    text_pad: float = 6.0

    def scaled(self, factor: float) -> Style:
        """The same style with every size multiplied by ``factor``."""
        sizes = (
            "outline_width bone_width bone_head cluster_side free_diameter free_width "
            "rigid_diameter font_size text_pad"
        ).split()
        return replace(self, **{name: getattr(self, name) * factor for name in sizes})


STYLE = Style()


def view_box(
    points_min: np.ndarray, points_max: np.ndarray, *, margin: float = 0.05
) -> tuple[float, float, float, float]:
    """The view box of a frame sequence.

    Parameters
    ----------
    points_min, points_max : (..., 2) float
        Lower and upper bounds of everything drawn (vertices and bone segments),
        e.g. one row per frame; they are reduced over all leading axes.
    margin : float
        Padding on every side, as a fraction of the larger side.

    Returns
    -------
    (xmin, ymin, xmax, ymax) : floats
        Never zero-size: a single point gets a unit box, and neither side falls
        below `MIN_ASPECT` of the larger one.
    """
    lo = np.min(np.asarray(points_min, dtype=np.float64).reshape(-1, 2), axis=0)
    hi = np.max(np.asarray(points_max, dtype=np.float64).reshape(-1, 2), axis=0)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"view box bounds must be finite, got {lo} .. {hi}")
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return _padded(lo, hi, margin)


def _padded(lo: np.ndarray, hi: np.ndarray, margin: float) -> tuple[float, float, float, float]:
    extent = hi - lo
    larger = float(extent.max())
    if not larger > 0.0:
        larger = 1.0
        extent = np.ones(2)
    centre = (lo + hi) / 2.0
    half = np.maximum(extent / 2.0 + margin * larger, MIN_ASPECT * larger / 2.0)
    return (
        float(centre[0] - half[0]),
        float(centre[1] - half[1]),
        float(centre[0] + half[0]),
        float(centre[1] + half[1]),
    )


def image_size(view: Sequence[float], size: int) -> tuple[int, int]:
    """``(width, height)`` in pixels: the longer side ``size``, the other by aspect."""
    width, height = view[2] - view[0], view[3] - view[1]
    short = int(np.floor(size * min(width, height) / max(width, height) + 0.5))
    short = max(1, short)
    return (size, short) if width >= height else (short, size)


def frame_box(view: Sequence[float], width: int, height: int) -> tuple[float, float, float, float]:
    """The view box widened on one axis to the image's aspect ratio, centred.

    Mapping this box onto the ``width x height`` image uses one scale on both
    axes, so the rig is never stretched by the rounding of the image size.
    """
    xmin, ymin, xmax, ymax = (float(v) for v in view)
    scale = min(width / (xmax - xmin), height / (ymax - ymin))  # pixels per rig unit
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    hx, hy = width / scale / 2.0, height / scale / 2.0
    return (cx - hx, cy - hy, cx + hx, cy + hy)


def _checked_view(view: Sequence[float]) -> tuple[float, float, float, float]:
    v = np.asarray(view, dtype=np.float64)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ValueError(f"view must be 4 finite numbers (xmin, ymin, xmax, ymax), got {view!r}")
    lo, hi = np.minimum(v[:2], v[2:]), np.maximum(v[:2], v[2:])
    if np.all(hi - lo >= MIN_ASPECT * (hi - lo).max()) and (hi - lo).max() > 0:
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return _padded(lo, hi, 0.0)


# ---------------------------------------------------------------------------
# Per-frame geometry shared by both outputs


class _Geometry:
    """Index arrays into the flat vertex array, computed once per rig."""

    def __init__(self, parts: Sequence[PartLayout], kinds: np.ndarray):
        self.parts = tuple(parts)
        kinds = np.asarray(kinds)
        outline = np.zeros(len(kinds), dtype=bool)
        for part in self.parts:
            outline[part.outline] = True
        self.rigid = np.flatnonzero(outline & (kinds == RIGID))
        self.free = np.flatnonzero(outline & (kinds == FREE))
        self.cluster = np.flatnonzero(outline & (kinds == CLUSTER))
        self.rings = [np.arange(p.outline.start, p.outline.stop) for p in self.parts]
        self.ring_bounds = [(p.outline.start, p.outline.stop) for p in self.parts]
        self.triangles = [
            None if len(p.triangles) == 0 else np.asarray(p.triangles, dtype=np.int64) + p.start
            for p in self.parts
        ]

    def oriented_triangles(self, vertices: np.ndarray, i: int) -> np.ndarray:
        """Part ``i``'s triangles, each turned counter-clockwise at ``vertices``.

        Filled as one path under the non-zero rule, consistently oriented
        triangles give their union with no seams between neighbours, and a
        triangle that the deformation turned over is still filled.
        """
        tri = self.triangles[i]
        a, b, c = vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]]
        cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            c[:, 0] - a[:, 0]
        )
        flip = cross < 0
        out = tri.copy()
        out[flip, 1], out[flip, 2] = tri[flip, 2], tri[flip, 1]
        return out


def _ring_path(points: np.ndarray) -> Path:
    if len(points) == 0:
        return Path(np.zeros((0, 2)))
    verts = np.concatenate([points, points[:1]])
    codes = np.full(len(verts), Path.LINETO, dtype=Path.code_type)
    codes[0], codes[-1] = Path.MOVETO, Path.CLOSEPOLY
    return Path(verts, codes)


_TRIANGLE_CODES = np.array([Path.MOVETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY], Path.code_type)


def _triangles_path(vertices: np.ndarray, triangles: np.ndarray) -> Path:
    verts = vertices[triangles[:, [0, 1, 2, 0]]].reshape(-1, 2)
    return Path(verts, np.tile(_TRIANGLE_CODES, len(triangles)))


def _segments_path(bones: np.ndarray) -> Path:
    verts = bones.reshape(-1, 2)
    codes = np.tile(np.array([Path.MOVETO, Path.LINETO], Path.code_type), len(bones))
    return Path(verts, codes)


# ---------------------------------------------------------------------------
# PNG: matplotlib artists, built once, updated per frame

# rcParams that do not change how anything is drawn and must not be touched.
_RC_SKIP = (
    "backend",
    "backend_fallback",
    "interactive",
    "toolbar",
    "timezone",
    "date.epoch",
    "docstring.hardcopy",
    "figure.max_open_warning",
    "figure.raise_window",
    "savefig.directory",
    "tk.",
    "webagg.",
)
#: matplotlib's built-in defaults (not the user's matplotlibrc) plus ours.
_RC = {k: v for k, v in matplotlib.rcParamsDefault.items() if not k.startswith(_RC_SKIP)}
_RC.update({"path.simplify": False, "path.snap": False, "text.usetex": False})


@contextmanager
def _default_rc():
    """matplotlib's built-in defaults plus ours (`_RC`) while drawing, the
    user's settings restored after.

    `matplotlib.rc_context` validates every value on the way in and copies
    every setting through the validating mapping interface, ~1 ms a frame. The
    values of `_RC` were validated when matplotlib built its defaults, and
    `RcParams` is a dict underneath, so they are written and restored the way
    rc_context itself restores settings (``dict.update``), in ~0.05 ms.
    """
    params = matplotlib.rcParams
    if not isinstance(params, dict):  # pragma: no cover - not matplotlib >= 3.7
        with matplotlib.rc_context(_RC):
            yield
        return
    saved = dict(dict.items(params))
    del saved["backend"]  # as rc_context: a backend resolved meanwhile stays
    dict.update(params, _RC)
    try:
        yield
    finally:
        dict.update(params, saved)


_FONT = FilePath(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
_SQUARE = Path.unit_rectangle().transformed(Affine2D().translate(-0.5, -0.5))
_CIRCLE = Path.unit_circle()


def _points(pixels: float, dpi: float) -> float:
    return pixels * 72.0 / dpi


class _FrameArtists:
    """The artists of one frame, in rig coordinates, in a figure or an axes.

    Parameters
    ----------
    container : Figure or Axes
        Receives the artists (``add_artist``).
    geometry : _Geometry
    transform : Transform
        Rig coordinates to display pixels.
    style : Style
        Already scaled to the panel's size.
    dpi : float
        The figure's resolution (sizes are converted from pixels to points).
    """

    def __init__(self, container, geometry: _Geometry, transform: Transform, style: Style, dpi):
        self.geometry = geometry
        n_parts = len(geometry.parts)
        fills = [style.fills[i % len(style.fills)] for i in range(n_parts)]
        empty = [Path(np.zeros((0, 2)))] * n_parts

        def paths(**kwargs) -> PathCollection:
            return PathCollection(empty, transform=transform, snap=False, **kwargs)

        def markers(path: Path, scale_px: float, **kwargs) -> PathCollection:
            return PathCollection(
                [path],
                sizes=[_points(scale_px, dpi) ** 2],
                offsets=np.zeros((0, 2)),
                offset_transform=transform,
                transform=IdentityTransform(),
                snap=False,
                **kwargs,
            )

        self.fill = paths(facecolors=fills, edgecolors="none", linewidths=0.0)
        self.outline = paths(
            facecolors="none",
            edgecolors=style.outline,
            linewidths=_points(style.outline_width, dpi),
            joinstyle="round",
        )
        self.bones = paths(
            facecolors="none",
            edgecolors=style.bone,
            linewidths=_points(style.bone_width, dpi),
            capstyle="round",
        )
        self.bone_heads = markers(
            _CIRCLE, style.bone_head / 2, facecolors=style.bone, edgecolors="none"
        )
        self.rigid = markers(
            _CIRCLE, style.rigid_diameter / 2, facecolors=style.rigid, edgecolors="none"
        )
        # The circle's stroke is centred on its radius: the outer diameter is as styled.
        self.free = markers(
            _CIRCLE,
            (style.free_diameter - style.free_width) / 2,
            facecolors=style.background,
            edgecolors=style.free,
            linewidths=_points(style.free_width, dpi),
        )
        self.cluster = markers(
            _SQUARE, style.cluster_side, facecolors=style.cluster, edgecolors="none"
        )
        self.artists: list[Artist] = [
            self.fill,
            self.outline,
            self.bones,
            self.bone_heads,
            self.rigid,
            self.free,
            self.cluster,
        ]
        for zorder, artist in enumerate(self.artists, start=1):
            artist.set_zorder(zorder)
            container.add_artist(artist)

    def update(self, vertices: np.ndarray, bones: np.ndarray) -> None:
        g = self.geometry
        fills, rings = [], []
        for i, ring in enumerate(g.rings):
            outline = _ring_path(vertices[ring])
            rings.append(outline)
            if g.triangles[i] is None:
                fills.append(outline)
            else:
                fills.append(_triangles_path(vertices, g.oriented_triangles(vertices, i)))
        self.fill.set_paths(fills)
        self.outline.set_paths(rings)
        self.bones.set_paths([_segments_path(bones)])
        self.bone_heads.set_offsets(bones[:, 0])
        self.rigid.set_offsets(vertices[g.rigid])
        self.free.set_offsets(vertices[g.free])
        self.cluster.set_offsets(vertices[g.cluster])

    def drawer(self, renderer):
        """A function drawing the artists' current data into ``renderer``
        in z-order, as their own ``draw`` methods do, with what does not change
        between frames (colours, widths, marker transforms, the choice of
        renderer call) worked out once, here."""
        calls = [_direct_draw(artist, renderer) for artist in self.artists]

        def draw() -> None:
            for call in calls:
                call()

        return draw


class _PlainPath:
    """The four attributes of a `Path` that Agg reads, as plain attributes.

    draw_path_collection reads them again for every offset (~0.15 ms for the
    few hundred rigid-vertex dots of a frame through Path's properties)."""

    __slots__ = ("vertices", "codes", "should_simplify", "simplify_threshold")

    def __init__(self, path: Path):
        self.vertices, self.codes = path.vertices, path.codes
        self.should_simplify = path.should_simplify
        self.simplify_threshold = path.simplify_threshold


def _direct_draw(collection: PathCollection, renderer):
    """A function drawing ``collection``'s current paths and offsets into
    ``renderer`` by the very call `Collection.draw` ends in.

    Collection.draw works out the same things on every call: the marker
    transforms from the sizes, whether one marker path can be stamped
    (``draw_markers``, which bounds a Bézier circle in Python, ~0.4 ms), and
    for ``draw_path_collection`` a trial call on no paths to learn whether the
    renderer takes hatch colours. Here that is done once. This covers the
    collections `_FrameArtists` makes (affine transforms, no clipping, hatch,
    sketch or path effects); any other falls back to its own draw.
    """
    c = collection
    figure = c.get_figure(root=True)
    plain = (
        c.get_transform().is_affine
        and c.get_offset_transform().is_affine
        and c.get_clip_box() is None
        and c.get_clip_path() is None
        and c.get_hatch() is None
        and c.get_sketch_params() is None
        and not c.get_path_effects()
        and c.get_array() is None
        and not c.have_units()
    )
    if not plain:  # pragma: no cover - not made by _FrameArtists
        return lambda: c.draw(renderer)
    if isinstance(c, PathCollection):
        c.set_sizes(c.get_sizes(), figure.dpi)  # as _CollectionWithSizes.draw does
    transform = c.get_transform()
    offset_trf = c.get_offset_transform()
    transforms = c.get_transforms()
    facecolors, edgecolors = c.get_facecolor(), c.get_edgecolor()
    linewidths, linestyles = c.get_linewidth(), c.get_linestyle()
    antialiaseds, urls = c.get_antialiased(), c.get_urls()
    snap, joinstyle, capstyle = c.get_snap(), c.get_joinstyle(), c.get_capstyle()

    def new_gc():
        gc = renderer.new_gc()
        gc.set_clip_rectangle(None)
        gc.set_clip_path(None)
        gc.set_snap(snap)
        if joinstyle:
            gc.set_joinstyle(joinstyle)
        if capstyle:
            gc.set_capstyle(capstyle)
        return gc

    paths = c.get_paths()
    single = (
        len(paths) == 1
        and len(transforms) <= 1
        and len(facecolors) == 1
        and len(edgecolors) == 1
        and len(linewidths) == 1
        and all(dashes[1] is None for dashes in linestyles)
        and len(antialiaseds) == 1
        and len(urls) == 1
    )
    if single:
        marker = paths[0]
        combined = Affine2D(transforms[0]) + transform if len(transforms) else transform
        extents = marker.get_extents(combined)
        single = extents.width < figure.bbox.width and extents.height < figure.bbox.height
    if single:
        combined = combined.frozen()
        face = tuple(facecolors[0])

        def draw_markers():
            offsets = c.get_offsets()
            if len(offsets) == 0:
                return
            gc = new_gc()
            gc.set_foreground(tuple(edgecolors[0]), isRGBA=True)
            gc.set_linewidth(linewidths[0])
            gc.set_dashes(*linestyles[0])
            gc.set_antialiased(antialiaseds[0])
            gc.set_url(urls[0])
            renderer.draw_markers(gc, marker, combined, Path(offsets), offset_trf, face)
            gc.restore()

        return draw_markers

    master = transform.frozen()
    style = (facecolors, edgecolors, linewidths, linestyles, antialiaseds, urls, "screen")
    hatch = {"hatchcolors": c.get_hatchcolor()}
    gc = new_gc()
    try:
        none = np.zeros((0, 2))
        renderer.draw_path_collection(gc, master, [], transforms, none, offset_trf, *style, **hatch)
    except TypeError:  # pragma: no cover - matplotlib < 3.11
        hatch = {}
    gc.restore()

    plain = {"of": None, "paths": None}

    def draw_paths():
        offsets = c.get_offsets()
        if len(offsets) == 0:
            return
        paths = c.get_paths()
        if paths is not plain["of"]:  # set_paths gives a new list
            plain["of"], plain["paths"] = paths, [_PlainPath(path) for path in paths]
        gc = new_gc()
        renderer.draw_path_collection(
            gc, master, plain["paths"], transforms, offsets, offset_trf, *style, **hatch
        )
        gc.restore()

    return draw_paths


class _Title:
    """A one-line text whose left end of the baseline is at ``(x, y)``
    (display pixels, y up), drawn as a `matplotlib.text.Text` with
    ``horizontalalignment="left"``, ``verticalalignment="baseline"`` and an
    identity transform draws it, pixel for pixel (tests/test_render.py).

    Text.draw measures the string first, to align its box, which for this
    alignment moves nothing (~0.5 ms a frame). And Agg's draw_text has FreeType
    load, hint and render every glyph anew (~0.1 ms a glyph); here each glyph's
    bitmap is rendered once per position modulo a pixel (FreeType positions in
    1/64 pixel; a whole-pixel shift of the outline shifts the bitmap and
    nothing else) and then only composited, as draw_text composites it.
    """

    def __init__(self, x: float, y: float, font: FontProperties, colour: str):
        self.x, self.y = float(x), float(y)
        self.font = font
        self.colour = to_rgba(colour)
        self.antialiased = bool(matplotlib.rcParams["text.antialiased"])
        self._bitmaps: dict = {}
        self._layouts: dict = {}

    def draw(self, renderer, text: str) -> None:
        if not text:
            return
        gc = renderer.new_gc()
        gc.set_foreground(self.colour, isRGBA=True)
        gc.set_antialiased(self.antialiased)
        _, height = renderer.get_canvas_width_height()
        if _GLYPH_CACHE:
            self._draw_glyphs(renderer, gc, self.x, height - self.y, text)
        else:  # pragma: no cover - matplotlib < 3.11
            renderer.draw_text(gc, self.x, height - self.y, text, self.font, 0.0, ismath=False)
        gc.restore()

    def _draw_glyphs(self, renderer, gc, x: float, y: float, text: str) -> None:
        """`RendererAgg.draw_text` at angle 0 (matplotlib 3.11), bitmaps cached."""
        font = renderer._prepare_font(self.font)
        size, dpi = self.font.get_size_in_points(), renderer.dpi
        flags = _agg.get_hinting_flag()
        mode = ft2font.RenderMode.NORMAL if gc.get_antialiased() else ft2font.RenderMode.MONO
        up = renderer.height - y  # FreeType's y is upwards
        for glyph, index, dx, dy in self._layout(font, text, flags):
            # The position exactly as draw_text rounds it, in 1/64 pixel.
            fx, fy = round(0x40 * (x + dx)), round(0x40 * (up + dy))
            key = (glyph, index, fx & 63, fy & 63, flags, mode)
            cached = self._bitmaps.get(key)
            if cached is None:
                glyph.set_size(size, dpi)
                glyph._set_transform(_UNIT_MATRIX, [fx & 63, fy & 63])
                bitmap = glyph._render_glyph(index, flags, mode)
                buffer = bitmap.buffer
                if mode is ft2font.RenderMode.MONO:  # pragma: no cover - antialiased text
                    buffer *= 0xFF
                cached = self._bitmaps[key] = (buffer, bitmap.left, bitmap.top)
            buffer, left, top = cached
            left, top = left + (fx >> 6), top + (fy >> 6)
            renderer._renderer.draw_text_image(
                buffer, left, int(renderer.height) - top + buffer.shape[0], 0, gc
            )

    def _layout(self, font, text: str, flags) -> list[tuple]:
        """``(font, glyph index, x, y)`` per glyph of ``text``, as
        ``font._layout(text)`` places them.

        Shaping a string (HarfBuzz, through libraqm) costs ~0.5 ms, and every
        frame's title is a new string. Its frame number is composed instead:
        the text up to its first digit is shaped (once per digit that can
        follow), and each further digit is placed after the one before by the
        offset shaping the pair gives. Digits form no ligatures, so this is
        exact as long as they kern only pairwise; in DejaVu Sans they do not
        kern at all (tests/test_render.py compares with whole-string shaping).
        """
        head = text.rstrip("0123456789")
        digits = text[len(head) :]
        if not digits:
            return self._shaped(font, text, flags, keep=False)
        items = list(self._shaped(font, head + digits[0], flags))
        for a, b in zip(digits, digits[1:], strict=False):
            (_, _, ax, ay), (glyph, index, bx, by) = self._shaped(font, a + b, flags)
            _, _, x, y = items[-1]
            items.append((glyph, index, x + (bx - ax), y + (by - ay)))
        return items

    def _shaped(self, font, text: str, flags, *, keep: bool = True) -> list[tuple]:
        key = (text, flags)
        items = self._layouts.get(key)
        if items is None:
            items = [
                (item.ft_object, item.glyph_index, item.x, item.y)
                for item in font._layout(text, flags=flags)
            ]
            if keep:
                self._layouts[key] = items
        return items


#: FreeType's identity transform (16.16 fixed point), as draw_text builds it at angle 0.
_UNIT_MATRIX = np.array([[0x10000, 0], [0, 0x10000]])
#: Whether matplotlib draws text glyph by glyph through FreeType (3.11), so
#: that `_Title` can cache the glyphs; otherwise it calls draw_text.
_GLYPH_CACHE = all(
    hasattr(owner, name)
    for owner, name in [
        (ft2font, "RenderMode"),
        (ft2font.FT2Font, "_layout"),
        (ft2font.FT2Font, "_set_transform"),
        (ft2font.FT2Font, "_render_glyph"),
        (_agg.RendererAgg, "_prepare_font"),
        (_agg.RendererAgg, "_draw_text_glyphs_and_boxes"),
        (_agg, "get_hinting_flag"),
    ]
)


# ---------------------------------------------------------------------------
# The renderer


def _title_text(title: str | None, frame: int | None) -> str | None:
    if title is None:
        return None
    return title if frame is None else f"{title}, frame {frame}"


def _rounded(values: np.ndarray) -> np.ndarray:
    # Rounding first turns -0.0004 into -0.0, and adding 0.0 turns -0.0 into 0.0.
    return np.round(values, SVG_DECIMALS) + 0.0


def _fmt(values: np.ndarray) -> list[str]:
    fmt = f"%.{SVG_DECIMALS}f"
    return [fmt % v for v in _rounded(values).tolist()]


def _fmt_rows(template: str, values: np.ndarray) -> str:
    """``template`` (with one ``%.3f`` per column of ``values`` (k, c)) filled
    for every row and joined: one formatting call for all the numbers, which
    for a thousand vertices is a third of formatting them one at a time."""
    rounded = _rounded(values)
    return (template * len(rounded)) % tuple(rounded.ravel().tolist())


class FrameRenderer:
    """Draws frames of one rig into one view box, as SVG or PNG bytes.

    Create one per method and worker and reuse it for every frame: the PNG
    figure is built on the first `png` call and only updated afterwards.

    Parameters
    ----------
    parts : sequence of PartLayout
    kinds : (n,) int
        `layout.RIGID`, `FREE`, `CLUSTER` or `INTERIOR` per vertex.
    view : (xmin, ymin, xmax, ymax)
        Rig coordinates shown; see `view_box`.
    size : int
        The image's longer side in pixels.
    title : str, optional
        Written in the top-left corner, followed by the frame number.
    """

    def __init__(
        self,
        parts: Sequence[PartLayout],
        kinds: np.ndarray,
        view: tuple[float, float, float, float],
        *,
        size: int = 512,
        title: str | None = None,
        style: Style = STYLE,
    ):
        if int(size) < 1:
            raise ValueError(f"size must be a positive number of pixels, got {size}")
        self._args = (tuple(parts), np.asarray(kinds), tuple(view))
        self._kwargs = {"size": int(size), "title": title, "style": style}
        self.parts = tuple(parts)
        self.kinds = np.asarray(kinds)
        self.view = _checked_view(view)
        self.size = int(size)
        self.title = title
        self.width, self.height = image_size(self.view, self.size)
        self.box = frame_box(self.view, self.width, self.height)
        self.scale = self.width / (self.box[2] - self.box[0])  # pixels per rig unit
        self.style = style.scaled(max(self.size, MIN_STYLE_SIZE) / REFERENCE_SIZE)
        self._geometry = _Geometry(self.parts, self.kinds)
        self._canvas: FigureCanvasAgg | None = None

    def __reduce__(self):
        return (_rebuild, (self._args, self._kwargs))

    # -- coordinates

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """Rig coordinates ``(..., 2)`` to image pixels ``(..., 2)``, y down."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty_like(points)
        out[..., 0] = (points[..., 0] - self.box[0]) * self.scale
        out[..., 1] = (self.box[3] - points[..., 1]) * self.scale
        return out

    def _rig_to_display(self) -> Affine2D:
        # Agg's display space is pixels with y up.
        return Affine2D().translate(-self.box[0], -self.box[1]).scale(self.scale)

    # -- SVG

    def svg(self, vertices: np.ndarray, bones: np.ndarray, *, frame: int | None = None) -> bytes:
        """The frame as SVG bytes (UTF-8).

        Parameters
        ----------
        vertices : (n, 2) float
        bones : (B, 2, 2) float
            Head and tail per bone.
        """
        vertices, bones = self._checked(vertices, bones)
        g, st = self._geometry, self.style
        px = self.to_pixels(vertices)
        # Every coordinate is formatted once; paths and markers share the text.
        number = f"%.{SVG_DECIMALS}f"
        coords = _fmt_rows(f"{number}\0{number}\0", px).split("\0")[:-1]
        pairs = ("%s %s\0" * len(px) % tuple(coords)).split("\0")[:-1]
        coords = np.array(coords, dtype=object).reshape(-1, 2)
        w, h = self.width, self.height
        out = [
            '<?xml version="1.0" encoding="UTF-8"?>\n',
            f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" '
            f'viewBox="0 0 {w} {h}">\n',
            f'<rect class="background" x="0" y="0" width="{w}" height="{h}" '
            f'fill="{st.background}"/>\n',
            '<g class="fill" stroke="none" fill-rule="nonzero">\n',
        ]
        names = [escape(p.name, {'"': "&quot;"}) for p in g.parts]
        rings = ["M" + "L".join(pairs[a:b]) + "Z" for a, b in g.ring_bounds]
        for i, ring_d in enumerate(rings):
            if not ring_d[1:-1]:
                continue
            colour = st.fills[i % len(st.fills)]
            if g.triangles[i] is None:
                d = ring_d
            else:
                corners = g.oriented_triangles(vertices, i).ravel().tolist()
                d = "M%sL%sL%sZ" * (len(corners) // 3) % tuple([pairs[c] for c in corners])
            out.append(f'<path data-part="{names[i]}" fill="{colour}" d="{d}"/>\n')
        out.append(
            f'</g>\n<g class="outline" fill="none" stroke="{st.outline}" '
            f'stroke-width="{st.outline_width:.4g}" stroke-linejoin="round">\n'
        )
        for name, ring_d in zip(names, rings, strict=True):
            if ring_d[1:-1]:
                out.append(f'<path data-part="{name}" d="{ring_d}"/>\n')
        out.append(
            f'</g>\n<g class="bones" stroke="{st.bone}" stroke-width="{st.bone_width:.4g}" '
            f'stroke-linecap="round">\n'
        )
        bone_px = self.to_pixels(bones).reshape(-1, 4)
        bx = [_fmt(bone_px[:, k]) for k in range(4)]
        out.extend(
            f'<line x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}"/>\n'
            for x1, y1, x2, y2 in zip(*bx, strict=True)
        )
        out.append("</g>\n")
        heads = np.array(bx[:2], dtype=object).T
        out.append(self._svg_circles("bone-heads", heads, st.bone_head / 2, st.bone, None))
        out.append(
            self._svg_circles("rigid", coords[g.rigid], st.rigid_diameter / 2, st.rigid, None)
        )
        out.append(
            self._svg_circles(
                "free",
                coords[g.free],
                (st.free_diameter - st.free_width) / 2,
                st.background,
                st.free,
            )
        )
        half = st.cluster_side / 2
        cx, cy = _fmt(px[g.cluster, 0] - half), _fmt(px[g.cluster, 1] - half)
        side = f"{st.cluster_side:.4g}"
        out.append(f'<g class="cluster" fill="{st.cluster}" stroke="none">\n')
        out.extend(
            f'<rect x="{x}" y="{y}" width="{side}" height="{side}"/>\n'
            for x, y in zip(cx, cy, strict=True)
        )
        out.append("</g>\n")
        text = _title_text(self.title, frame)
        if text is not None:
            out.append(
                f'<text x="{st.text_pad:.4g}" y="{st.text_pad + st.font_size * 0.8:.4g}" '
                f'font-family="DejaVu Sans, Verdana, sans-serif" '
                f'font-size="{st.font_size:.4g}" fill="{st.text}">{escape(text)}</text>\n'
            )
        out.append("</svg>\n")
        return "".join(out).encode("utf-8")

    def _svg_circles(self, cls, centres: np.ndarray, radius, fill, stroke) -> str:
        """``centres`` : (k, 2) object array of formatted coordinates."""
        if stroke is None:
            paint = f'fill="{fill}" stroke="none"'
        else:
            paint = f'fill="{fill}" stroke="{stroke}" stroke-width="{self.style.free_width:.4g}"'
        circle = f'<circle cx="%s" cy="%s" r="{radius:.4g}"/>\n'
        body = circle * len(centres) % tuple(centres.ravel().tolist())
        return f'<g class="{cls}" {paint}>\n{body}</g>\n'

    # -- PNG

    def prepare(self) -> None:
        """Build the PNG figure and draw one throw-away frame (every vertex at
        the view's centre), so that the first real frame costs what every
        other does. A worker does this while the parent evaluates its first
        chunk; the bytes of later frames do not depend on it."""
        centre = ((self.view[0] + self.view[2]) / 2.0, (self.view[1] + self.view[3]) / 2.0)
        self.png(np.tile(centre, (len(self.kinds), 1)), np.zeros((0, 2, 2)), frame=0)

    def png(self, vertices: np.ndarray, bones: np.ndarray, *, frame: int | None = None) -> bytes:
        """The frame as PNG bytes (8-bit RGB, ``width x height``, no metadata).

        Parameters
        ----------
        vertices : (n, 2) float
        bones : (B, 2, 2) float
            Head and tail per bone.
        """
        return encode_png(self.rgba(vertices, bones, frame=frame)[..., :3])

    def rgba(
        self, vertices: np.ndarray, bones: np.ndarray, *, frame: int | None = None
    ) -> np.ndarray:
        """The frame as an ``(height, width, 4)`` uint8 image, opaque: the
        renderer's canvas itself, overwritten by the next frame (copy it to
        keep it)."""
        vertices, bones = self._checked(vertices, bones)
        with _default_rc():
            if self._canvas is None:
                self._build_figure()
            self._artists.update(vertices, bones)
            # What FigureCanvasAgg.draw does for this figure, without the
            # figure's bookkeeping around it: the blank figure (cleared canvas
            # and background patch, drawn once in _build_figure), then the
            # artists in z-order.
            if self._blank.ndim == 0:  # one colour: filled without reading a copy
                self._pixels.fill(self._blank)
            else:  # pragma: no cover - a figure background is one colour
                np.copyto(self._pixels, self._blank)
            self._draw_artists()
            text = _title_text(self.title, frame)
            if text is not None:
                self._title.draw(self._renderer, text)
        return self._rgba

    def _build_figure(self) -> None:
        st = self.style
        figure = Figure(figsize=_inches(self.width, self.height), dpi=DPI, facecolor=st.background)
        self._canvas = FigureCanvasAgg(figure)
        if self._canvas.get_width_height() != (self.width, self.height):  # pragma: no cover
            raise AssertionError(f"Agg canvas {self._canvas.get_width_height()}")
        self._canvas.draw()  # the empty figure: its background alone
        self._renderer = self._canvas.get_renderer()
        self._rgba = np.asarray(self._renderer.buffer_rgba())
        self._pixels = self._rgba.view(np.uint32)  # (height, width, 1): RGBA as one word
        blank = self._pixels.copy()
        self._blank = blank.flat[0] if np.all(blank == blank.flat[0]) else blank
        self._artists = _FrameArtists(
            figure, self._geometry, self._rig_to_display(), self.style, DPI
        )
        self._draw_artists = self._artists.drawer(self._renderer)
        self._title = _Title(
            st.text_pad,
            self.height - (st.text_pad + st.font_size * 0.8),
            FontProperties(fname=_FONT, size=_points(st.font_size, DPI)),
            st.text,
        )

    def _checked(self, vertices: np.ndarray, bones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vertices = np.asarray(vertices, dtype=np.float64)
        bones = np.asarray(bones, dtype=np.float64).reshape(-1, 2, 2)
        if vertices.shape != (len(self.kinds), 2):
            raise ValueError(
                f"vertices: expected shape ({len(self.kinds)}, 2), got {vertices.shape}"
            )
        return vertices, bones


def encode_png(rgb: np.ndarray, *, level: int = PNG_COMPRESSION) -> bytes:
    """A PNG file of an ``(H, W, 3)`` uint8 image (any strides, e.g. the RGB
    channels of an RGBA buffer): 8-bit RGB, no metadata.

    Written here rather than by Pillow: Pillow's adaptive row filters cost more
    than the drawing itself, while frames (flat fills, thin lines) compress as
    well unfiltered, and the bytes depend on nothing but the pixels and zlib.
    """
    height, width, _ = rgb.shape
    raw = np.empty((height, 1 + 3 * width), dtype=np.uint8)
    raw[:, 0] = 0  # filter type None on every row
    pixels = raw[:, 1:].reshape(height, width, 3)  # a view: the last axis is contiguous
    # One channel at a time: numpy copies a (H, W) plane with strides 3 and 4
    # four times faster than the (H, W, 3) block whose rows are 3 bytes long.
    for channel in range(3):
        pixels[..., channel] = rgb[..., channel]

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(data, zlib.crc32(kind))
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            chunk(b"IHDR", header),
            chunk(b"IDAT", zlib.compress(raw, level)),
            chunk(b"IEND", b""),
        ]
    )


def _inches(width: int, height: int) -> tuple[float, float]:
    """Figure size in inches whose Agg canvas is exactly ``width x height`` pixels.

    Agg truncates ``inches * dpi``; nudge up where the division lost the last bit.
    """
    out = []
    for pixels in (width, height):
        inches = pixels / DPI
        while inches * DPI < pixels:
            inches = float(np.nextafter(inches, np.inf))
        out.append(inches)
    return out[0], out[1]


def _rebuild(args, kwargs) -> FrameRenderer:
    return FrameRenderer(*args, **kwargs)
