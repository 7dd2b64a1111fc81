"""The batch job behind `ccm deform` and `ccm compare`: a `Run` loads the
inputs, checks every frame, then writes.

A run makes two passes over the animation. The first evaluates the frames of
every method, checking preconditions and finiteness and gathering the view box
(the README's Commands: computed from every frame, also under ``--frames``); nothing is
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
TOP_LEVEL_OUTPUTS = ("metrics.csv", "metrics.png", "manifest.json", "compare.gif", "index.html")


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
    return parse_specs(items)


def parse_specs(texts) -> list:
    """Method specs (`pipeline.parse_specs`), the method's name read without
    regard to case (``CCM:tension=0.5`` is ``ccm:tension=0.5``), and an unknown
    name answered with the nearest known one."""
    from ccm_cli.methods import REGISTRY

    normal = []
    for text in texts:
        name, colon, rest = text.strip().partition(":")
        if name.lower() in REGISTRY:
            name = name.lower()
        elif name:
            raise UsageError(
                f"method spec {text.strip()!r}: unknown method {name!r}"
                + did_you_mean(name.lower(), sorted(REGISTRY))
                + "; expected one of "
                + ", ".join(sorted(REGISTRY))
            )
        normal.append(name + colon + rest)
    return pipeline.parse_specs(normal)


def did_you_mean(word: str, known) -> str:
    """``" (did you mean 'ccm'?)"`` for the closest of ``known``, or ``""``."""
    import difflib

    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def parse_frames(text: str | None, count: int) -> tuple[int, int]:
    """``A:B`` -> the clamped range ``A <= n < B`` of an animation of ``count``
    frames; ``N`` alone is the one frame N. Negative frame numbers are refused
    (they are not counted from the end)."""
    if text is None:
        return 0, count
    a, colon, b = text.partition(":")
    try:
        start = int(a) if a.strip() else 0
        stop = (int(b) if b.strip() else count) if colon else start + 1
    except ValueError:
        raise UsageError(
            f"--frames {text!r}: expected A:B (whole frame numbers, either side may be "
            "left out) or one frame N"
        ) from None
    if start < 0 or stop < 0:
        raise UsageError(
            f"--frames {text!r}: frame numbers start at 0 (negative numbers do not count "
            f"from the end; the animation has frames 0 to {count - 1})"
        )
    start, stop = start, min(stop, count)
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
    view : (x0, y0, x1, y1) pinning every frame's view box, or None to fit it
        to the animation (the README's Commands)
    markers : draw vertex markers (where the outline is not too dense for them)
    """

    out: Path
    formats: tuple = ("svg", "png", "csv")
    frames: str | None = None
    size: int = 512
    jobs: int | None = None
    resume: bool = False
    overwrite: bool = False
    view: tuple | None = None
    markers: bool = True


class Report:
    """Where a run reports to: ``report.stage(label, total)`` returns a context
    manager whose ``update(n)`` counts ``n`` more of ``total``, and
    ``report.warn(line)`` takes a warning. This one shows no progress and
    hands warnings to ``warn`` (default: a line on stderr); the command line
    supplies a bar."""

    def __init__(self, warn=None):
        self._warn = warn

    def stage(self, label: str, total: int):
        return nullcontext(_Silent())

    def warn(self, message: str) -> None:
        if self._warn is not None:
            self._warn(message)
        else:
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
        from ccm_cli import formats

        if self.loaded_rig is None:
            self.loaded_rig = formats.load_rig(self.rig_path)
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

    @property
    def clusters(self) -> list:
        """``(name, (k,) flat vertex indices)`` per control cluster, in rig order
        (a cluster's name is unique within its part; another part's cluster of
        the same name is shown as ``part/name``)."""
        names = [c.name for part in self.loaded_rig.parts for c in part.clusters]
        out = []
        for part, layout in zip(self.loaded_rig.parts, self.rig.parts, strict=True):
            for c in part.clusters:
                name = c.name if names.count(c.name) == 1 else f"{part.name}/{c.name}"
                out.append((name, np.asarray(c.vertices, dtype=np.int64) + layout.start))
        return out

    def scan(self, frames, *, views: bool, npys=(), progress: Report = SILENT):
        """Pass one: check the frames and return each method's view box.

        With ``views`` every frame of the animation is checked (the view box
        spans them all); otherwise only ``frames`` (``A <= n < B``), and it
        returns None. ``npys``, one `NpyWriter` per method, receive the frames
        ``A <= n < B`` as they pass.
        """
        start, stop = frames
        first, last = (0, self.count) if views else (start, stop)
        lo, hi = self.bounds(
            (first, last), views=views, npys=npys, frames=frames, progress=progress
        )
        return view_boxes(lo, hi) if views else None

    def bounds(self, checked, *, views: bool = True, npys=(), frames=None, progress=SILENT):
        """Check the frames ``A <= n < B`` of ``checked`` and return ``(lo,
        hi)``, each (methods, 2): per method the bounds of everything drawn
        over them (vertices and bone segments; left infinite without
        ``views``). Bounds of consecutive ranges combine by min and max into
        those of the whole (`view_boxes`), so ranges may be checked apart.
        ``npys`` receive the frames of ``frames`` (default ``checked``)."""
        first, last = checked
        start, stop = checked if frames is None else frames
        m = len(self.specs)
        lo = np.full((m, 2), np.inf)
        hi = np.full((m, 2), -np.inf)
        with progress.stage("checking", last - first) as bar:
            for chunk, keep, positions in self.evaluator.run(first, last):
                if views:
                    whole = bool(keep.all())  # an aligned chunk may stick out of the range
                    world = chunk.world if whole else chunk.world[keep]
                    # Bones are drawn too: their segments bound every method's box.
                    segments = self.rig.skeleton.segments(world)
                    seg_lo, seg_hi = _axis_bounds(segments, np.min), _axis_bounds(segments, np.max)
                    for i, pos in enumerate(positions):
                        pos = pos if whole else pos[keep]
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
        return lo, hi


