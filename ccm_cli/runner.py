"""The batch job behind `ccm deform` (and `ccm compare`): load, check every
frame, then write.

A run makes two passes over the animation. The first evaluates the frames of
every method, checking preconditions and finiteness and gathering the view box
(SPEC §5: computed from every frame, also under ``--frames``); nothing is
written until it has passed, so an error in frame 900 leaves no output. The
second pass evaluates the chosen frames again and draws them: evaluating twice
keeps memory bounded where holding all frames would not.

Outputs that need no view box take the short road. ``vertices.npy`` is written
during the first pass, into its temporary file (removed if a check fails), and
renamed into place once every frame has passed; a run that draws no SVG or PNG
checks only the frames it writes, and a run that writes only npy makes no
second pass at all.
"""

from __future__ import annotations

import os
import re
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import click
import numpy as np

from ccm_cli import files, pipeline
from ccm_cli.errors import UsageError
from ccm_cli.output import NpyWriter, frame_name, frame_width

FORMATS = ("svg", "png", "csv", "npy")

#: Formats drawn with the view box; the others need no first look at every frame.
DRAWN = ("svg", "png")
#: Formats written frame by frame (in pass two).
FRAMED = ("svg", "png", "csv")
#: The folder of the compare frames (``write_frames(panels=...)``).
PANEL_FOLDER = "compare"


def parse_formats(text: str) -> tuple:
    items = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise UsageError(
            f"--format {text!r}: expected a comma-separated list of {', '.join(FORMATS)}"
        )
    return tuple(dict.fromkeys(items))


def parse_methods(text: str, option: str = "--methods") -> list:
    """``lbs,psd,ccm:tension=0.5`` -> method specs."""
    items = [t.strip() for t in text.split(",")]
    if any(not t for t in items):
        raise UsageError(f"{option} {text!r}: expected comma-separated method specs")
    return pipeline.parse_specs(items)


def parse_frames(text: str | None, count: int) -> tuple[int, int]:
    """``A:B`` -> the clamped range ``A <= n < B`` of an animation of ``count`` frames."""
    if text is None:
        return 0, count
    a, colon, b = text.partition(":")
    if not colon:
        raise UsageError(f"--frames {text!r}: expected A:B (either side may be left out)")
    try:
        start = int(a) if a.strip() else 0
        stop = int(b) if b.strip() else count
    except ValueError:
        raise UsageError(f"--frames {text!r}: expected whole frame numbers A:B") from None
    start, stop = max(start, 0), min(stop, count)
    if start >= stop:
        raise UsageError(
            f"--frames {text!r}: no frames in range (the animation has frames 0 to {count - 1})"
        )
    return start, stop


def show_progress() -> bool:
    """Progress bars on a terminal only: not when piped, not in CI logs."""
    return sys.stderr.isatty() and not os.environ.get("CI")


@contextmanager
def progress(length: int, label: str, enabled: bool):
    if not enabled:

        class _Null:
            def update(self, n):
                pass

        yield _Null()
        return
    with click.progressbar(length=length, label=label, file=sys.stderr) as bar:
        yield bar


@dataclass
class Job:
    """A loaded, checked job: rig, animation and method specs."""

    rig_path: str
    anim_path: str
    specs: list
    warn: object = print
    loaded_rig: object = None  # the formats.Rig of rig_path, if loaded already
    evaluator: pipeline.Evaluator = field(init=False)

    def __post_init__(self):
        rig, animator = pipeline.load(self.rig_path, self.anim_path, rig=self.loaded_rig)
        methods = [spec.build(rig) for spec in self.specs]
        seen = set()
        for method in methods:
            for w in method.warnings:
                if w not in seen:
                    seen.add(w)
                    self.warn(w)
        self.evaluator = pipeline.Evaluator(rig, animator, methods, anim_file=self.anim_path)

    @property
    def rig(self):
        return self.evaluator.rig

    @property
    def count(self) -> int:
        return self.evaluator.count

    def scan(self, *, show: bool = False, views: bool = True, frames=None, npys=()) -> list:
        """Pass one: check every frame and return each method's view box.

        With ``views=False`` (nothing is drawn) it checks only ``frames``
        (``A <= n < B``, default all) and returns None. ``npys``, one
        `NpyWriter` per method, receive the frames ``A <= n < B`` as they pass.
        """
        start, stop = (0, self.count) if frames is None else frames
        first, last = (0, self.count) if views else (start, stop)
        m = len(self.specs)
        lo = np.full((m, 2), np.inf)
        hi = np.full((m, 2), -np.inf)
        with progress(last - first, "checking", show) as bar:
            for chunk, keep, positions in self.evaluator.run(first, last):
                if views:
                    # Bones are drawn too: their segments bound every method's box.
                    segments = self.rig.skeleton.segments(chunk.world)
                    seg_lo, seg_hi = _axis_bounds(segments, np.min), _axis_bounds(segments, np.max)
                    for i, pos in enumerate(positions):
                        lo[i] = np.minimum(lo[i], np.minimum(_axis_bounds(pos, np.min), seg_lo))
                        hi[i] = np.maximum(hi[i], np.maximum(_axis_bounds(pos, np.max), seg_hi))
                if npys:
                    inside = (chunk.frames >= start) & (chunk.frames < stop)
                    if inside.any():
                        a, b = _span(inside)
                        for npy, pos in zip(npys, positions, strict=True):
                            npy.write(int(chunk.frames[a]) - start, pos[a:b])
                bar.update(int(keep.sum()))
        for npy in npys:
            npy.drain()
        if not views:
            return None
        from ccm_cli.render import view_box

        return [view_box(lo[i], hi[i]) for i in range(m)]


