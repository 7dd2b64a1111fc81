"""What `ccm compare` adds to a run of several method specs (the README's Commands, §7):
the side-by-side (or overlaid) compare frames ``OUT/compare/``, drawn by the
run beside the methods' own in the same render workers; the metrics, per chunk
and without holding frames; and at the end ``OUT/compare.gif`` (``--gif``:
the compare frames read back in order, one at a time), ``OUT/metrics.csv``,
``OUT/metrics.png`` and a summary table.
"""

from __future__ import annotations

import io
import math
import os
import re
from pathlib import Path

import numpy as np

from ccm_cli import files, metrics
from ccm_cli.errors import OutputError, UsageError
from ccm_cli.files import atomic_write
from ccm_cli.output import frame_name, frame_width
from ccm_cli.render import union_box
from ccm_cli.run import PANEL_FOLDER

CSV_HEADER = "frame,method," + ",".join(metrics.NAMES) + "\n"


def _number(x: float) -> str:
    """Shortest round-trip text; empty where undefined."""
    return repr(float(x) + 0.0) if math.isfinite(x) else ""


class CompareOutputs:
    """What `compare` writes beyond the methods' frames, as the extras of a
    `run.Run`: the compare frames' renderer, the metrics fed chunk by chunk,
    and at the end the GIF, metrics.csv, metrics.png and the page
    ``OUT/index.html`` (a ``--frames`` shard writes its metrics as
    ``metrics_AAAAA-BBBBB.csv`` instead, which `merge` joins into all of them).

    ``ccm deform --html`` / ``--gif`` use the same extras with ``panels`` off:
    no compare frames and no metrics files; the page (``index.html``, for a
    shard ``index_AAAAA-BBBBB.html``) and the GIF of the method's PNG frames
    (``OUT/<label>/animation.gif``, ``animation_AAAAA-BBBBB.gif``).

    Parameters
    ----------
    overlay : bool, every method's outline on one panel instead of side by side
    gif : bool, also write OUT/compare.gif
    panels : bool, the compare frames and metrics files (``compare``) or not (``deform``)
    page : bool, write the HTML page
    """

    def __init__(
        self, *, overlay: bool = False, gif: bool = False, panels: bool = True, page: bool = True
    ):
        self.overlay = overlay
        self.gif = gif
        self.panels = panels
        self.page = page
        #: every file written here, for the manifest (the compare frames are
        #: the run's own outputs)
        self.files: list[Path] = []
        self.summaries: list[metrics.Summary] = []

    def manifest_options(self) -> dict:
        if not self.panels:
            return {"html": self.page, "gif": self.gif}
        return {"overlay": self.overlay, "gif": self.gif}

    def start(self, run):
        """Called by the run once its frames have passed: returns the
        renderer of the compare frames (drawn by the run, in its workers), or
        None without ``panels``."""
        job = run.job
        self.job = job
        self.run = run
        self.out = run.out
        self.folder = run.out / PANEL_FOLDER
        self.labels = [spec.text for spec in job.specs]
        self.width = frame_width(job.count)
        self.view = union_box(run.views)
        self.renderer = None
        if self.panels:
            from ccm_cli import panels  # matplotlib: only once the frames have passed

            self.renderer = panels.compare_renderer(
                job.rig.parts,
                job.rig.kinds,
                self.labels,
                self.view,
                size=run.options.size,
                overlay=self.overlay,
                names=[spec.name for spec in job.specs],
                rest=job.rig.rest,
                clusters=job.clusters,
                markers=run.options.markers,
            )
        self.fps = job.evaluator.animator.fps
        self.shard = None if run.frames == (0, job.count) else run.frames
        self.metrics = metrics.Metrics(job.rig)
        self.frames: list[np.ndarray] = []
        self.results: list[list[metrics.FrameMetrics]] = [[] for _ in job.specs]
        self.collector = None
        if self.page and (self.shard is None or not self.panels):
            from ccm_cli.html.compare import Collector

            self.collector = Collector(job, run.frames)
        return self.renderer

    def chunk(self, chunk, keep, positions) -> None:
        """Fed by the run with every chunk it writes: the metrics of a chunk,
        and the page's frames."""
        idx = np.nonzero(keep)[0]
        if not len(idx):
            return
        matches = self.metrics.matches(chunk.poses)[idx]
        for i, pos in enumerate(positions):
            name = self.job.specs[i].name
            self.results[i].append(self.metrics.measure(pos[idx], matches, name))
        self.frames.append(chunk.frames[idx])
        if self.collector is not None:
            self.collector.feed(chunk, keep, positions)

    def finish(self) -> list[Path]:
        """Write metrics.csv, metrics.png, the GIF and the page (a ``--frames``
        shard: ``metrics_AAAAA-BBBBB.csv`` alone, which `merge` joins); return
        the files written (the summaries are kept in ``summaries``)."""
        frames = np.concatenate(self.frames) if self.frames else np.zeros(0, dtype=np.int64)
        joined = [
            {name: np.concatenate([getattr(m, name) for m in chunks]) for name in metrics.NAMES}
            for chunks in self.results
        ]
        self.summaries = [
            metrics.summarize(spec.text, spec.name, self.job.rig, chunks)
            for spec, chunks in zip(self.job.specs, self.results, strict=True)
        ]
        report = self.run.report
        if self.panels and self.shard is not None:
            path = self.out / metrics_name(self.shard, self.width)
            atomic_write(path, metrics_csv(frames, self.labels, joined))
            self.files.append(path)
            return self.files
        steps = [self.panels, self.gif, self.collector is not None]
        what = [w for w, on in zip(("metrics", "GIF", "page"), steps, strict=True) if on]
        if not what:
            return self.files
        with report.stage("drawing " + " / ".join(what), sum(steps)) as bar:
            if self.panels:
                self.files += write_whole(self.out, frames, self.labels, joined)
                bar.update(1)
            if self.gif:
                self.files.append(self._gif(frames))
                bar.update(1)
            if self.collector is not None:
                self.files.append(self._page(frames, joined))
                bar.update(1)
        return self.files

    def _gif(self, frames) -> Path:
        if self.panels:
            return write_gif(self.out, frames, self.width, self.fps)
        spec = self.job.specs[0]
        name = "animation.gif"
        if self.shard is not None:
            start, stop = self.shard
            name = f"animation_{start:0{self.width}d}-{stop:0{self.width}d}.gif"
        return write_gif(
            self.out,
            frames,
            self.width,
            self.fps,
            folder=self.out / spec.label,
            target=self.out / spec.label / name,
        )

    def _page(self, frames, joined) -> Path:
        from ccm_cli.html.compare import page_bytes, page_name

        data = self.collector.data(
            self.view,
            frames,
            joined,
            self.summaries,
            title=page_title(self.job, "compare" if self.panels else "deform"),
            command=page_subtitle(self.job),
        )
        path = self.out / page_name(self.run.frames, self.job.count, self.width)
        atomic_write(path, page_bytes(data))
        return path