def view_boxes(lo: np.ndarray, hi: np.ndarray) -> list:
    """Each method's view box from the bounds `Job.bounds` gives, (methods, 2) each."""
    from ccm_cli.render import view_box

    return [view_box(lo[i], hi[i]) for i in range(len(lo))]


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
    claim : bool, default True. False for a task that writes part of a run
        whose folder, lock and manifest another process holds (`ccm batch`'s
        workers, `write_frames`): the inputs are not hashed, the folder's
        manifests not read, and ``manifest`` is None.
    """

    def __init__(
        self,
        job: Job,
        options: Options,
        *,
        command: str,
        extras=None,
        report: Report = SILENT,
        claim: bool = True,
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
        #: whether the run draws compare frames (``OUT/compare/``)
        self.panelled = extras is not None and getattr(extras, "panels", True)
        names = [s.label for s in job.specs] + ([PANEL_FOLDER] if self.panelled else [])
        check_outputs_apart(self.out, names, [job.rig_path, job.anim_path])
        self.jobs = self._jobs()
        self.lock = files.FolderLock(self.out)
        #: filled by `execute`: view boxes, npy writers, files written
        self.views = None
        self.npys: list[NpyWriter] = []
        self.files: list[Path] = []
        #: frames ``--resume`` found written already and kept
        self.kept = 0
        self._ranges = None  # what `write_frames` draws with
        if not claim:
            self.manifest, self.resuming, self.replaced = None, options.resume, []
            return
        manifest_options = run_manifest_options(options, self.formats)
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

    @property
    def written(self) -> int:
        """Frames this run drew (those of its range it did not keep)."""
        return self.frames[1] - self.frames[0] - self.kept

    def execute(self) -> list[Path]:
        """Check every frame, then write; returns every file written or kept.
        The output folder is locked throughout (from its creation, if the run
        makes it)."""
        with self.lock:
            self.views = self._check()
            self.record_views(self.views)
            panels = self.extras.start(self) if self.extras is not None else None
            self.files = self._write(panels)
            if self.extras is not None:
                self.files += self.extras.finish()
            self.manifest.finish(self.files, {npy.path: npy.hexdigest for npy in self.npys})
        return self.files

    # -- pass one --------------------------------------------------------------------

    def _check(self):
        """Pass one (`Job.scan`) and the view boxes (pinned by ``--view``, else
        from every frame of the animation), with each method's npy written on the way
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
            pinned = self.options.view
            views = self.job.scan(
                self.frames,
                views=self.drawn and pinned is None,
                npys=self.npys,
                progress=self.report,
            )
            if pinned is not None and self.drawn:
                views = [tuple(float(v) for v in pinned)] * len(self.job.specs)
            return views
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
        outputs = self.frame_files()
        folders = [t.folder for t in targets]
        self.lock.acquire()
        if self.replaced:
            self.manifest.remove(self.replaced)
        try:
            self.begin(folders)
            outputs += [npy.path for npy in self.npys]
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

    def record_views(self, views) -> None:
        """Note each method's view box in the manifest (``ccm check`` tells a
        moved view box from moved vertices by it); None: nothing is drawn."""
        self.views = views
        if views is not None:
            self.manifest.views = {
                spec.label: [float(v) for v in view]
                for spec, view in zip(self.job.specs, views, strict=True)
            }

    def begin(self, folders) -> None:
        """Make ``folders``; under ``--resume`` remove the temporary files an
        interrupted run left in them and in OUT (this run's own npy
        temporaries are kept); mark the manifest as started. The caller holds
        the lock and has removed the files of the runs replaced."""
        for folder in folders:
            files.make_folder(folder)
        if self.resuming:
            # Temporary files of the interrupted run (killed before it could
            # clean up); this run's own npy temporaries are kept.
            own = {npy.tmp for npy in self.npys}
            for folder in [*folders, self.out]:
                for path in folder.glob(f"{files.TEMP_PREFIX}*"):
                    if path not in own:
                        path.unlink(missing_ok=True)
        self.manifest.begin()

    def places(self) -> list[tuple[Path, tuple]]:
        """``(folder, formats)`` of the per-frame files of the run: each
        method's folder (where it has per-frame formats), then the compare
        frames."""
        places = [(folder, self.framed) for folder in self.folders] if self.framed else []
        if self.panelled:
            places.append((self.out / PANEL_FOLDER, ("png",)))
        return places

    def frame_files(self, frames=None) -> list[Path]:
        """Every per-frame file of the frames ``A <= n < B`` of ``frames``
        (default: the run's)."""
        start, stop = self.frames if frames is None else frames
        return [
            folder / frame_name(f, self.width, frameformats.FORMATS[ext].ext)
            for folder, formats in self.places()
            for f in range(start, stop)
            for ext in formats
        ]

    def write_frames(self, frames, views, *, tap=None) -> None:
        """Pass two for the frames ``A <= n < B`` of ``frames`` alone, in this
        process, without the lock or the manifest: a task of a run split over
        processes (`ccm batch`), whose client has checked every frame
        (`Job.bounds`, giving ``views``), claimed the folder and writes the
        manifest. Under ``options.resume`` frames whose files exist are kept.
        The extras, and ``tap(chunk, keep, positions)`` if given, are fed
        every chunk of the range. A run may write several ranges so: the
        renderers (and the extras' ``start``) are made once for its views."""
        from ccm_cli import parallel

        if self._ranges is None or self.views != views:
            self.views = views
            panels = self.extras.start(self) if self.extras is not None else None
            targets = self._targets(panels)
            for target in targets:
                files.make_folder(target.folder)
            self._ranges = (targets, parallel.FrameWriter(targets, self.job.rig.parts, self.width))
        targets, writer = self._ranges
        self._evaluate_and_write(targets, writer.write, None, None, span=frames, tap=tap)

    def _targets(self, panels) -> list:
        """The `parallel.Target` s of the drawing pass: each method's folder
        (where it has per-frame formats), then the compare frames."""
        from ccm_cli import parallel

        targets = []
        if self.framed:
            renderers = (
                parallel.renderers_for(
                    self.job, self.views, self.options.size, markers=self.options.markers
                )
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

    def _evaluate_and_write(self, targets, write, advance, skipped, *, span=None, tap=None) -> None:
        """Evaluate the chunks of the frame range (``span``, default the
        run's) and hand each target's kept frames to ``write(target, frames,
        positions, segments)`` (a method's target its positions, the compare
        frames every method's), leaving out frames already written under
        ``--resume``. ``advance(k)`` counts k frames done or kept, ``skipped(k)``
        k frames kept (either may be None); ``tap``, see `write_frames`."""
        rig = self.job.rig
        start, stop = self.frames if span is None else span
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
                self.kept += b - a - len(draw)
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
            if tap is not None:
                tap(chunk, keep, positions)
            if advance is not None:
                advance(b - a)

    def _written(self, frame: int, targets) -> bool:
        """Whether every file of ``frame`` exists already."""
        return all(
            files.is_regular(t.folder / frame_name(frame, self.width, frameformats.FORMATS[f].ext))
            for t in targets
            for f in t.formats
        )


def run_manifest_options(options: Options, formats) -> dict:
    """The options of a run that its manifest records (and `--resume`,
    `--merge` and `ccm check` compare)."""
    view = None if options.view is None else [float(v) for v in options.view]
    return {
        "formats": list(formats),
        "size": options.size,
        "view": view,
        "markers": options.markers,
    }


def check_outputs_apart(out: Path, folders, inputs) -> None:
    """Refuse a run whose outputs would overwrite one of its inputs."""
    out = Path(out).resolve()
    for path in inputs:
        try:
            rel = Path(path).resolve().relative_to(out)
        except ValueError:
            continue
        top = len(rel.parts) == 1 and (
            rel.name in TOP_LEVEL_OUTPUTS
            or re.fullmatch(r"(manifest_\d+-\d+\.json|index_\d+-\d+\.html)", rel.name)
        )
        framed = (
            len(rel.parts) == 2
            and rel.parts[0] in folders
            and rel.name.startswith(("frame_", "vertices", "animation"))
        )
        if top or framed:
            raise UsageError(f"output {str(out / rel)!r} would overwrite input {str(path)!r}")


# -- the library API of the commands ---------------------------------------------------


def deform(
    rig_path,
    anim_path,
    spec: str,
    options: Options,
    *,
    report: Report = SILENT,
    html: bool = False,
    gif: bool = False,
) -> Run:
    """`ccm deform`: one method spec over an animation into ``options.out``;
    with ``html`` the page ``OUT/index.html``, with ``gif`` the GIF of its PNG
    frames (`comparison.CompareOutputs` without the compare panels)."""
    specs = parse_specs([spec])
    formats = parse_formats(",".join(options.formats))
    if gif and "png" not in formats:
        raise UsageError("--gif is made of the PNG frames: add png to --format")
    job = Job(str(rig_path), str(anim_path), specs, warn=report.warn)
    extras = None
    if html or gif:
        from ccm_cli.comparison import CompareOutputs

        extras = CompareOutputs(gif=gif, panels=False, page=html)
    run = Run(job, options, command="deform", extras=extras, report=report)
    run.execute()
    return run
