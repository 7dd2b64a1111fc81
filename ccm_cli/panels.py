"""Pictures that span methods, for `ccm compare`: the methods side by side (or
overlaid) in one frame, an animated GIF of those frames, and the metrics
plotted over time.

Frames are drawn by matplotlib's Agg under its built-in default style (never
the user's matplotlibrc), into a figure built once whose artists only get new
data per frame, and encoded without metadata, so equal inputs give equal
bytes. The side-by-side panels all map the union of the methods' view boxes
(SPEC §5) with one scale, and draw a frame the way `render.FrameRenderer` does:
parts filled and stroked, bones, outline vertices by role (cluster squares,
free hollow circles, rigid dots). The GIF is streamed frame by frame to disk
(quantized to one palette), so a long animation never sits in
memory.
"""

from __future__ import annotations

import io
import os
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

from ccm_cli.errors import OutputError
from ccm_cli.layout import CLUSTER, FREE, RIGID
from ccm_cli.output import temp_path
from ccm_cli.render import STYLE, Style, encode_png

#: Image size the style's pixel sizes are given for (as `render`).
REFERENCE_SIZE = 512
DPI = 100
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


def panel_size(view: Sequence[float], size: int) -> tuple[int, int]:
    """``(width, height)`` of a panel: the longer side ``size``, the other by aspect."""
    width, height = view[2] - view[0], view[3] - view[1]
    short = max(1, int(np.floor(size * min(width, height) / max(width, height) + 0.5)))
    return (size, short) if width >= height else (short, size)


def fit_box(view: Sequence[float], width: int, height: int) -> tuple[float, float, float, float]:
    """``view`` widened on one axis to the ``width x height`` aspect, centred."""
    xmin, ymin, xmax, ymax = (float(v) for v in view)
    scale = min(width / (xmax - xmin), height / (ymax - ymin))
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    hx, hy = width / scale / 2.0, height / scale / 2.0
    return (cx - hx, cy - hy, cx + hx, cy + hy)


def _inches(pixels: int) -> float:
    """Figure inches whose Agg canvas is exactly ``pixels`` (Agg truncates)."""
    inches = pixels / DPI
    while inches * DPI < pixels:
        inches = float(np.nextafter(inches, np.inf))
    return inches


def _pt(pixels: float) -> float:
    return pixels * 72.0 / DPI


def _ring(points: np.ndarray) -> MplPath:
    verts = np.concatenate([points, points[:1]])
    codes = np.full(len(verts), MplPath.LINETO, dtype=MplPath.code_type)
    codes[0], codes[-1] = MplPath.MOVETO, MplPath.CLOSEPOLY
    return MplPath(verts, codes)


class _Panel:
    """One method's frame drawn into an axes, artists built once."""

    def __init__(self, ax, rig, style: Style, *, colour: str | None = None, marks: bool = True):
        self.rings = [np.arange(p.outline.start, p.outline.stop) for p in rig.parts]
        kinds = rig.kinds
        outline = np.zeros(rig.n, dtype=bool)
        for ring in self.rings:
            outline[ring] = True
        self.index = {
            kind: np.flatnonzero(outline & (kinds == kind)) for kind in (RIGID, FREE, CLUSTER)
        }
        empty = [MplPath(np.zeros((1, 2)))] * len(self.rings)
        self.fill = None
        if colour is None:
            fills = [style.fills[i % len(style.fills)] for i in range(len(self.rings))]
            self.fill = PathCollection(empty, facecolors=fills, edgecolors="none", zorder=1)
            ax.add_collection(self.fill, autolim=False)
        self.outline = PathCollection(
            empty,
            facecolors="none",
            edgecolors=colour or style.outline,
            linewidths=_pt(style.outline_width),
            joinstyle="round",
            zorder=2,
        )
        ax.add_collection(self.outline, autolim=False)
        self.marks = {}
        if not marks:
            return

        def mark(kind, marker, diameter, **kwargs):
            (line,) = ax.plot(
                [], [], linestyle="none", marker=marker, markersize=_pt(diameter), **kwargs
            )
            self.marks[kind] = line

        mark(RIGID, "o", style.rigid_diameter, color=style.rigid, markeredgewidth=0, zorder=5)
        mark(
            FREE,
            "o",
            style.free_diameter - style.free_width,
            markerfacecolor=style.background,
            markeredgecolor=style.free,
            markeredgewidth=_pt(style.free_width),
            zorder=6,
        )
        mark(CLUSTER, "s", style.cluster_side, color=style.cluster, markeredgewidth=0, zorder=7)

    def update(self, vertices: np.ndarray) -> None:
        paths = [_ring(vertices[ring]) for ring in self.rings]
        if self.fill is not None:
            self.fill.set_paths(paths)
        self.outline.set_paths(paths)
        for kind, line in self.marks.items():
            pts = vertices[self.index[kind]]
            line.set_data(pts[:, 0], pts[:, 1])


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