def page_subtitle(job) -> str:
    """``rig.json, anim.json: 85 frames at 24 fps``, under a page's title."""
    fps = job.evaluator.animator.fps
    return (
        f"{Path(job.rig_path).name}, {Path(job.anim_path).name}: {job.count} frames at "
        f"{fps:g} fps; methods {', '.join(spec.text for spec in job.specs)}"
    )


def page_title(job, command: str) -> str:
    """``ccm compare: figure``."""
    return f"ccm {command}: {job.rig.name}"


def metrics_name(frames: tuple[int, int], width: int) -> str:
    """``metrics_AAAAA-BBBBB.csv``: the metrics of a ``--frames A:B`` shard."""
    start, stop = frames
    return f"metrics_{start:0{width}d}-{stop:0{width}d}.csv"


def metrics_csv(frames: np.ndarray, labels: list, joined: list) -> bytes:
    """The rows of metrics.csv: a frame's methods in spec order, frames in order."""
    rows = [CSV_HEADER]
    for f, frame in enumerate(frames.tolist()):
        for label, values in zip(labels, joined, strict=True):
            rows.append(
                f"{frame},{_csv_field(label)},"
                f"{_number(values['area_ratio'][f])},{_number(values['perimeter_ratio'][f])},"
                f"{'true' if values['simple'][f] else 'false'},"
                f"{_number(values['edge_distortion'][f])},"
                f"{_number(values['sample_error'][f])}\n"
            )
    return "".join(rows).encode()