def _axis_bounds(points: np.ndarray, reduce) -> np.ndarray:
    """``reduce`` of the x and of the y coordinates of ``(..., 2)`` points.

    One strided pass per coordinate: numpy's reduction over all leading axes of
    an interleaved array runs an order of magnitude slower."""
    return np.array([reduce(points[..., 0]), reduce(points[..., 1])])


def _span(mask: np.ndarray) -> tuple[int, int]:
    """``(a, b)`` with ``mask`` true exactly on ``a <= i < b`` (a contiguous range)."""
    idx = np.flatnonzero(mask)
    return int(idx[0]), int(idx[-1]) + 1


def npy_name(frames: tuple[int, int], count: int) -> str:
    """``vertices.npy``, or ``vertices_AAAAA-BBBBB.npy`` for a shard."""
    start, stop = frames
    if (start, stop) == (0, count):
        return "vertices.npy"
    width = frame_width(count)
    return f"vertices_{start:0{width}d}-{stop:0{width}d}.npy"


def check_frames(job: Job, out: Path, formats: tuple, frames, *, show: bool, views: bool):
    """Pass one of a run into ``out``: `Job.scan`, with each method's npy
    written on the way when ``formats`` asks for it.

    Returns ``(views, npys)``: the view boxes (None unless ``views``) and the
    open `NpyWriter` per method, for `write_frames` to finish. If a check
    fails, the npy temporaries and any folder made for them are removed, so
    the run leaves nothing behind.
    """
    made: list[Path] = []
    npys: list[NpyWriter] = []
    try:
        if "npy" in formats:
            name = npy_name(frames, job.count)
            for spec in job.specs:
                folder = out / spec.label
                files.make_folder(folder, made)
                npys.append(NpyWriter(folder / name, frames[1] - frames[0], job.rig.n))
        found = job.scan(show=show, views=views, frames=frames, npys=npys)
    except BaseException:
        for npy in npys:
            npy.abort()
        for folder in reversed(made):
            try:
                folder.rmdir()
            except OSError:
                pass
        raise
    return found, npys


#: Files `compare` writes at the top of OUT.
TOP_LEVEL_OUTPUTS = ("metrics.csv", "metrics.png", "manifest.json", "compare.gif")


def check_outputs_apart(out: Path, folders, inputs) -> None:
    """Refuse a run whose outputs would overwrite one of its inputs."""
    out = Path(out).resolve()
    for path in inputs:
        try:
            rel = Path(path).resolve().relative_to(out)
        except ValueError:
            continue
        top = len(rel.parts) == 1 and (
            rel.name in TOP_LEVEL_OUTPUTS or re.fullmatch(r"manifest_\d+-\d+\.json", rel.name)
        )
        framed = (
            len(rel.parts) == 2
            and rel.parts[0] in folders
            and rel.name.startswith(("frame_", "vertices"))
        )
        if top or framed:
            raise UsageError(f"output {str(out / rel)!r} would overwrite input {str(path)!r}")


