"""Pictures that span methods, for `ccm compare`: the methods side by side (or
overlaid) in one frame, an animated GIF of those frames, and the metrics
plotted over time.

A side-by-side frame (`SideBySide`) is one `render.FrameRenderer` frame per
method, each drawn into the union of the methods' view boxes (the README's Commands), so the
panels share one scale, laid next to one another with a thin rule between:
the same picture ``ccm deform`` draws, at the same cost a panel (~5 ms at
512 px), and picklable, so compare frames are drawn by the render workers
like any other frame. The overlay (`Overlay`) and the metrics plot are drawn
by matplotlib's own Agg draw. Everything is drawn under matplotlib's built-in
default style (never the user's matplotlibrc) and encoded without metadata,
so equal inputs give equal bytes. The GIF is streamed frame by frame to disk
(quantized to one palette), so a long animation never sits in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import matplotlib
import matplotlib.style
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.path import Path as MplPath
from matplotlib.transforms import offset_copy
from PIL import GifImagePlugin, Image

from ccm_cli.agg import figure_inches
from ccm_cli.files import AtomicFile
from ccm_cli.render import (
    DPI,
    REFERENCE_SIZE,
    STYLE,
    FrameRenderer,
    Style,
    encode_png,
    frame_box,
    image_size,
    method_styles,
    shade,
    union_box,  # noqa: F401 (the compare frames' box, re-exported)
)

MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
#: The rule between side-by-side panels.
RULE = (0xBB, 0xBB, 0xBB)
#: matplotlib's own defaults, and nothing snapped or simplified away.
_STYLE = ["default", {"path.simplify": False, "path.snap": False, "text.usetex": False}]


def _pt(pixels: float) -> float:
    return pixels * 72.0 / DPI


def _ring(points: np.ndarray) -> MplPath:
    verts = np.concatenate([points, points[:1]])
    codes = np.full(len(verts), MplPath.LINETO, dtype=MplPath.code_type)
    codes[0], codes[-1] = MplPath.MOVETO, MplPath.CLOSEPOLY
    return MplPath(verts, codes)


class _Panel:
    """One method's outline drawn into an axes, artists built once (overlays)."""

    def __init__(self, ax, parts, colour: str, style: Style, dash: str = "-"):
        self.rings = [np.arange(p.outline.start, p.outline.stop) for p in parts]
        empty = [MplPath(np.zeros((1, 2)))] * len(self.rings)
        self.outline = PathCollection(
            empty,
            facecolors="none",
            edgecolors=colour,
            linestyles=dash,
            linewidths=_pt(style.outline_width),
            joinstyle="round",
            zorder=2,
        )
        ax.add_collection(self.outline, autolim=False)

    def update(self, vertices: np.ndarray) -> None:
        self.outline.set_paths([_ring(vertices[ring]) for ring in self.rings])


class _Bones:
    def __init__(self, ax, style: Style):
        self.lines = LineCollection(
            [], colors=style.bone, linewidths=_pt(style.bone_width), capstyle="round", zorder=3
        )
        ax.add_collection(self.lines, autolim=False)
        (self.heads,) = ax.plot(
            [],
            [],
            linestyle="none",
            marker="o",
            markersize=_pt(style.bone_head),
            color=style.bone,
            markeredgewidth=0,
            zorder=4,
        )

    def update(self, bones: np.ndarray) -> None:
        self.lines.set_segments(list(bones))
        self.heads.set_data(bones[:, 0, 0], bones[:, 0, 1])


#: How much an inset around a control cluster magnifies its panel.
INSET_ZOOM = 3.5
#: Insets per row under a panel, at most.
INSET_COLUMNS = 2


def compare_renderer(
    parts,
    kinds,
    labels,
    view,
    *,
    size: int = 512,
    overlay: bool = False,
    names=None,
    rest=None,
    clusters=(),
    markers: bool = True,
):
    """The renderer of compare frames: `SideBySide`, or `Overlay` with ``overlay``.

    ``names`` are the specs' method names (their colours, `render.method_styles`),
    ``rest`` the bind positions (marker density), ``clusters`` ``(name,
    flat vertex indices)`` per control cluster (the insets)."""
    names = list(names) if names is not None else [label.split(":")[0] for label in labels]
    if overlay:
        return Overlay(parts, kinds, labels, view, size=size, names=names)
    return SideBySide(
        parts,
        kinds,
        labels,
        view,
        size=size,
        names=names,
        rest=rest,
        clusters=clusters,
        markers=markers,
    )