def write_whole(out: Path, frames: np.ndarray, labels: list, joined: list) -> list[Path]:
    """``metrics.csv`` and ``metrics.png`` of a whole run."""
    from ccm_cli import panels

    atomic_write(out / "metrics.csv", metrics_csv(frames, labels, joined))
    series = [{**v, "simple": v["simple"].astype(np.float64)} for v in joined]
    names = [label.split(":")[0] for label in labels]
    atomic_write(out / "metrics.png", panels.metrics_png(frames, labels, series, names))
    return [out / "metrics.csv", out / "metrics.png"]


def write_gif(
    out: Path, frames: np.ndarray, width: int, fps: float, *, folder=None, target=None
) -> Path:
    """``OUT/compare.gif`` from the compare frames written (or ``target`` from
    the PNG frames in ``folder``), read back in order: the workers drew them
    in any order, and a GIF is a stream."""
    from PIL import Image

    from ccm_cli import panels

    folder = out / PANEL_FOLDER if folder is None else folder
    target = out / "compare.gif" if target is None else target
    gif = None
    try:
        for frame in frames.tolist():
            path = folder / frame_name(frame, width, "png")
            try:
                data = files.read_regular(path, error=OutputError)
                with Image.open(io.BytesIO(data), formats=["PNG"]) as image:
                    rgb = np.asarray(image.convert("RGB"))
            except OSError as exc:
                raise OutputError(f"cannot read back: {exc}", file=str(path)) from exc
            if gif is None:
                gif = panels.GifWriter(target, rgb.shape[1], rgb.shape[0], fps)
            gif.write(rgb)
        if gif is None:
            raise OutputError("no PNG frames to make a GIF of", file=str(target))
        gif.close()
    except BaseException:
        if gif is not None:
            gif.abort()
        raise
    return gif.path


def read_metrics_csv(data: bytes, labels: list, *, file: str):
    """Parse metrics.csv text back into ``(frames, joined)`` as `metrics_csv`
    wrote them (shortest round-trip floats read back exactly)."""
    import csv

    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    if not rows or ",".join(rows[0]) + "\n" != CSV_HEADER:
        raise UsageError(f"{file}: not a ccm metrics table (expected {CSV_HEADER.strip()!r})")
    body = rows[1:]
    m = len(labels)
    if len(body) % m or any(row[1] != labels[i % m] for i, row in enumerate(body)):
        raise UsageError(f"{file}: its methods are not {', '.join(labels)}")
    frames = np.array([int(row[0]) for row in body[::m]], dtype=np.int64)

    def number(cell: str) -> float:
        return float(cell) if cell else float("nan")

    joined = []
    for i in range(m):
        mine = body[i::m]
        joined.append(
            {
                "area_ratio": np.array([number(r[2]) for r in mine]),
                "perimeter_ratio": np.array([number(r[3]) for r in mine]),
                "simple": np.array([r[4] == "true" for r in mine]),
                "edge_distortion": np.array([number(r[5]) for r in mine]),
                "sample_error": np.array([number(r[6]) for r in mine]),
            }
        )
    return frames, joined


