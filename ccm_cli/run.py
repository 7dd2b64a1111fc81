"""The batch job behind `ccm deform` and `ccm compare`: a `Run` loads the
inputs, checks every frame, then writes.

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

Progress and warnings are reported through a callback object (`Report`), so
this layer knows nothing of terminals; the command line supplies a bar or
plain lines.
"""

from __future__ import annotations

import os
import re
import sys
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli import files, frameformats, pipeline
from ccm_cli.errors import UsageError
from ccm_cli.manifest import Manifest
from ccm_cli.output import NpyWriter, frame_name, frame_width

#: The folder of the compare frames.
PANEL_FOLDER = "compare"
#: Files `compare` writes at the top of OUT.
TOP_LEVEL_OUTPUTS = ("metrics.csv", "metrics.png", "manifest.json", "compare.gif")


# -- options ---------------------------------------------------------------------


def parse_formats(text: str) -> tuple:
    """``svg,png`` -> format names, in the order given, each once."""
    items = [f.strip() for f in text.split(",") if f.strip()]
    known = frameformats.names()
    bad = [f for f in items if f not in known]
    if bad or not items:
        raise UsageError(
            f"--format {text!r}: expected a comma-separated list of {', '.join(known)}"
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


@dataclass(frozen=True)
class Options:
    """How a run writes: what the command line's run options say.

    Attributes
    ----------
    out : the output folder
    formats : format names (`frameformats`)
    frames : ``A:B`` text of ``--frames``, or None for every frame
    size : PNG size, longer side in pixels
    jobs : worker processes drawing frames (None: one per core)
    resume : keep the frames an interrupted run of the same inputs wrote
    overwrite : replace another run's files in ``out`` (those its manifest lists)
    """

    out: Path
    formats: tuple = ("svg", "png", "csv")
    frames: str | None = None
    size: int = 512
    jobs: int | None = None
    resume: bool = False
    overwrite: bool = False


class Report:
    """Where a run reports to: ``report.stage(label, total)`` returns a context
    manager whose ``update(n)`` counts ``n`` more of ``total``, and
    ``report.warn(line)`` takes a warning. This one shows no progress and
    prints warnings to stderr; the command line supplies a bar."""

    def stage(self, label: str, total: int):
        return nullcontext(_Silent())

    def warn(self, message: str) -> None:
        print(f"ccm: warning: {message}", file=sys.stderr)


class _Silent:
    def update(self, n: int) -> None:
        pass


#: Shows no progress.
SILENT = Report()


# -- the job: inputs loaded and checked --------------------------------------------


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

    def scan(self, frames, *, views: bool, npys=(), progress: Report = SILENT):
        """Pass one: check the frames and return each method's view box.

        With ``views`` every frame of the animation is checked (the view box
        spans them all); otherwise only ``frames`` (``A <= n < B``), and it
        returns None. ``npys``, one `NpyWriter` per method, receive the frames
        ``A <= n < B`` as they pass.
        """
        start, stop = frames
        first, last = (0, self.count) if views else (start, stop)
        m = len(self.specs)
        lo = np.full((m, 2), np.inf)
        hi = np.full((m, 2), -np.inf)
        with progress.stage("checking", last - first) as bar:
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


# -- the run -------------------------------------------------------------------------


class Run:
    """One run of method specs over an animation into an output folder.

    Build it (the inputs are loaded and checked, the options resolved), then
    `execute` it: the checking pass, then the writing pass, with the manifest
    around them. ``extras`` (`comparison.CompareOutputs` for ``ccm compare``)
    adds outputs that span methods: its ``start(run)`` is called once the
    frames have passed, and returns the renderer of the compare frames (or
    None); its ``chunk(chunk, keep, positions)`` is fed every written chunk,
    and ``finish()`` returns the files it wrote.

    Parameters
    ----------
    job : `Job`
    options : `Options`
    command : str, ``deform`` or ``compare`` (for the manifest)
    extras : optional, see above
    report : `Report`, for progress and warnings
    """

    def __init__(
        self,
        job: Job,
        options: Options,
        *,
        command: str,
        extras=None,
        report: Report = SILENT,
    ):
        self.job = job
        self.options = options
        self.out = Path(options.out)
        self.formats = parse_formats(",".join(options.formats))
        self.frames = parse_frames(options.frames, job.count)
        self.extras = extras
        self.report = report
        self.folders = [self.out / spec.label for spec in job.specs]
        self.width = frame_width(job.count)
        self.drawn = extras is not None or any(frameformats.FORMATS[f].drawn for f in self.formats)
        self.framed = tuple(f for f in self.formats if frameformats.FORMATS[f].per_frame)
        names = [s.label for s in job.specs] + ([PANEL_FOLDER] if extras is not None else [])
        check_outputs_apart(self.out, names, [job.rig_path, job.anim_path])
        manifest_options = {"formats": list(self.formats), "size": options.size}
        if extras is not None:
            manifest_options.update(extras.manifest_options())
        self.manifest = Manifest.for_job(
            self.out, job, command=command, frames=self.frames, options=manifest_options
        )
        self.resuming = options.resume and self.manifest.resumable()
        if options.resume and not self.resuming:
            report.warn(
                f"--resume: no earlier run in {str(self.out)!r} ({self.manifest.path.name}); "
                "writing every frame"
            )
        # One run per folder: another run's files are replaced when asked,
        # never mixed in with this one's.
        self.replaced = self.manifest.others()
        if self.replaced and not options.overwrite:
            other = self.replaced[0]
            raise UsageError(
                f"output folder {str(self.out)!r} holds another run ({other.path.name}: "
                + "; ".join(other.differences)
                + "); use --overwrite to replace its files, or choose another -o"
            )
        self.jobs = self._jobs()
        self.lock = files.FolderLock(self.out)
        #: filled by `execute`: view boxes, npy writers, files written
        self.views = None
        self.npys: list[NpyWriter] = []
        self.files: list[Path] = []

    def execute(self) -> list[Path]:
        """Check every frame, then write; returns every file written or kept.
        The output folder is locked throughout (from its creation, if the run
        makes it)."""
        with self.lock:
            self.views = self._check()
            panels = self.extras.start(self) if self.extras is not None else None
            self.files = self._write(panels)
            if self.extras is not None:
                self.files += self.extras.finish()
            self.manifest.finish(self.files, {npy.path: npy.hexdigest for npy in self.npys})
        return self.files

    # -- pass one --------------------------------------------------------------------

    def _check(self):
        """Pass one (`Job.scan`), with each method's npy written on the way
        when the formats ask for it. If a check fails, the npy temporaries and
        any folder made for them are removed, so the run leaves nothing behind."""
        made: list[Path] = []
        try:
            if "npy" in self.formats:
                files.make_folder(self.out, made)
                self.lock.acquire()
                name = npy_name(self.frames, self.job.count)
                for folder in self.folders:
                    files.make_folder(folder, made)
                    count = self.frames[1] - self.frames[0]
                    self.npys.append(NpyWriter(folder / name, count, self.job.rig.n))
            return self.job.scan(
                self.frames, views=self.drawn, npys=self.npys, progress=self.report
            )
        except BaseException:
            for npy in self.npys:
                npy.abort()
            for folder in reversed(made):
                try:
                    folder.rmdir()
                except OSError:
                    pass
            raise

    # -- pass two --------------------------------------------------------------------

    def _write(self, panels) -> list[Path]:
        """Pass two: write the frames ``A <= n < B`` of every method into
        ``OUT/<label>/`` (and the compare frames drawn by ``panels``), and
        rename the npy files into place. Returns every frame file written or kept.
        With ``resume``, frames whose files all exist already (writes are
        atomic, so a file that exists is whole) are not drawn again."""
        targets = self._targets(panels)
        start, stop = self.frames
        outputs = [
            t.folder / frame_name(f, self.width, frameformats.FORMATS[ext].ext)
            for t in targets
            for f in range(start, stop)
            for ext in t.formats
        ]
        folders = [t.folder for t in targets]
        self.lock.acquire()
        if self.replaced:
            self.manifest.remove(self.replaced)
        try:
            for folder in folders:
                files.make_folder(folder)
            if self.resuming:
                # Temporary files of the interrupted run (killed before it could
                # clean up); this run's own npy temporaries are kept.
                own = {npy.tmp for npy in self.npys}
                for folder in folders + [self.out]:
                    for path in folder.glob(f"{files.TEMP_PREFIX}*"):
                        if path not in own:
                            path.unlink(missing_ok=True)
            outputs += [npy.path for npy in self.npys]
            self.manifest.begin()
            if targets or self.extras is not None:
                self._draw(targets)
            for npy in self.npys:
                npy.close()
        except BaseException:
            for npy in self.npys:
                npy.abort()
            from ccm_cli import parallel

            parallel.remove_temporaries(folders, [os.getpid()])
            raise
        return outputs

    def _targets(self, panels) -> list:
        """The `parallel.Target` s of the drawing pass: each method's folder
        (where it has per-frame formats), then the compare frames."""
        from ccm_cli import parallel

        targets = []
        if self.framed:
            renderers = (
                parallel.renderers_for(self.job, self.views, self.options.size)
                if self.views is not None
                else [None] * len(self.folders)
            )
            targets += [
                parallel.Target(folder, renderer, self.framed)
                for folder, renderer in zip(self.folders, renderers, strict=True)
            ]
        if panels is not None:
            targets.append(
                parallel.Target(self.out / PANEL_FOLDER, panels, ("png",), together=True)
            )
        return targets

    def _draw(self, targets) -> None:
        """Evaluate the frames again and draw them, in-process or in a pool."""
        from ccm_cli import parallel

        start, stop = self.frames
        writer = parallel.FrameWriter(targets, self.job.rig.parts, self.width)
        count = stop - start
        jobs = self.jobs
        pooled = (
            bool(targets)
            and jobs > 1
            and parallel.worth_a_pool(count * len(targets), count * writer.seconds())
        )
        with self.report.stage("writing", count) as bar:
            if not pooled:
                self._evaluate_and_write(targets, writer.write, bar.update, None)
                return
            # Frames count as written when a worker has written every file of them.
            counted = {"files": 0, "shown": 0}
            per_frame = len(targets)

            def done(k: int) -> None:
                counted["files"] += k
                whole = counted["files"] // per_frame
                bar.update(whole - counted["shown"])
                counted["shown"] = whole

            with parallel.RenderPool(writer, jobs, done) as pool:
                skipped = lambda k: done(k * per_frame)  # noqa: E731
                self._evaluate_and_write(targets, pool.submit, None, skipped)

    def _jobs(self) -> int:
        """Worker processes: ``--jobs``, or one per core; never more than the
        cores (more only add processes that wait for each other)."""
        from ccm_cli import parallel

        cores = parallel.default_jobs()
        jobs = self.options.jobs
        if jobs is None:
            return cores
        if jobs > cores:
            self.report.warn(f"--jobs {jobs}: this machine has {cores} cores; using {cores}")
            return cores
        return max(1, int(jobs))

    def _evaluate_and_write(self, targets, write, advance, skipped) -> None:
        """Evaluate the chunks of the frame range and hand each target's kept
        frames to ``write(target, frames, positions, segments)`` (a method's
        target its positions, the compare frames every method's), leaving out
        frames already written under ``--resume``. ``advance(k)`` counts k
        frames done or kept, ``skipped(k)`` k frames kept (either may be None)."""
        rig = self.job.rig
        start, stop = self.frames
        together = [i for i, t in enumerate(targets) if t.together]
        methods = [i for i, t in enumerate(targets) if not t.together]
        for chunk, keep, positions in self.job.evaluator.run(start, stop):
            a, b = _span(keep)
            draw = np.arange(a, b)
            if self.resuming and targets:
                draw = np.array(
                    [i for i in draw if not self._written(int(chunk.frames[i]), targets)],
                    dtype=np.int64,
                )
                if skipped is not None and b - a > len(draw):
                    skipped(b - a - len(draw))
            if targets and len(draw):
                frames = chunk.frames[draw]
                segments = rig.skeleton.segments(chunk.world[draw])
                for m, i in enumerate(methods):
                    write(i, frames, positions[m][draw], segments)
                for i in together:
                    write(i, frames, np.stack([pos[draw] for pos in positions], axis=1), segments)
            if self.extras is not None:
                self.extras.chunk(chunk, keep, positions)
            if advance is not None:
                advance(b - a)

    def _written(self, frame: int, targets) -> bool:
        """Whether every file of ``frame`` exists already."""
        return all(
            files.is_regular(t.folder / frame_name(frame, self.width, frameformats.FORMATS[f].ext))
            for t in targets
            for f in t.formats
        )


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


# -- the library API of the commands ---------------------------------------------------


def deform(rig_path, anim_path, spec: str, options: Options, *, report: Report = SILENT) -> Run:
    """`ccm deform`: one method spec over an animation into ``options.out``."""
    specs = pipeline.parse_specs([spec])
    parse_formats(",".join(options.formats))
    job = Job(str(rig_path), str(anim_path), specs, warn=report.warn)
    run = Run(job, options, command="deform", report=report)
    run.execute()
    return run
