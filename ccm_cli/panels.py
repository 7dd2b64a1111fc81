"""Pictures that span methods, for `ccm compare`: the methods side by side (or
overlaid) in one frame, an animated GIF of those frames, and the metrics
plotted over time.

A side-by-side frame (`SideBySide`) is one `render.FrameRenderer` frame per
method, each drawn into the union of the methods' view boxes (SPEC §5), so the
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
)

#: Outline colours of the methods in an overlay, and lines of the metrics plot.
COLOURS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
LINESTYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
#: The rule between side-by-side panels.
RULE = (0xBB, 0xBB, 0xBB)
#: matplotlib's own defaults, and nothing snapped or simplified away.
_STYLE = ["default", {"path.simplify": False, "path.snap": False, "text.usetex": False}]


def union_box(views: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """The smallest box holding every ``(xmin, ymin, xmax, ymax)`` view."""
    v = np.asarray(views, dtype=np.float64).reshape(-1, 4)
    return (
        float(v[:, 0].min()),
        float(v[:, 1].min()),
        float(v[:, 2].max()),
        float(v[:, 3].max()),
    )


def _pt(pixels: float) -> float:
    return pixels * 72.0 / DPI


def _ring(points: np.ndarray) -> MplPath:
    verts = np.concatenate([points, points[:1]])
    codes = np.full(len(verts), MplPath.LINETO, dtype=MplPath.code_type)
    codes[0], codes[-1] = MplPath.MOVETO, MplPath.CLOSEPOLY
    return MplPath(verts, codes)


class _Panel:
    """One method's outline drawn into an axes, artists built once (overlays)."""

    def __init__(self, ax, parts, colour: str, style: Style):
        self.rings = [np.arange(p.outline.start, p.outline.stop) for p in parts]
        empty = [MplPath(np.zeros((1, 2)))] * len(self.rings)
        self.outline = PathCollection(
            empty,
            facecolors="none",
            edgecolors=colour,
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


def compare_renderer(parts, kinds, labels, view, *, size: int = 512, overlay: bool = False):
    """The renderer of compare frames: `SideBySide`, or `Overlay` with ``overlay``."""
    kind = Overlay if overlay else SideBySide
    return kind(parts, kinds, labels, view, size=size)


class SideBySide:
    """Draws compare frames: one panel per method, side by side, a thin rule
    between them. Each panel is what `render.FrameRenderer` draws for the
    method (the frames of ``ccm deform``), with the union view box of all
    methods, so every panel has the same scale and place, and the method's
    spec and the frame number as its title.

    Parameters
    ----------
    parts : sequence of layout.PartLayout
    kinds : (n,) int, the vertex roles
    labels : list of str, the method specs, one per method
    view : (xmin, ymin, xmax, ymax), the union of the methods' view boxes
    size : int, the longer side of a panel in pixels
    """

    def __init__(self, parts, kinds, labels, view, *, size: int = 512):
        self.labels = list(labels)
        self.panels = [
            FrameRenderer(parts, kinds, view, size=size, title=label) for label in self.labels
        ]
        first = self.panels[0]
        self.panel_width = first.width
        self.width, self.height = first.width * len(self.panels), first.height
        self.rule = max(1, round(size / REFERENCE_SIZE))
        self._rgba: np.ndarray | None = None

    def prepare(self) -> None:
        """Build every panel's figure (`render.FrameRenderer.prepare`)."""
        for panel in self.panels:
            panel.prepare()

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
        # Copied as one 32-bit word a pixel: 3-byte pixels copy several times slower.
        words = self._rgba.view(np.uint32)
        w = self.panel_width
        for i, (panel, pos) in enumerate(zip(self.panels, positions, strict=True)):
            words[:, i * w : (i + 1) * w] = panel.rgba(pos, bones, frame=frame).view(np.uint32)
            if i:
                self._rgba[:, i * w : i * w + self.rule, :3] = RULE
        return self._rgba[..., :3]

    def png(self, positions, bones, frame: int) -> bytes:
        """The frame as PNG bytes (8-bit RGB, no metadata)."""
        return encode_png(self.rgb(positions, bones, frame))


class Overlay:
    """Draws compare frames with every method's outline on one panel, in its
    own colour, over the bones, with a legend. Same parameters as `SideBySide`.

    Drawn through matplotlib's own `FigureCanvasAgg.draw` (a legend is not
    worth a fast path); the figure is built on the first frame.
    """

    def __init__(self, parts, kinds, labels, view, *, size: int = 512):
        self._args = (tuple(parts), np.asarray(kinds), list(labels), tuple(view))
        self._size = int(size)
        self.labels = list(labels)
        self.parts = tuple(parts)
        self.width, self.height = image_size(view, size)
        self.box = frame_box(view, self.width, self.height)
        self.style = STYLE.scaled(size / REFERENCE_SIZE)
        self.canvas = None

    def __reduce__(self):
        return (_overlay, (self._args, self._size))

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
            colours = [COLOURS[k % len(COLOURS)] for k in range(len(self.labels))]
            self.panels = [_Panel(ax, self.parts, c, style) for c in colours]
            handles = [Line2D([], [], color=c, linewidth=2 * _pt(1.5)) for c in colours]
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


def _overlay(args, size) -> Overlay:
    return Overlay(*args, size=size)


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
    ("area_ratio", "area / bind area"),
    ("perimeter_ratio", "perimeter / bind"),
    ("edge_distortion", "max |edge / bind - 1|"),
    ("sample_error", "sample error"),
    ("simple", "outline simple"),
)


def metrics_png(frames: np.ndarray, labels: Sequence[str], series: Sequence[dict]) -> bytes:
    """Each metric over time, one line per method, as PNG bytes.

    Parameters
    ----------
    frames : (F,) int
    labels : the method specs
    series : per method, metric name -> (F,) array (NaN where undefined)
    """
    with matplotlib.style.context(_STYLE):
        fig = Figure(figsize=(9.0, 11.0), dpi=DPI, facecolor="#ffffff")
        FigureCanvasAgg(fig)
        axes = fig.subplots(len(_PLOT_ROWS), 1, sharex=True)
        for ax, (name, ylabel) in zip(axes, _PLOT_ROWS, strict=True):
            for k, (label, values) in enumerate(zip(labels, series, strict=True)):
                y = np.asarray(values[name], dtype=np.float64)
                kwargs = {
                    "color": COLOURS[k % len(COLOURS)],
                    "linestyle": LINESTYLES[k % len(LINESTYLES)],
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