class SideBySide:
    """Draws compare frames: one panel per method, side by side, a thin rule
    between them. Each panel is what `render.FrameRenderer` draws for the
    method (the frames of ``ccm deform``), with the union view box of all
    methods, so every panel has the same scale and place, and the method's
    spec (in its colour) and the frame number as its title. Under each panel,
    one inset per control cluster shows its joint magnified `INSET_ZOOM`
    times, centred where the methods put the cluster on average (so the
    insets of all panels show the same place, and the few pixels by which the
    methods differ at an elbow become visible); a box on the panel marks
    where each inset looks. A legend of the markers runs along the bottom.

    Parameters
    ----------
    parts : sequence of layout.PartLayout
    kinds : (n,) int, the vertex roles
    labels : list of str, the method specs, one per method
    view : (xmin, ymin, xmax, ymax), the union of the methods' view boxes
    size : int, the longer side of a panel in pixels
    names : list of str, the specs' method names (their colours)
    rest : (n, 2) float, bind positions (markers are left out where too dense)
    clusters : sequence of (name, (k,) int), the control clusters
    markers : bool, draw vertex markers at all
    """

    def __init__(
        self,
        parts,
        kinds,
        labels,
        view,
        *,
        size: int = 512,
        names=None,
        rest=None,
        clusters=(),
        markers: bool = True,
    ):
        self.labels = list(labels)
        names = list(names) if names is not None else [label.split(":")[0] for label in labels]
        self.colours = [c for c, _ in method_styles(names)]
        self.panels = [
            FrameRenderer(
                parts,
                kinds,
                view,
                size=size,
                title=label,
                style=replace(STYLE, text=_darker(colour)),
                markers=markers,
                rest=rest,
            )
            for label, colour in zip(self.labels, self.colours, strict=True)
        ]
        first = self.panels[0]
        self.panel_width, self.panel_height = first.width, first.height
        self.rule = max(1, round(size / REFERENCE_SIZE))
        self.clusters = [(str(n), np.asarray(v, dtype=np.int64)) for n, v in clusters if len(v)]
        k = len(self.clusters)
        self.inset_columns = min(max(k, 1), INSET_COLUMNS)
        self.inset_side = self.panel_width // max(self.inset_columns, 2) if k else 0
        rows = -(-k // self.inset_columns) if k else 0
        side = self.inset_side
        # Rig units an inset shows: its pixels at INSET_ZOOM times the panel's scale.
        half = side / (INSET_ZOOM * first.scale) / 2.0 if k else 1.0
        self.inset_half = half
        inset_style = replace(STYLE, font_size=1.6 * STYLE.font_size)
        self.insets = [
            [
                FrameRenderer(
                    parts,
                    kinds,
                    (-half, -half, half, half),
                    size=side,
                    title=name,
                    style=inset_style,
                    markers=markers,
                )
                for name, _ in self.clusters
            ]
            for _ in self.colours
        ]
        self.legend_height = max(14, round(22 * size / REFERENCE_SIZE))
        self.top = self.panel_height + rows * side
        self.width = self.panel_width * len(self.panels)
        self.height = self.top + self.legend_height
        self.hidden = first.markers
        self._rgba: np.ndarray | None = None
        self._legend: np.ndarray | None = None

    def prepare(self) -> None:
        """Build every panel's figure (`render.FrameRenderer.prepare`)."""
        for panel in self.panels:
            panel.prepare()
        for row in self.insets:
            for inset in row:
                inset.prepare()

    def centres(self, positions: Sequence[np.ndarray]) -> np.ndarray:
        """Where each inset looks, (k, 2): the mean over methods of the mean
        of the cluster's vertices."""
        if not self.clusters:
            return np.zeros((0, 2))
        return np.array(
            [
                np.mean([pos[idx].mean(axis=0) for pos in positions], axis=0)
                for _, idx in self.clusters
            ]
        )

    def rgb(self, positions: Sequence[np.ndarray], bones: np.ndarray, frame: int) -> np.ndarray:
        """The frame as an ``(H, W, 3)`` uint8 image, overwritten by the next frame.

        Parameters
        ----------
        positions : one (n, 2) float array per method
        bones : (B, 2, 2) float, head and tail per bone
        frame : int, the animation frame (shown in the picture)
        """
        if self._rgba is None:
            self._rgba = np.empty((self.height, self.width, 4), dtype=np.uint8)
            self._rgba[...] = 255
            self._legend = legend_strip(
                self.width,
                self.legend_height,
                self.panels[0].style,
                self.hidden,
                bool(self.clusters),
            )
        # Copied as one 32-bit word a pixel: 3-byte pixels copy several times slower.
        words = self._rgba.view(np.uint32)
        w, h, side = self.panel_width, self.panel_height, self.inset_side
        centres = self.centres(positions)
        for i, (panel, pos) in enumerate(zip(self.panels, positions, strict=True)):
            x0 = i * w
            words[:h, x0 : x0 + w] = panel.rgba(pos, bones, frame=frame).view(np.uint32)
            for c, (inset, centre) in enumerate(zip(self.insets[i], centres, strict=True)):
                col, row = c % self.inset_columns, c // self.inset_columns
                top, left = h + row * side, x0 + col * side
                image = inset.rgba(pos - centre, bones - centre, frame=None)
                words[top : top + side, left : left + side] = image.view(np.uint32)
                _frame_rect(self._rgba, top, left, top + side - 1, left + side - 1, RULE)
                # Where the inset looks, on the panel.
                lo = panel.to_pixels(centre + (-self.inset_half, self.inset_half))
                hi = panel.to_pixels(centre + (self.inset_half, -self.inset_half))
                _frame_rect(
                    self._rgba,
                    int(round(lo[1])),
                    x0 + int(round(lo[0])),
                    int(round(hi[1])),
                    x0 + int(round(hi[0])),
                    BOX,
                    clip=(0, x0, h - 1, x0 + w - 1),
                )
            if i:
                self._rgba[: self.top, x0 : x0 + self.rule, :3] = RULE
        self._rgba[self.top :, :, :] = self._legend
        return self._rgba[..., :3]

    def png(self, positions, bones, frame: int) -> bytes:
        """The frame as PNG bytes (8-bit RGB, no metadata)."""
        return encode_png(self.rgb(positions, bones, frame))


#: The box on a panel marking where an inset looks.
BOX = (0x99, 0x99, 0x99)


def _darker(colour: str) -> str:
    """A method's colour darkened for text on white."""
    return shade(colour, 1)


def _frame_rect(rgba, top, left, bottom, right, colour, clip=None) -> None:
    """A one-pixel rectangle outline into ``rgba`` (rows top..bottom, columns
    left..right, inclusive), clipped to ``clip`` (top, left, bottom, right)."""
    t0, l0, b0, r0 = clip if clip is not None else (0, 0, rgba.shape[0] - 1, rgba.shape[1] - 1)
    if bottom < t0 or top > b0 or right < l0 or left > r0:
        return
    ct, cb = max(top, t0), min(bottom, b0)
    cl, cr = max(left, l0), min(right, r0)
    for row in (top, bottom):
        if t0 <= row <= b0:
            rgba[row, cl : cr + 1, :3] = colour
    for col in (left, right):
        if l0 <= col <= r0:
            rgba[ct : cb + 1, col, :3] = colour


def legend_strip(width: int, height: int, style: Style, markers: str, insets: bool) -> np.ndarray:
    """The legend along the bottom of a compare frame, ``(height, width, 4)``
    uint8: what each marker means, and what the insets are."""
    items = []
    if markers != "none":
        items.append(("s", style.cluster, style.cluster, "cluster vertex (sampled)"))
    if markers == "all":
        items.append(("o", style.background, style.free, "free vertex (on the spline)"))
        items.append(("o", style.rigid, style.rigid, "rigid vertex (one bone)"))
    items.append(("-", style.bone, style.bone, "bone"))
    with matplotlib.style.context(_STYLE):
        fig = Figure(figsize=figure_inches(width, height), dpi=DPI, facecolor="#f4f4f4")
        canvas = FigureCanvasAgg(fig)
        px = height / 22.0
        font = {"family": "DejaVu Sans", "size": _pt(11 * px), "color": "#333333"}
        x = 8 * px
        for marker, face, edge, text in items:
            y = 0.5
            if marker == "-":
                fig.add_artist(
                    Line2D(
                        [x / width, (x + 14 * px) / width],
                        [y, y],
                        color=edge,
                        linewidth=_pt(1.5 * px),
                        transform=fig.transFigure,
                    )
                )
            else:
                fig.add_artist(
                    Line2D(
                        [(x + 7 * px) / width],
                        [y],
                        marker=marker,
                        markersize=_pt(7 * px),
                        markerfacecolor=face,
                        markeredgecolor=edge,
                        markeredgewidth=_pt(1.2 * px),
                        linestyle="none",
                        transform=fig.transFigure,
                    )
                )
            label = fig.text((x + 18 * px) / width, y, text, va="center", ha="left", **font)
            canvas.draw()
            box = label.get_window_extent()
            if box.x1 > width:  # a narrow frame: the legend holds what fits
                label.remove()
                fig.artists[-1].remove()
                x = width
                break
            x = box.x1 + 14 * px
        notes = []
        if markers == "cluster":
            notes.append("free and rigid markers left out: outline too dense")
        if insets:
            notes.append(f"insets: each cluster's joint at {INSET_ZOOM:g}x")
        if notes and x < width:
            note = fig.text(
                (x + 4 * px) / width, 0.5, "; ".join(notes), va="center", ha="left", **font
            )
            canvas.draw()
            if note.get_window_extent().x1 > width:
                note.remove()
        canvas.draw()
        return np.array(canvas.buffer_rgba())


class Overlay:
    """Draws compare frames with every method's outline on one panel, in its
    own colour, over the bones, with a legend. Same parameters as `SideBySide`.

    Drawn through matplotlib's own `FigureCanvasAgg.draw` (a legend is not
    worth a fast path); the figure is built on the first frame.
    """

    def __init__(self, parts, kinds, labels, view, *, size: int = 512, names=None):
        names = list(names) if names is not None else [label.split(":")[0] for label in labels]
        self._args = (tuple(parts), np.asarray(kinds), list(labels), tuple(view))
        self._size = int(size)
        self._names = names
        self.styles = method_styles(names)
        self.labels = list(labels)
        self.parts = tuple(parts)
        self.width, self.height = image_size(view, size)
        self.box = frame_box(view, self.width, self.height)
        self.style = STYLE.scaled(size / REFERENCE_SIZE)
        self.canvas = None

    def __reduce__(self):
        return (_overlay, (self._args, self._size, self._names))

    def prepare(self) -> None:
        if self.canvas is None:
            self._build()

    def _build(self) -> None:
        style, box = self.style, self.box
        with matplotlib.style.context(_STYLE):
            fig = Figure(
                figsize=figure_inches(self.width, self.height),
                dpi=DPI,
                facecolor=style.background,
            )
            self.canvas = FigureCanvasAgg(fig)
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            ax.set_xlim(box[0], box[2])
            ax.set_ylim(box[1], box[3])
            at = offset_copy(
                ax.transAxes, fig=fig, x=_pt(style.text_pad), y=-_pt(style.text_pad), units="points"
            )
            font = {"family": "DejaVu Sans", "size": _pt(style.font_size), "color": style.text}
            self.text = ax.text(0, 1, "frame", transform=at, ha="left", va="top", zorder=10, **font)
            self.panels = [_Panel(ax, self.parts, c, style, d) for c, d in self.styles]
            handles = [
                Line2D([], [], color=c, linestyle=d, linewidth=2 * _pt(1.5)) for c, d in self.styles
            ]
            ax.legend(
                handles,
                self.labels,
                loc="upper right",
                prop={"family": "DejaVu Sans", "size": _pt(style.font_size)},
                frameon=True,
            )
            self.bones = _Bones(ax, style)

    def rgb(self, positions: Sequence[np.ndarray], bones: np.ndarray, frame: int) -> np.ndarray:
        """The frame as an ``(H, W, 3)`` uint8 image, overwritten by the next frame."""
        self.prepare()
        with matplotlib.style.context(_STYLE):
            for panel, pos in zip(self.panels, positions, strict=True):
                panel.update(pos)
            self.bones.update(bones)
            self.text.set_text(f"frame {frame}")
            self.canvas.draw()
            return np.asarray(self.canvas.buffer_rgba())[..., :3]

    def png(self, positions, bones, frame: int) -> bytes:
        """The frame as PNG bytes (8-bit RGB, no metadata)."""
        return encode_png(self.rgb(positions, bones, frame))


def _overlay(args, size, names) -> Overlay:
    return Overlay(*args, size=size, names=names)


class GifWriter:
    """An animated GIF streamed to a temporary file, renamed into place by
    `close`: one frame at a time, looping forever, every frame quantized
    without dithering to the palette a median cut finds for the first."""

    def __init__(self, path: Path, width: int, height: int, fps: float):
        self.path = Path(path)
        self.size = (width, height)
        self.palette = None
        # GIF delays are centiseconds; viewers treat less than 2 as slow.
        self.duration = 10 * max(2, int(round(100.0 / fps)))
        self.file = AtomicFile(self.path)
        self.file.write(
            b"GIF89a"
            + width.to_bytes(2, "little")
            + height.to_bytes(2, "little")
            + b"\x00\x00\x00"  # no global colour table
            + b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
        )

    def write(self, rgb: np.ndarray) -> None:
        image = Image.fromarray(rgb, "RGB")
        if self.palette is None:
            # One palette, from the first frame: quantizing to a given palette
            # is some 20 times faster than a median cut per frame.
            self.palette = image.quantize(
                256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
            )
        image = image.quantize(palette=self.palette, dither=Image.Dither.NONE)
        data = GifImagePlugin.getdata(image, duration=self.duration, include_color_table=True)
        self.file.write(b"".join(data))

    def close(self) -> None:
        self.file.write(b"\x3b")
        self.file.commit()

    def abort(self) -> None:
        self.file.abort()


#: Rows of the metrics plot: (metric, axis label).
_PLOT_ROWS = (
    ("area_ratio", "area / bind area\n(ratio, 1 = kept)"),
    ("perimeter_ratio", "perimeter / bind\n(ratio)"),
    ("edge_distortion", "max |edge / bind - 1|\n(fraction)"),
    ("sample_error", "sample error\n(rig units)"),
    ("simple", "outline simple"),
)


def metrics_png(
    frames: np.ndarray, labels: Sequence[str], series: Sequence[dict], names=None
) -> bytes:
    """Each metric over time, one line per method, as PNG bytes.

    Parameters
    ----------
    frames : (F,) int
    labels : the method specs
    series : per method, metric name -> (F,) array (NaN where undefined)
    names : the specs' method names, for their colours (`render.method_styles`)
    """
    names = list(names) if names is not None else [label.split(":")[0] for label in labels]
    styles = method_styles(names)
    with matplotlib.style.context(_STYLE):
        fig = Figure(figsize=(9.0, 11.0), dpi=DPI, facecolor="#ffffff")
        FigureCanvasAgg(fig)
        axes = fig.subplots(len(_PLOT_ROWS), 1, sharex=True)
        for ax, (name, ylabel) in zip(axes, _PLOT_ROWS, strict=True):
            for k, (label, values) in enumerate(zip(labels, series, strict=True)):
                y = np.asarray(values[name], dtype=np.float64)
                colour, dash = styles[k]
                kwargs = {
                    "color": colour,
                    "linestyle": dash,
                    "linewidth": 1.5,
                    "label": label,
                }
                if name == "sample_error":
                    ok = np.isfinite(y)
                    # Defined at a few frames only: points, not a line across gaps.
                    kwargs["linestyle"] = "none"
                    ax.plot(frames[ok], y[ok], marker=MARKERS[k % len(MARKERS)], **kwargs)
                elif name == "simple":
                    # Offset a little per method so equal series stay visible.
                    ax.step(frames, y - 0.03 * k, where="mid", **kwargs)
                else:
                    ax.plot(frames, y, **kwargs)
            ax.set_ylabel(ylabel)
            ax.grid(True, color="#dddddd", linewidth=0.6)
            if name == "simple":
                ax.set_yticks([0, 1], ["no", "yes"])
                ax.set_ylim(-0.5, 1.3)
            if name in ("area_ratio", "perimeter_ratio"):
                ax.axhline(1.0, color="#888888", linewidth=0.8, zorder=0)
        axes[0].set_title("ccm compare: metrics per frame")
        axes[0].legend(loc="best", fontsize=9)
        axes[3].text(
            0.01,
            0.95,
            "at frames whose pose is a sampled pose",
            transform=axes[3].transAxes,
            va="top",
            fontsize=8,
            color="#555555",
        )
        axes[-1].set_xlabel("frame")
        fig.align_ylabels(axes)
        fig.tight_layout()
        canvas = fig.canvas
        canvas.draw()
        # Encoded as the frames are (no row filters, no metadata): Pillow's
        # adaptive filters in savefig took half of this plot's time.
        return encode_png(np.asarray(canvas.buffer_rgba())[..., :3])
