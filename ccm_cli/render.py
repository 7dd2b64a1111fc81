"""SVG and PNG frames of a deformed rig.

A frame shows every part's outline (filled, by its ``triangles`` when it has
them, and stroked), the bones as head-to-tail segments with a dot at the head,
and the outline vertices by role (`layout.CLUSTER` filled squares, `layout.FREE`
hollow circles, `layout.RIGID` small dots; interior vertices are not marked).
Rig coordinates are y-up; both outputs map a method's view box (the README's Commands: one
box for every frame of a method) into the image with one uniform scale, the box
centred, so the SVG and the PNG show the same picture at the same place.

The SVG is written as text, coordinates in pixels (``viewBox="0 0 W H"``, y
down) with ``%.3f``, so ``ccm check`` can compare its geometry numerically,
and needs no matplotlib: a run that writes no PNG never imports it (~0.5 s
of start-up). The PNG is drawn by matplotlib's Agg (`ccm_cli.agg`, imported by
the first PNG frame) into one figure per renderer whose artists are built once
and only get new data per frame, under matplotlib's built-in default style
(never the user's matplotlibrc), and encoded here (`encode_png`) without
metadata, so equal inputs give equal bytes.

Sizes (stroke widths, markers, the title's font) are in pixels for a 512 px
image and scale with the image (down to `MIN_STYLE_SIZE`).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from xml.sax.saxutils import escape

import numpy as np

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

#: One colour per method, wherever methods are told apart (compare overlays,
#: insets, metrics plots, the HTML pages, the docs), keyed by method name so
#: that CCM is the same green in every picture whatever the order of --methods.
METHOD_COLOURS = {
    "lbs": "#1f77b4",  # blue
    "psd": "#ff7f0e",  # orange
    "ccm": "#2ca02c",  # green
    "dqs": "#9467bd",  # purple
}
#: Colours of methods not in the table (a method added later), by name.
_OTHER_COLOURS = ("#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
#: Dash patterns telling apart specs of the same method (``ccm``,
#: ``ccm:tension=0.5``): the first keeps a solid line.
METHOD_DASHES = ("-", "--", ":", "-.")


def method_colour(name: str) -> str:
    """The colour of method ``name`` (`METHOD_COLOURS`; others by a stable
    hash of the name)."""
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return _OTHER_COLOURS[sum(name.encode()) % len(_OTHER_COLOURS)]


def method_styles(names: Sequence[str]) -> list[tuple[str, str]]:
    """``(colour, dash)`` per method spec, given the specs' method names in
    order: the method's colour, and a dash pattern counting the specs of the
    same method before it (``lbs, ccm, ccm:tension=0.5`` -> solid blue,
    solid green, dashed green)."""
    seen: dict[str, int] = {}
    out = []
    for name in names:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append((method_colour(name), METHOD_DASHES[k % len(METHOD_DASHES)]))
    return out


def shade(colour: str, k: int) -> str:
    """``colour`` darkened for the k-th spec of the same method (k = 0: itself),
    where a fill cannot carry a dash pattern."""
    if k == 0:
        return colour
    rgb = [int(colour[i : i + 2], 16) for i in (1, 3, 5)]
    f = 0.72 ** min(k, 3)
    return "#" + "".join(f"{int(round(c * f)):02x}" for c in rgb)


def markers_fit(rest: np.ndarray, parts: Sequence[PartLayout], scale: float, style: Style) -> bool:
    """Whether free and rigid vertex markers can be told apart at ``scale``
    pixels per rig unit: the median outline edge, in pixels, at least half a
    marker's diameter (neighbours may touch, not pile up). On a dense mesh (a
    20,000-vertex import) circles on every vertex would hide the outline they
    mark."""
    lengths = []
    for part in parts:
        ring = np.asarray(rest[part.outline], dtype=np.float64)
        if len(ring) > 1:
            lengths.append(np.hypot(*(np.roll(ring, -1, axis=0) - ring).T))
    if not lengths:
        return True
    return float(np.median(np.concatenate(lengths))) * scale >= 0.5 * style.free_diameter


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


def union_box(views: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """The smallest box holding every ``(xmin, ymin, xmax, ymax)`` view."""
    v = np.asarray(views, dtype=np.float64).reshape(-1, 4)
    return (
        float(v[:, 0].min()),
        float(v[:, 1].min()),
        float(v[:, 2].max()),
        float(v[:, 3].max()),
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
    markers : bool or str
        Draw the vertex markers (True, ``"all"``), none (False, ``"none"``),
        or only the cluster vertices' (``"cluster"``).
    rest : (n, 2) float, optional
        Bind positions: where given, free and rigid markers are left out when
        the outline is too dense for them at this size (`markers_fit`).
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
        markers: bool | str = True,
        rest: np.ndarray | None = None,
    ):
        if int(size) < 1:
            raise ValueError(f"size must be a positive number of pixels, got {size}")
        self._args = (tuple(parts), np.asarray(kinds), tuple(view))
        self._kwargs = {"size": int(size), "title": title, "style": style, "markers": markers}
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
        #: which markers are drawn: "all", "cluster" (too dense for the rest) or "none"
        self.markers = {True: "all", False: "none"}.get(markers, markers)
        if self.markers not in ("all", "cluster", "none"):
            raise ValueError(
                f"markers: expected True, False, all, cluster or none, got {markers!r}"
            )
        if (
            self.markers == "all"
            and rest is not None
            and not markers_fit(rest, parts, self.scale, self.style)
        ):
            self.markers = "cluster"
        # The decision is made here, once: the pickled renderer carries it.
        self._kwargs["markers"] = self.markers
        g = self._geometry
        none = np.zeros(0, dtype=np.int64)
        if self.markers != "all":
            g.rigid, g.free = none, none
        if self.markers == "none":
            g.cluster = none
        self._canvas = None  # agg.Canvas, built by the first PNG frame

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
        if self._canvas is None:
            from ccm_cli import agg  # matplotlib: only for runs that draw PNG

            self._canvas = agg.Canvas(
                self._geometry, self.width, self.height, self.box, self.scale, self.style
            )
        return self._canvas.draw(vertices, bones, _title_text(self.title, frame))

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


def _rebuild(args, kwargs) -> FrameRenderer:
    return FrameRenderer(*args, **kwargs)