def _csv_field(text: str) -> str:
    if any(c in text for c in ',"\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def summary_table(summaries: list[metrics.Summary]) -> str:
    """The end-of-run table: one row per method spec. Area changes are the
    ratio farthest from 1, as a signed percentage of the bind area (a loss
    or a gain); sample errors are in rig units, against each method's own
    samples (`metrics.Metrics.own_targets`)."""

    def num(x: float, fmt: str = ".4f") -> str:
        return format(x, fmt) if math.isfinite(x) else "-"

    def change(x: float) -> str:
        return f"{100 * (x - 1):+.2f}%" if math.isfinite(x) else "-"

    head = (
        "method",
        "worst area change",
        "mean area (x bind)",
        "not simple",
        "worst own-sample error (rig units)",
        "sampled positions",
    )
    rows = [
        (
            s.spec,
            change(s.worst_area),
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


def compare(rig_path, anim_path, methods: str, options, *, outputs=None, report=None):
    """`ccm compare`: several method specs over one animation into
    ``options.out``, with the compare frames and metrics (``outputs``, a
    `CompareOutputs`: side by side by default). Returns the `run.Run`; its
    ``extras.summaries`` hold one `metrics.Summary` per spec."""
    from ccm_cli import run as runs

    report = report or runs.SILENT
    specs = runs.parse_methods(methods)
    runs.parse_formats(",".join(options.formats))
    job = runs.Job(str(rig_path), str(anim_path), specs, warn=report.warn)
    extras = outputs or CompareOutputs()
    run = runs.Run(job, options, command="compare", extras=extras, report=report)
    run.execute()
    return run


def merge(rig_path, anim_path, methods: str, options, *, outputs=None, report=None):
    """Join the ``--frames`` shards of one compare run in ``options.out``
    into what the whole run writes: ``metrics.csv``, ``metrics.png``,
    ``compare.gif`` (with ``gif``), each method's ``vertices.npy`` (where the
    shards wrote npy) and ``manifest.json``, byte for byte; the shards'
    metrics tables, npy pieces and manifests, now joined, are removed.

    The shards must be complete runs of the same inputs and options
    (``outputs``: the `CompareOutputs` they had) that together cover every
    frame once. Returns the summaries, one per spec.
    """
    from ccm_cli import manifest as manifests
    from ccm_cli import run as runs

    report = report or runs.SILENT
    outputs = outputs or CompareOutputs()
    gif = outputs.gif
    specs = runs.parse_methods(methods)
    formats = runs.parse_formats(",".join(options.formats))
    job = runs.Job(str(rig_path), str(anim_path), specs, warn=report.warn)
    out = Path(options.out)
    whole = manifests.Manifest.for_job(
        out,
        job,
        command="compare",
        frames=(0, job.count),
        options={**runs.run_manifest_options(options, formats), **outputs.manifest_options()},
    )
    shards = _shards(whole, job.count)
    whole.views = shards[0][1].get("views")
    width = frame_width(job.count)
    labels = [spec.text for spec in specs]
    with files.FolderLock(out) as lock:
        lock.acquire()
        pieces = [
            read_metrics_csv(
                files.read_regular(out / metrics_name(frames, width), error=UsageError),
                labels,
                file=str(out / metrics_name(frames, width)),
            )
            for frames, _ in shards
        ]
        frames = np.concatenate([p[0] for p in pieces])
        joined = [
            {name: np.concatenate([p[1][i][name] for p in pieces]) for name in metrics.NAMES}
            for i in range(len(specs))
        ]
        own = _own_errors(job, frames, joined)
        summaries = [
            metrics.summarize(
                spec.text,
                spec.name,
                job.rig,
                [metrics.FrameMetrics(**values, own_sample_error=mine)],
            )
            for spec, values, mine in zip(specs, joined, own, strict=True)
        ]
        with report.stage("drawing metrics" + (" / GIF" if gif else "") + " / page", 3) as bar:
            written = write_whole(out, frames, labels, joined)
            bar.update(1)
            if gif:
                written.append(write_gif(out, frames, width, job.evaluator.animator.fps))
            bar.update(1)
            if outputs.page:
                written.append(_merged_page(out, job, whole, frames, joined, summaries))
            bar.update(1)
        known, listed = {}, []
        for (start, stop), data in shards:
            reusable = whole.known(data)
            for rel in data["files"]:
                if rel != metrics_name((start, stop), width) and not _npy_piece(rel):
                    listed.append(out / rel)
                    known[out / rel] = reusable.get(rel)
        if "npy" in formats:
            written += _join_npy(out, specs, shards, job)
        whole.finish(listed + written, known)
        for (start, stop), data in shards:
            for rel in data["files"]:
                if rel == metrics_name((start, stop), width) or _npy_piece(rel):
                    (out / rel).unlink(missing_ok=True)
            (out / manifests.manifest_name((start, stop), job.count, width)).unlink()
    return summaries


def _merged_page(out: Path, job, whole, frames, joined, summaries) -> Path:
    """``index.html`` of the merged run: what the whole run's page holds, its
    frames evaluated again (the same bits, `pipeline`), its view box from
    the shards' manifests."""
    from ccm_cli.html.compare import PAGE, Collector, page_bytes

    views = whole.views
    if views is None:
        boxes = job.scan((0, job.count), views=True)
    else:
        boxes = [views[spec.label] for spec in job.specs]
    collector = Collector(job, (0, job.count))
    for chunk, keep, positions in job.evaluator.run(0, job.count):
        collector.feed(chunk, keep, positions)
    data = collector.data(
        union_box(boxes),
        frames,
        joined,
        summaries,
        title=page_title(job, "compare"),
        command=page_subtitle(job),
    )
    atomic_write(out / PAGE, page_bytes(data))
    return out / PAGE


def _own_errors(job, frames: np.ndarray, joined: list) -> list[np.ndarray]:
    """Each method's error against its own samples at ``frames`` (the summary's,
    which metrics.csv does not hold): the frames at sampled poses evaluated
    again, the others NaN."""
    measure = metrics.Metrics(job.rig)
    own = [np.full(len(frames), np.nan) for _ in job.specs]
    sampled = np.zeros(len(frames), dtype=bool)
    for values in joined:
        sampled |= np.isfinite(values["sample_error"])
    where = {int(f): i for i, f in enumerate(frames.tolist())}
    for frame in frames[sampled].tolist():
        for chunk, keep, positions in job.evaluator.run(frame, frame + 1):
            idx = np.nonzero(keep)[0]
            matches = measure.matches(chunk.poses)[idx]
            for m, (spec, pos) in enumerate(zip(job.specs, positions, strict=True)):
                values = measure.measure(pos[idx], matches, spec.name)
                own[m][where[frame]] = values.own_sample_error[0]
    return own


def _npy_piece(rel: str) -> bool:
    """Whether ``rel`` is a method's ``vertices_AAAAA-BBBBB.npy`` shard."""
    return re.fullmatch(r"[^/]+/vertices_\d+-\d+\.npy", rel) is not None


def _shards(whole, count: int) -> list:
    """The complete shard manifests of ``whole``'s run in its folder, in
    frame order, covering every frame once; a `UsageError` saying what is
    missing otherwise."""
    from ccm_cli import manifest as manifests

    found = []
    for name in sorted(os.listdir(whole.out)) if whole.out.is_dir() else []:
        match = manifests.MANIFEST_NAME.fullmatch(name)
        if not match or not match.group(1):
            continue
        data = manifests.read(whole.out / name)
        diff = manifests.differences(data["run"], whole.run)  # frame ranges aside
        if diff:
            raise UsageError(f"{name} is a shard of another run ({'; '.join(diff)})")
        frames = tuple(data["run"].get("frames", ()))
        if not data.get("complete"):
            raise UsageError(f"{name}: that shard did not finish; run it again with --resume")
        found.append((frames, data))
    found.sort(key=lambda item: item[0])
    if not found:
        raise UsageError(
            f"no compare shards in {str(whole.out)!r}: expected manifest_AAAAA-BBBBB.json "
            "files written by runs with --frames"
        )
    expected = 0
    for (start, stop), _ in found:
        if start != expected:
            what = "overlap" if start < expected else f"frames {expected} to {start - 1} missing"
            raise UsageError(f"the shards in {str(whole.out)!r} do not join up: {what}")
        expected = stop
    if expected != count:
        raise UsageError(
            f"the shards in {str(whole.out)!r} do not join up: frames {expected} to "
            f"{count - 1} missing"
        )
    return found


def _join_npy(out: Path, specs, shards, job) -> list[Path]:
    """Each method's ``vertices.npy`` from its shards' pieces, in frame order."""
    from ccm_cli import run as runs
    from ccm_cli.output import NpyWriter

    written = []
    for spec in specs:
        folder = out / spec.label
        npy = NpyWriter(folder / "vertices.npy", job.count, job.rig.n)
        try:
            for frames, _ in shards:
                piece = folder / runs.npy_name(frames, job.count)
                if not files.is_regular(piece):
                    raise UsageError(f"{str(piece)!r}: missing; expected the shard's npy")
                data = np.load(piece, mmap_mode="r", allow_pickle=False)
                if data.shape != (frames[1] - frames[0], job.rig.n, 2):
                    raise UsageError(f"{str(piece)!r}: shape {data.shape}, not the shard's")
                npy.write(frames[0], np.asarray(data))
            npy.close()
        except BaseException:
            npy.abort()
            raise
        written.append(npy.path)
    return written
