"""`ccm compare RIG ANIM --methods ...`: several method specs over one
animation, side by side, with quality metrics (SPEC §5, §7).

Each spec's folder is exactly what `ccm deform` writes for it (the same
`runner.Job` two-pass run). The side-by-side frames ``OUT/compare/`` are drawn
by `runner.write_frames` beside the methods' own, in the same render workers;
its chunk hook adds, per chunk and without holding frames, the metrics. At the
end come ``OUT/compare.gif`` (``--gif``: the compare frames read back in
order, one at a time), ``OUT/metrics.csv``, ``OUT/metrics.png`` and a summary
on stdout.
"""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np
from PIL import Image

from ccm_cli import metrics, panels, runner
from ccm_cli.commands.options import check_size, run_options, start_manifest, warn
from ccm_cli.errors import OutputError
from ccm_cli.files import atomic_write
from ccm_cli.output import frame_name, frame_width

CSV_HEADER = "frame,method," + ",".join(metrics.NAMES) + "\n"


def _number(x: float) -> str:
    """Shortest round-trip text; empty where undefined."""
    return repr(float(x) + 0.0) if math.isfinite(x) else ""


class CompareOutputs:
    """What `compare` writes beyond the frames: the metrics, fed chunk by
    chunk, and at the end the GIF, metrics.csv and metrics.png.

    Parameters
    ----------
    job : runner.Job, scanned
    out : Path
    views : list of view boxes, one per method (from `Job.scan`)
    size : int, panel size in pixels
    overlay, gif : bool
    """

    def __init__(self, job, out: Path, views, *, size: int, overlay: bool, gif: bool):
        self.job = job
        self.out = out
        #: every file written here, for the manifest (the compare frames are
        #: runner.write_frames' outputs)
        self.files: list[Path] = []
        self.folder = out / runner.PANEL_FOLDER  # made and filled by runner.write_frames
        self.labels = [spec.text for spec in job.specs]
        self.width = frame_width(job.count)
        #: draws the compare frames (in runner.write_frames, so in the workers)
        self.renderer = panels.compare_renderer(
            job.rig.parts,
            job.rig.kinds,
            self.labels,
            panels.union_box(views),
            size=size,
            overlay=overlay,
        )
        self.metrics = metrics.Metrics(job.rig)
        self.frames: list[np.ndarray] = []
        self.results: list[list[metrics.FrameMetrics]] = [[] for _ in job.specs]
        self.gif = gif

    def chunk(self, chunk, keep, positions) -> None:
        """The `runner.write_frames` hook: the metrics of a chunk."""
        idx = np.nonzero(keep)[0]
        if not len(idx):
            return
        matches = self.metrics.matches(chunk.poses)[idx]
        for i, pos in enumerate(positions):
            self.results[i].append(self.metrics.measure(pos[idx], matches))
        self.frames.append(chunk.frames[idx])

    def finish(self) -> list[metrics.Summary]:
        """Write the GIF, metrics.csv and metrics.png; return the summaries."""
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
        atomic_write(self.out / "metrics.png", panels.metrics_png(frames, self.labels, series))
        self.files += [self.out / "metrics.csv", self.out / "metrics.png"]
        return [
            metrics.summarize(spec.text, spec.name, self.job.rig, chunks)
            for spec, chunks in zip(self.job.specs, self.results, strict=True)
        ]

    def _write_gif(self, frames: np.ndarray) -> None:
        """``OUT/compare.gif`` from the compare frames written, read back in
        order: the workers drew them in any order, and a GIF is a stream."""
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


@click.command("compare")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
@click.option(
    "--methods",
    default="lbs,psd,ccm",
    show_default=True,
    help="Comma-separated method specs, e.g. lbs,dqs,ccm:tension=0.5,ccm.",
)
@run_options(size_help="PNG size per panel (longer side, px).")
@click.option(
    "--overlay", is_flag=True, help="Draw every method's outline on one panel, one colour each."
)
@click.option("--gif", is_flag=True, help="Also write OUT/compare.gif of the compare frames.")
def command(rig, anim, methods, out, fmt, frames, size, jobs, resume, overlay, gif):
    """Compare deformation methods on RIG and ANIM, side by side, with metrics.

    Writes each spec's frames as `ccm deform` does (OUT/<label>/), the methods
    side by side at one scale in OUT/compare/frame_NNNNN.png, OUT/metrics.csv
    (area and perimeter ratios, simplicity, edge distortion and sample error
    per frame and method), OUT/metrics.png, and with --gif OUT/compare.gif of
    the frames written. Prints a summary per method at the end.
    """
    specs = runner.parse_methods(methods)
    formats_ = runner.parse_formats(fmt)
    size = check_size(size)
    job = runner.Job(rig, anim, specs, warn=warn)
    frame_range = runner.parse_frames(frames, job.count)
    out = Path(out)
    runner.check_outputs_apart(out, [s.label for s in specs] + ["compare"], [rig, anim])
    show = runner.show_progress()
    manifest, resuming = start_manifest(
        out,
        job,
        command="compare",
        frames=frame_range,
        options={"formats": list(formats_), "size": size, "overlay": overlay, "gif": gif},
        resume=resume,
        warn=warn,
    )
    views, npys = runner.check_frames(job, out, formats_, frame_range, show=show, views=True)
    outputs = CompareOutputs(job, out, views, size=size, overlay=overlay, gif=gif)
    files = runner.write_frames(
        job,
        out,
        views,
        formats_,
        frame_range,
        size=size,
        show=show,
        extra=outputs.chunk,
        jobs=jobs,
        resume=resuming,
        npys=npys,
        begin=manifest.begin,
        panels=outputs.renderer,
    )
    summaries = outputs.finish()
    manifest.finish(files + outputs.files, {npy.path: npy.sha256 for npy in npys})
    start, stop = frame_range
    click.echo(summary_table(summaries))
    click.echo(
        f"ccm: compared {len(specs)} methods over frames {start} to {stop - 1}; wrote {out}",
        err=True,
    )
