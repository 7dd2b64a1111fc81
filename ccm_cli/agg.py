"""PNG frames through matplotlib's Agg: one reused figure per
`render.FrameRenderer`, its artists built once and given new data per frame.

A frame costs ~5 ms at 512 px. The figure's artists are drawn by the renderer
calls their own draw methods end in, with what does not change between frames
worked out once (`_direct_draw`); the title's glyphs are shaped and rendered
once and then only composited (`_Title`); and everything is drawn under
matplotlib's built-in default style, never the user's matplotlibrc
(`_default_rc`). tests/test_render.py checks that the pixels are those of
``FigureCanvasAgg.draw`` on the same figure. The fast paths use matplotlib
3.11 internals, found by feature detection (`_GLYPH_CACHE`), with matplotlib's
own calls as the fallback.

Only runs that draw PNG import this module (and so matplotlib).
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path as FilePath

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

from ccm_cli.render import DPI, Style

# ---------------------------------------------------------------------------
# Paths of a frame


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
    geometry : render._Geometry
    transform : Transform
        Rig coordinates to display pixels.
    style : Style
        Already scaled to the panel's size.
    dpi : float
        The figure's resolution (sizes are converted from pixels to points).
    """

    def __init__(self, container, geometry, transform: Transform, style: Style, dpi):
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
        # Shared by every title of the process in the same font and size: the
        # renderers of a compare run (one per method and panel) shape the
        # same digits.
        key = (self.font.get_file(), self.font.get_size_in_points())
        self._bitmaps: dict = _BITMAPS.setdefault(key, {})
        self._layouts: dict = _LAYOUTS.setdefault(key, {})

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


#: Glyph bitmaps and shaped strings of `_Title`, per (font file, size).
_BITMAPS: dict = {}
_LAYOUTS: dict = {}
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
# The canvas of one renderer


def rig_to_display(box, scale: float) -> Affine2D:
    """Rig coordinates to Agg's display space (pixels, y up) for a frame
    showing ``box`` (xmin, ymin, xmax, ymax) at ``scale`` pixels per unit."""
    return Affine2D().translate(-box[0], -box[1]).scale(scale)


class Canvas:
    """The Agg figure of one `render.FrameRenderer`: built once, then every
    frame only updates the artists' data and draws them.

    Parameters
    ----------
    geometry : render._Geometry
    width, height : int, pixels
    box : (xmin, ymin, xmax, ymax), the rig coordinates shown
    scale : float, pixels per rig unit
    style : render.Style, already scaled to the image
    """

    def __init__(self, geometry, width: int, height: int, box, scale: float, style: Style):
        with _default_rc():
            size = figure_inches(width, height)
            figure = Figure(figsize=size, dpi=DPI, facecolor=style.background)
            canvas = FigureCanvasAgg(figure)
            if canvas.get_width_height() != (width, height):  # pragma: no cover
                raise AssertionError(f"Agg canvas {canvas.get_width_height()}")
            canvas.draw()  # the empty figure: its background alone
            self.renderer = canvas.get_renderer()
            self.rgba = np.asarray(self.renderer.buffer_rgba())
            self._pixels = self.rgba.view(np.uint32)  # (height, width, 1): RGBA as one word
            blank = self._pixels.copy()
            self._blank = blank.flat[0] if np.all(blank == blank.flat[0]) else blank
            self.artists = _FrameArtists(figure, geometry, rig_to_display(box, scale), style, DPI)
            self._draw_artists = self.artists.drawer(self.renderer)
            self.title = _Title(
                style.text_pad,
                height - (style.text_pad + style.font_size * 0.8),
                FontProperties(fname=_FONT, size=_points(style.font_size, DPI)),
                style.text,
            )
        self.canvas = canvas

    def draw(self, vertices: np.ndarray, bones: np.ndarray, text: str | None) -> np.ndarray:
        """Draw a frame; return the ``(height, width, 4)`` RGBA canvas itself."""
        with _default_rc():
            self.artists.update(vertices, bones)
            # What FigureCanvasAgg.draw does for this figure, without the
            # figure's bookkeeping around it: the blank figure (cleared canvas
            # and background patch, drawn once in __init__), then the artists
            # in z-order.
            if self._blank.ndim == 0:  # one colour: filled without reading a copy
                self._pixels.fill(self._blank)
            else:  # pragma: no cover - a figure background is one colour
                np.copyto(self._pixels, self._blank)
            self._draw_artists()
            if text is not None:
                self.title.draw(self.renderer, text)
        return self.rgba


def figure_inches(width: int, height: int) -> tuple[float, float]:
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