def write_frames(
    job: Job,
    out: Path,
    views: list,
    formats: tuple,
    frames: tuple[int, int],
    *,
    size: int = 512,
    show: bool = False,
    extra=None,
    jobs: int | None = None,
    resume: bool = False,
    npys=(),
    begin=None,
    panels=None,
) -> list[Path]:
    """Pass two: write the frames ``A <= n < B`` of every method into
    ``out/<label>/``. ``extra(chunk, keep, positions)`` is called per chunk for
    outputs spanning methods (compare). ``jobs`` worker processes draw the
    SVG/PNG/CSV frames (default: one per core; 1 draws in-process, as do runs
    too short to repay starting workers). With ``resume``, frames whose files
    all exist already (every method, every format: writes are atomic, so a
    file that exists is whole) are not drawn again. ``npys`` are the npy
    writers `check_frames` filled (npy is written in pass one), renamed into
    place here. ``panels`` (`panels.SideBySide` or `panels.Overlay`) draws
    the compare frames ``out/compare/frame_NNNNN.png`` alongside, in the same
    workers. Returns every file of the method folders (and of ``compare/``)
    that the run wrote or kept."""
    start, stop = frames
    width = frame_width(job.count)
    framed = [f for f in formats if f in FRAMED]
    folders = [out / spec.label for spec in job.specs]
    panel_folder = out / PANEL_FOLDER if panels is not None else None
    if "npy" in formats and not npys:
        raise ValueError("npy is written by check_frames: pass its writers as npys")
    outputs = [
        folder / frame_name(f, width, ext)
        for folder in folders
        for f in range(start, stop)
        for ext in framed
    ]
    if panel_folder is not None:
        outputs += [panel_folder / frame_name(f, width, "png") for f in range(start, stop)]
    drawn = folders + ([panel_folder] if panel_folder is not None else [])
    try:
        for folder in drawn:
            files.make_folder(folder)
        if resume:
            # Temporary files of the interrupted run (killed before it could
            # clean up); this run's own npy temporaries are kept.
            own = {npy.tmp for npy in npys}
            for folder in drawn + [out]:
                for path in folder.glob(f"{files.TEMP_PREFIX}*"):
                    if path not in own:
                        path.unlink(missing_ok=True)
        outputs += [npy.path for npy in npys]
        if begin is not None:
            begin()
        if framed or extra is not None or panels is not None:
            panel = (panels, panel_folder) if panels is not None else None
            _draw(job, folders, views, framed, frames, size, show, extra, jobs, resume, panel)
        for npy in npys:
            npy.close()
    except BaseException:
        for npy in npys:
            npy.abort()
        if framed or panels is not None:
            from ccm_cli import parallel

            parallel.remove_temporaries(drawn, [os.getpid()])
        raise
    return outputs


def _draw(job, folders, views, framed, frames, size, show, extra, jobs, resume, panel=None):
    """Evaluate the frames again and draw them, in-process or in a pool;
    ``panel``, ``(renderer, folder)`` of the compare frames."""
    start, stop = frames
    width = frame_width(job.count)
    panels, panel_folder = panel if panel is not None else (None, None)
    drawing = bool(framed) or panels is not None
    pooled, write = False, None
    if drawing:
        from ccm_cli import parallel

        jobs = parallel.default_jobs() if jobs is None else max(1, int(jobs))
        renderers = (
            parallel.renderers_for(job, views, size)
            if views is not None and framed
            else [None] * len(folders)
        )
        writer = parallel.FrameWriter(
            renderers, folders, job.rig.parts, framed, width, panels, panel_folder
        )
        per_frame = writer.files_per_frame()
        count = stop - start
        pooled = jobs > 1 and parallel.worth_a_pool(count * per_frame, count * writer.seconds())
        write = writer.write
    else:
        per_frame = 1
    checked = [(folder, ext) for folder in folders for ext in framed]
    if panels is not None:
        checked.append((panel_folder, "png"))

    def written(frame: int) -> bool:
        return all((folder / frame_name(frame, width, ext)).exists() for folder, ext in checked)

    skip = written if resume and drawing else None
    with progress(stop - start, "writing", show) as bar:
        if pooled:
            # Frames count as written when a worker has written every file of them.
            counted = {"files": 0, "shown": 0}

            def done(k: int) -> None:
                counted["files"] += k
                whole = counted["files"] // per_frame
                bar.update(whole - counted["shown"])
                counted["shown"] = whole

            with parallel.RenderPool(writer, jobs, done) as pool:
                _pass_two(
                    job,
                    start,
                    stop,
                    framed,
                    pool.submit,
                    extra,
                    None,
                    skip,
                    lambda k: done(k * per_frame),
                    panels is not None,
                )
        else:
            _pass_two(job, start, stop, framed, write, extra, bar, skip, None, panels is not None)


def _pass_two(job, start, stop, framed, write, extra, bar, skip=None, skipped=None, panels=False):
    """Evaluate the chunks of ``start <= n < stop`` and hand each method's
    kept frames to ``write(method, frames, positions, segments)``, and with
    ``panels`` every method's at once (`parallel.PANELS`), leaving out frames
    for which ``skip(frame)`` is true (``skipped(k)`` counts them)."""
    rig = job.rig
    drawing = bool(framed) or panels
    if panels:
        from ccm_cli.parallel import PANELS
    for chunk, keep, positions in job.evaluator.run(start, stop):
        a, b = _span(keep)
        draw = np.arange(a, b)
        if skip is not None:
            draw = np.array([i for i in draw if not skip(int(chunk.frames[i]))], dtype=np.int64)
            if skipped is not None and b - a > len(draw):
                skipped(b - a - len(draw))
        segments = rig.skeleton.segments(chunk.world[draw]) if drawing else None
        if framed and len(draw):
            for m, pos in enumerate(positions):
                write(m, chunk.frames[draw], pos[draw], segments)
        if panels and len(draw):
            together = np.stack([pos[draw] for pos in positions], axis=1)
            write(PANELS, chunk.frames[draw], together, segments)
        if extra is not None:
            extra(chunk, keep, positions)
        if bar is not None:
            bar.update(b - a)