class CompareRenderer:
    """Draws compare frames: one panel per method side by side, or (``overlay``)
    every method's outline on one panel in its own colour, with a legend.

    Parameters
    ----------
    rig : RigData
    labels : list of str, the method specs, one per method
    view : (xmin, ymin, xmax, ymax), the union of the methods' view boxes
    size : int, the longer side of a panel in pixels
    overlay : bool
    """

    def __init__(self, rig, labels, view, *, size: int = 512, overlay: bool = False):
        self.labels = list(labels)
        self.overlay = overlay
        pw, ph = panel_size(view, size)
        box = fit_box(view, pw, ph)
        columns = 1 if overlay else len(self.labels)
        self.width, self.height = pw * columns, ph
        style = STYLE.scaled(size / REFERENCE_SIZE)
        self._style = style
        with matplotlib.style.context(_STYLE):
            fig = Figure(
                figsize=(_inches(self.width), _inches(ph)), dpi=DPI, facecolor=style.background
            )
            self.canvas = FigureCanvasAgg(fig)
            font = {"family": "DejaVu Sans", "size": _pt(style.font_size), "color": style.text}
            self.panels, self.texts = [], []
            bones_axes = []
            for i in range(columns):
                ax = fig.add_axes((i / columns, 0.0, 1.0 / columns, 1.0))
                ax.set_axis_off()
                ax.set_xlim(box[0], box[2])
                ax.set_ylim(box[1], box[3])
                bones_axes.append(ax)
                at = offset_copy(
                    ax.transAxes,
                    fig=fig,
                    x=_pt(style.text_pad),
                    y=-_pt(style.text_pad),
                    units="points",
                )
                label = "frame" if overlay else self.labels[i]
                self.texts.append(
                    ax.text(0, 1, label, transform=at, ha="left", va="top", zorder=10, **font)
                )
                if i:  # a thin rule between panels
                    ax.axvline(
                        box[0], color="#bbbbbb", linewidth=_pt(max(1.0, size / 512)), clip_on=False
                    )
            if overlay:
                ax = bones_axes[0]
                self.panels = [
                    _Panel(ax, rig, style, colour=COLOURS[k % len(COLOURS)], marks=False)
                    for k in range(len(self.labels))
                ]
                handles = [
                    Line2D([], [], color=COLOURS[k % len(COLOURS)], linewidth=2 * _pt(1.5))
                    for k in range(len(self.labels))
                ]
                ax.legend(
                    handles,
                    self.labels,
                    loc="upper right",
                    prop={"family": "DejaVu Sans", "size": _pt(style.font_size)},
                    frameon=True,
                )
            else:
                self.panels = [_Panel(ax, rig, style) for ax in bones_axes]
            self.bones = [_Bones(ax, style) for ax in bones_axes]
            self.figure = fig

    def rgb(self, positions: Sequence[np.ndarray], bones: np.ndarray, frame: int) -> np.ndarray:
        """The frame as an ``(H, W, 3)`` uint8 image.

        Parameters
        ----------
        positions : one (n, 2) float array per method
        bones : (B, 2, 2) float, head and tail per bone
        frame : int, the animation frame (shown in the picture)
        """
        with matplotlib.style.context(_STYLE):
            for panel, pos in zip(self.panels, positions, strict=True):
                panel.update(pos)
            for b in self.bones:
                b.update(bones)
            for i, text in enumerate(self.texts):
                if self.overlay:
                    text.set_text(f"frame {frame}")
                else:
                    text.set_text(f"{self.labels[i]}, frame {frame}")
            self.canvas.draw()
            return np.array(np.asarray(self.canvas.buffer_rgba())[..., :3])

    def png(self, positions, bones, frame: int) -> bytes:
        """The frame as PNG bytes (8-bit RGB, no metadata)."""
        return encode_png(self.rgb(positions, bones, frame))


class GifWriter:
    """An animated GIF streamed to a temporary file, renamed into place by
    `close`: one frame at a time, looping forever, every frame quantized
    without dithering to the palette a median cut finds for the first."""

    def __init__(self, path: Path, width: int, height: int, fps: float):
        self.path = Path(path)
        self.tmp = temp_path(self.path)
        self.size = (width, height)
        self.palette = None
        # GIF delays are centiseconds; viewers treat less than 2 as slow.
        self.duration = 10 * max(2, int(round(100.0 / fps)))
        try:
            self.fh = open(self.tmp, "wb")
            self.fh.write(
                b"GIF89a"
                + width.to_bytes(2, "little")
                + height.to_bytes(2, "little")
                + b"\x00\x00\x00"  # no global colour table
                + b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
            )
        except OSError as exc:
            self.tmp.unlink(missing_ok=True)
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(path)) from exc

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
        try:
            self.fh.write(b"".join(data))
        except OSError as exc:
            self.abort()
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(self.path)) from exc

    def close(self) -> None:
        try:
            self.fh.write(b"\x3b")
            self.fh.close()
            os.replace(self.tmp, self.path)
        except OSError as exc:
            self.abort()
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(self.path)) from exc

    def abort(self) -> None:
        if not self.fh.closed:
            self.fh.close()
        self.tmp.unlink(missing_ok=True)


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
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()
