"""The batch job behind `ccm deform` (and `ccm compare`): load, check every
frame, then write.

A run makes two passes over the animation. The first evaluates every frame of
every method, checking preconditions and finiteness and gathering the view box
(SPEC §5: computed from every frame, also under ``--frames``); nothing is
written until it has passed, so an error in frame 900 leaves no output. The
second pass evaluates the chosen frames again and writes them: evaluating twice
keeps memory bounded where holding all frames would not.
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

from ccm_cli import parallel, pipeline, render
from ccm_cli.errors import UsageError
from ccm_cli.output import TEMP_PREFIX, NpyWriter, frame_name, frame_width

FORMATS = ("svg", "png", "csv", "npy")


def parse_formats(text: str) -> tuple:
    items = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise UsageError(
            f"--format {text!r}: expected a comma-separated list of {', '.join(FORMATS)}"
        )
    return tuple(dict.fromkeys(items))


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
    evaluator: pipeline.Evaluator = field(init=False)

    def __post_init__(self):
        rig, animator = pipeline.load(self.rig_path, self.anim_path)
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

    def scan(self, *, show: bool = False) -> list:
        """Pass one: check every frame; return each method's view box."""
        m = len(self.specs)
        lo = np.full((m, 2), np.inf)
        hi = np.full((m, 2), -np.inf)
        with progress(self.count, "checking", show) as bar:
            for chunk, _keep, positions in self.evaluator.run():
                segments = self.rig.skeleton.segments(chunk.world).reshape(len(chunk), -1, 2)
                seg_lo, seg_hi = segments.min(axis=(0, 1)), segments.max(axis=(0, 1))
                for i, pos in enumerate(positions):
                    lo[i] = np.minimum(lo[i], np.minimum(pos.min(axis=(0, 1)), seg_lo))
                    hi[i] = np.maximum(hi[i], np.maximum(pos.max(axis=(0, 1)), seg_hi))
                bar.update(len(chunk))
        return [render.view_box(lo[i], hi[i]) for i in range(m)]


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
) -> list[Path]:
    """Pass two: write the frames ``A <= n < B`` of every method into
    ``out/<label>/``. ``extra(chunk, keep, positions)`` is called per chunk for
    outputs spanning methods (compare). ``jobs`` worker processes draw the
    SVG/PNG/CSV frames (default: one per core; 1 draws in-process, as do runs
    too short to repay starting workers). With ``resume``, frames whose files
    all exist already (every method, every format: writes are atomic, so a
    file that exists is whole) are not drawn again. Returns every file of the
    method folders that the run wrote or kept."""
    rig = job.rig
    start, stop = frames
    width = frame_width(job.count)
    folders = []
    for spec in job.specs:
        folder = out / spec.label
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(
                f"cannot create output folder {str(folder)!r}: {exc.strerror}"
            ) from exc
        folders.append(folder)
    jobs = parallel.default_jobs() if jobs is None else max(1, int(jobs))
    framed = [f for f in formats if f in parallel.FRAME_FORMATS]
    writer = parallel.FrameWriter(
        parallel.renderers_for(job, views, size) if framed else [None] * len(folders),
        folders,
        rig.parts,
        framed,
        width,
    )
    files = (stop - start) * len(folders) if framed else 0
    pooled = jobs > 1 and parallel.worth_a_pool(files, framed, rig.n, size)
    npys = []
    if "npy" in formats:
        name = (
            "vertices.npy"
            if (start, stop) == (0, job.count)
            else (f"vertices_{start:0{width}d}-{stop:0{width}d}.npy")
        )
        npys = [NpyWriter(folder / name, stop - start, rig.n) for folder in folders]
    per_frame = max(1, len(folders)) if framed else 1
    outputs = [
        folder / frame_name(f, width, ext)
        for folder in folders
        for f in range(start, stop)
        for ext in framed
    ] + [npy.path for npy in npys]

    def written(frame: int) -> bool:
        return all(
            (folder / frame_name(frame, width, ext)).exists()
            for folder in folders
            for ext in framed
        )

    skip = written if resume and framed else None
    if resume:
        # Temporary files of the interrupted run (killed before it could clean up).
        for folder in folders + [out]:
            for path in folder.glob(f"{TEMP_PREFIX}*"):
                path.unlink(missing_ok=True)
    try:
        with progress(stop - start, "writing", show) as bar:
            if pooled:
                # Frames count as written when a worker has written them, for every method.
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
                        npys,
                        framed,
                        pool.submit,
                        extra,
                        None,
                        skip,
                        lambda k: done(k * per_frame),
                    )
            else:
                _pass_two(job, start, stop, npys, framed, writer.write, extra, bar, skip)
        for npy in npys:
            npy.close()
    except BaseException:
        for npy in npys:
            npy.abort()
        parallel.remove_temporaries(folders, [os.getpid()])
        raise
    return outputs


def _pass_two(job, start, stop, npys, framed, write, extra, bar, skip=None, skipped=None):
    """Evaluate the chunks of ``start <= n < stop`` and hand each method's
    kept frames to ``write(method, frames, positions, segments)``, leaving out
    frames for which ``skip(frame)`` is true (``skipped(k)`` counts them)."""
    rig = job.rig
    for chunk, keep, positions in job.evaluator.run(start, stop):
        idx = np.nonzero(keep)[0]
        draw = idx
        if skip is not None:
            draw = np.array([i for i in idx if not skip(int(chunk.frames[i]))], dtype=np.int64)
            if skipped is not None and len(idx) > len(draw):
                skipped(len(idx) - len(draw))
        segments = rig.skeleton.segments(chunk.world[draw]) if framed else None
        for m, pos in enumerate(positions):
            if npys:
                first = int(chunk.frames[idx[0]]) - start
                npys[m].write(first, pos[idx])
            if framed and len(draw):
                write(m, chunk.frames[draw], pos[draw], segments)
        if extra is not None:
            extra(chunk, keep, positions)
        if bar is not None:
            bar.update(len(idx))
