"""What `ccm compare` adds to a run of several method specs (SPEC §5, §7):
the side-by-side (or overlaid) compare frames ``OUT/compare/``, drawn by the
run beside the methods' own in the same render workers; the metrics, per chunk
and without holding frames; and at the end ``OUT/compare.gif`` (``--gif``:
the compare frames read back in order, one at a time), ``OUT/metrics.csv``,
``OUT/metrics.png`` and a summary table.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ccm_cli import metrics
from ccm_cli.errors import OutputError
from ccm_cli.files import atomic_write
from ccm_cli.output import frame_name, frame_width
from ccm_cli.run import PANEL_FOLDER

CSV_HEADER = "frame,method," + ",".join(metrics.NAMES) + "\n"


def _number(x: float) -> str:
    """Shortest round-trip text; empty where undefined."""
    return repr(float(x) + 0.0) if math.isfinite(x) else ""


class CompareOutputs:
    """What `compare` writes beyond the methods' frames, as the extras of a
    `run.Run`: the compare frames' renderer, the metrics fed chunk by chunk,
    and at the end the GIF, metrics.csv and metrics.png.

    Parameters
    ----------
    overlay : bool, every method's outline on one panel instead of side by side
    gif : bool, also write OUT/compare.gif
    """

    def __init__(self, *, overlay: bool = False, gif: bool = False):
        self.overlay = overlay
        self.gif = gif
        #: every file written here, for the manifest (the compare frames are
        #: the run's own outputs)
        self.files: list[Path] = []
        self.summaries: list[metrics.Summary] = []

    def manifest_options(self) -> dict:
        return {"overlay": self.overlay, "gif": self.gif}

    def start(self, run):
        """Called by the run once its frames have passed: returns the
        renderer of the compare frames (drawn by the run, in its workers)."""
        from ccm_cli import panels  # matplotlib: only once the frames have passed

        job = run.job
        self.job = job
        self.out = run.out
        self.folder = run.out / PANEL_FOLDER
        self.labels = [spec.text for spec in job.specs]
        self.width = frame_width(job.count)
        self.renderer = panels.compare_renderer(
            job.rig.parts,
            job.rig.kinds,
            self.labels,
            panels.union_box(run.views),
            size=run.options.size,
            overlay=self.overlay,
        )
        self.metrics = metrics.Metrics(job.rig)
        self.frames: list[np.ndarray] = []
        self.results: list[list[metrics.FrameMetrics]] = [[] for _ in job.specs]
        return self.renderer

    def chunk(self, chunk, keep, positions) -> None:
        """Fed by the run with every chunk it writes: the metrics of a chunk."""
        idx = np.nonzero(keep)[0]
        if not len(idx):
            return
        matches = self.metrics.matches(chunk.poses)[idx]
        for i, pos in enumerate(positions):
            self.results[i].append(self.metrics.measure(pos[idx], matches))
        self.frames.append(chunk.frames[idx])

    def finish(self) -> list[Path]:
        """Write the GIF, metrics.csv and metrics.png; return the files
        written (the summaries are kept in ``summaries``)."""
        frames = np.concatenate(self.frames) if self.frames else np.zeros(0, dtype=np.int64)
        if self.gif:
            self._write_gif(frames)
        joined = [
            {name: np.concatenate([getattr(m, name) for m in chunks]) for name in metrics.NAMES}
            for chunks in self.results
        ]
        rows = [CSV_HEADER]
        for f, frame in enumerate(frames.tolist()):
            for label, values in zip(self.labels, joined, strict=True):
                rows.append(
                    f"{frame},{_csv_field(label)},"
                    f"{_number(values['area_ratio'][f])},{_number(values['perimeter_ratio'][f])},"
                    f"{'true' if values['simple'][f] else 'false'},"
                    f"{_number(values['edge_distortion'][f])},"
                    f"{_number(values['sample_error'][f])}\n"
                )
        atomic_write(self.out / "metrics.csv", "".join(rows).encode())
        series = [{**v, "simple": v["simple"].astype(np.float64)} for v in joined]
        from ccm_cli import panels

        atomic_write(self.out / "metrics.png", panels.metrics_png(frames, self.labels, series))
        self.files += [self.out / "metrics.csv", self.out / "metrics.png"]
        self.summaries = [
            metrics.summarize(spec.text, spec.name, self.job.rig, chunks)
            for spec, chunks in zip(self.job.specs, self.results, strict=True)
        ]
        return self.files

    def _write_gif(self, frames: np.ndarray) -> None:
        """``OUT/compare.gif`` from the compare frames written, read back in
        order: the workers drew them in any order, and a GIF is a stream."""
        from PIL import Image

        from ccm_cli import panels

        gif = panels.GifWriter(
            self.out / "compare.gif",
            self.renderer.width,
            self.renderer.height,
            self.job.evaluator.animator.fps,
        )
        try:
            for frame in frames.tolist():
                path = self.folder / frame_name(frame, self.width, "png")
                try:
                    with Image.open(path) as image:
                        rgb = np.asarray(image.convert("RGB"))
                except OSError as exc:
                    raise OutputError(f"cannot read back: {exc}", file=str(path)) from exc
                gif.write(rgb)
            gif.close()
        except BaseException:
            gif.abort()
            raise
        self.files.append(gif.path)


def _csv_field(text: str) -> str:
    if any(c in text for c in ',"\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def summary_table(summaries: list[metrics.Summary]) -> str:
    """The end-of-run table: one row per method spec."""

    def num(x: float, fmt: str = ".4f") -> str:
        return format(x, fmt) if math.isfinite(x) else "-"

    head = (
        "method",
        "worst area",
        "mean area",
        "not simple",
        "worst sample error",
        "sampled positions",
    )
    rows = [
        (
            s.spec,
            num(s.worst_area),
            num(s.mean_area),
            f"{s.not_simple}/{s.frames}",
            num(s.worst_sample_error, ".4g"),
            str(s.input_positions),
        )
        for s in summaries
    ]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(cells) -> str:
        first = cells[0].ljust(widths[0])
        rest = "  ".join(c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))
        return f"{first}  {rest}"

    return "\n".join([line(head), *(line(r) for r in rows)])


def compare(
    rig_path,
    anim_path,
    methods: str,
    options,
    *,
    overlay: bool = False,
    gif: bool = False,
    warn=print,
    progress=None,
):
    """`ccm compare`: several method specs over one animation into
    ``options.out``, with the compare frames and metrics. Returns the
    `run.Run`; its ``extras.summaries`` hold one `metrics.Summary` per spec."""
    from ccm_cli import run as runs

    specs = runs.parse_methods(methods)
    runs.parse_formats(",".join(options.formats))
    job = runs.Job(str(rig_path), str(anim_path), specs, warn=warn)
    extras = CompareOutputs(overlay=overlay, gif=gif)
    run = runs.Run(
        job,
        options,
        command="compare",
        extras=extras,
        warn=warn,
        progress=progress or runs.Progress(),
    )
    run.execute()
    return run
