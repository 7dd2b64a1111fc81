"""The client of a batch: it reads the jobs file, loads and checks every job,
cuts the jobs into tasks, keeps a scheduler's workers busy with them, and
writes what only it may write: each job's manifest, its ``vertices.npy``
(renamed into place once every task has written its frames), the compare
metrics and GIF, and ``OUT/batch.json``.

A batch runs in two phases, as a run does (`run`): every frame of every job
is checked first (tasks of the *check* kind), so that a job whose frame 900
is bad writes nothing, and a batch without ``--keep-going`` writes nothing at
all; then the frames are written (tasks of the *write* kind). A job is begun
(its folder locked, another run's files replaced under ``--overwrite``, its
manifest marked incomplete) when its first task is submitted and finished
(the manifest listing every file) when its last one returns, so manifests
appear as the batch goes and a killed batch is finished by ``--resume``: jobs
whose manifest is complete are skipped, and frames whose files exist kept.
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli import __version__, files, manifest
from ccm_cli import run as runs
from ccm_cli.batch import jobsfile, schedulers, tasks
from ccm_cli.errors import CcmError, OutputError

#: The format of ``OUT/batch.json``.
FORMAT = "ccm-batch"
BATCH_FILE = "batch.json"

PENDING = "pending"
INVALID = "invalid"
SKIPPED = "skipped"
WRITING = "writing"
COMPLETE = "complete"
FAILED = "failed"
INTERRUPTED = "interrupted"
NOT_RUN = "not run"


class JobError(CcmError):
    """A job of a batch failed: the message names the job and the file."""


@dataclass
class JobState:
    """One job as the client follows it."""

    spec: jobsfile.JobSpec
    index: int
    status: str = PENDING
    error: str | None = None
    run: runs.Run | None = None
    ref: tasks.JobRef | None = None
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    views: list | None = None
    check_spans: list = field(default_factory=list)
    write_spans: list = field(default_factory=list)
    npys: list = field(default_factory=list)
    metrics: list = field(default_factory=list)
    remaining: int = 0
    in_flight: int = 0
    locked: bool = False
    finishing: bool = False

    @property
    def frames(self) -> int:
        start, stop = self.run.frames
        return stop - start

    def folders(self) -> list[Path]:
        run = self.run
        places = [folder for folder, _ in run.places()]
        npy = run.folders if "npy" in run.formats else []
        return list(dict.fromkeys([*places, *npy]))


@dataclass
class Report:
    """What a batch did: its jobs, the frames written, the seconds it took,
    the scheduler and how often a local pool was started again."""

    jobs: list
    frames: int
    seconds: float
    scheduler: str
    restarts: int = 0

    def count(self, status: str) -> int:
        return sum(1 for job in self.jobs if job.status == status)

    @property
    def failures(self) -> list:
        return [job for job in self.jobs if job.status in (FAILED, INVALID)]


class Batch:
    """The jobs of a jobs file, checked, to run into ``out``.

    Building it reads the jobs file and loads and checks every job (rig,
    animation, method specs, frames, the output folder): a bad job is a
    `JobError` naming it and its file, before anything runs or is written,
    unless ``keep_going``, which marks it invalid and runs the others. Then
    `run` it on a scheduler (`schedulers.connect`).

    Parameters
    ----------
    jobs_file : path of JOBS.toml
    out : the output folder; job ``rig/anim`` writes into ``out/rig/anim/``
    resume : skip complete jobs, keep the frames of incomplete ones
    overwrite : replace another run's files in a job's folder
    keep_going : run the good jobs when some fail
    warn : callable taking one warning line
    progress : `run.Report`
    """

    def __init__(
        self,
        jobs_file,
        out,
        *,
        resume: bool = False,
        overwrite: bool = False,
        keep_going: bool = False,
        warn=print,
        progress: runs.Report = runs.SILENT,
    ):
        self.jobs_file = os.fsdecode(jobs_file)
        self.out = Path(out)
        self.resume = resume
        self.overwrite = overwrite
        self.keep_going = keep_going
        self.warn = warn
        self.progress = progress
        self._warned: set = set()
        self.lock = files.FolderLock(self.out)
        self.started = False
        self.jobs = [JobState(spec, i) for i, spec in enumerate(jobsfile.read(self.jobs_file))]
        self._refuse_run_folder()
        rigs: dict = {}
        for job in self.jobs:
            try:
                self._load(job, rigs)
            except CcmError as exc:
                job.status, job.error = INVALID, f"{job.spec.title}: {exc}"
        bad = [job for job in self.jobs if job.status == INVALID]
        if bad and not keep_going:
            more = (
                f" (and {len(bad) - 1} more bad jobs; --keep-going runs the good ones)"
                if len(bad) > 1
                else ""
            )
            raise JobError(bad[0].error + more, file=self.jobs_file)

    # -- validation ------------------------------------------------------------------

    def _refuse_run_folder(self) -> None:
        """OUT holds jobs' folders, not a run of its own."""
        try:
            names = os.listdir(self.out)
        except OSError:
            return
        found = sorted(n for n in names if manifest.MANIFEST_NAME.fullmatch(n))
        if found:
            raise JobError(
                f"output folder {str(self.out)!r} holds a run ({found[0]}); expected a "
                "batch's folder (jobs write OUT/<rig>/<animation>/): choose another -o",
                file=self.jobs_file,
            )

    def _load(self, job: JobState, rigs: dict) -> None:
        """Load and check ``job``'s inputs and claim its output folder."""
        from ccm_cli import formats, pipeline
        from ccm_cli.output import frame_width

        spec = job.spec
        if spec.rig not in rigs:
            try:
                rigs[spec.rig] = formats.load_rig(spec.rig)
            except CcmError as exc:
                rigs[spec.rig] = exc
        rig = rigs[spec.rig]
        if isinstance(rig, CcmError):
            raise rig
        for path in (spec.rig, spec.anim, self.jobs_file):
            if Path(path).resolve() == (self.out / BATCH_FILE).resolve():
                raise JobError(f"output {BATCH_FILE} would overwrite input {path!r}")
        loaded = runs.Job(
            spec.rig,
            spec.anim,
            pipeline.parse_specs(spec.methods),
            warn=lambda line: self._warn_once(spec.rig, line),
            loaded_rig=rig,
        )
        try:
            frames = runs.parse_frames(spec.frames, loaded.count)
        except CcmError as exc:
            raise jobsfile.JobsError(
                exc.message.removeprefix("--frames "), path=f"{spec.where}.frames"
            ) from None
        out = self.out / spec.name
        name = manifest.manifest_name(frames, loaded.count, frame_width(loaded.count))
        extras = None
        if spec.command == "compare":
            from ccm_cli.comparison import CompareOutputs

            extras = CompareOutputs(overlay=spec.overlay, gif=spec.gif)
        options = runs.Options(
            out=out,
            formats=spec.formats,
            frames=spec.frames,
            size=spec.size,
            jobs=1,
            resume=self.resume and os.path.lexists(out / name),
            overwrite=self.overwrite,
        )
        job.run = runs.Run(
            loaded, options, command=spec.command, extras=extras, report=runs.Report(self.warn)
        )
        inputs = job.run.manifest.run["inputs"]
        job.ref = tasks.JobRef(
            rig=os.path.abspath(spec.rig),
            anim=os.path.abspath(spec.anim),
            methods=spec.methods,
            command=spec.command,
            out=os.path.abspath(out),
            formats=job.run.formats,
            size=spec.size,
            frames=spec.frames,
            overlay=spec.overlay,
            gif=spec.gif,
            rig_sha256=inputs["rig"]["sha256"],
            anim_sha256=inputs["anim"]["sha256"],
        )
        if job.run.resuming and self._complete(job.run):
            job.status = SKIPPED

    def _warn_once(self, rig: str, line: str) -> None:
        key = (os.path.realpath(rig), line)
        if key not in self._warned:
            self._warned.add(key)
            self.warn(line)

    @staticmethod
    def _complete(run: runs.Run) -> bool:
        """Whether ``run``'s manifest is complete and every file it lists is there."""
        data = manifest.read(run.manifest.path)
        return bool(
            data
            and data.get("complete")
            and data.get("run") == run.manifest.run
            and all(files.is_regular(run.out / rel) for rel in data["files"])
        )

    # -- running ---------------------------------------------------------------------

    def run(self, scheduler) -> Report:
        """Check every frame of every job, then write them, on ``scheduler``;
        write ``OUT/batch.json``. A failure without ``keep_going`` (and Ctrl-C)
        stops the batch: running tasks are ended, the jobs begun are left
        incomplete for ``--resume``, and the error is raised."""
        t0 = time.monotonic()
        todo = [job for job in self.jobs if job.status == PENDING]
        self.versions = tasks.versions()
        for job in todo:
            # A forked local worker starts with the jobs loaded.
            tasks.remember(job.ref, job.run.job)
        self._plan(todo, scheduler.slots)
        self.serial = 0
        try:
            self._check(scheduler, todo)
            self.lock.acquire()
            self.started = True
            self._write(scheduler, todo)
        except BaseException:
            scheduler.close(cancel=True)
            for job in self.jobs:
                if job.status == WRITING:
                    job.status = INTERRUPTED
                self._clean_up(job)
            for job in self.jobs:
                if job.status == PENDING:
                    job.status = NOT_RUN
            raise
        else:
            scheduler.close()
        finally:
            if self.started:
                self._write_batch_file()
            self.lock.release()
        frames = sum(job.frames for job in self.jobs if job.status == COMPLETE)
        return Report(
            self.jobs,
            frames,
            time.monotonic() - t0,
            scheduler.describe(),
            getattr(scheduler, "restarts", 0),
        )

    def _plan(self, todo, slots: int) -> None:
        """Cut every job's frames into tasks of about equal work."""
        costs = [tasks.frame_seconds(job.run) for job in todo]
        for phase in ("check", "write"):
            spans, total = [], 0.0
            for job, (check, write) in zip(todo, costs, strict=True):
                run = job.run
                span = (0, run.job.count) if phase == "check" and run.drawn else run.frames
                spans.append(span)
                total += (check if phase == "check" else write) * (span[1] - span[0])
            seconds = tasks.task_seconds(total, slots)
            for job, span, (check, write) in zip(todo, spans, costs, strict=True):
                per_frame = check if phase == "check" else write
                chunk = job.run.job.evaluator.chunk_size
                cut = tasks.split(span, per_frame, check, chunk, seconds)
                if phase == "check":
                    job.check_spans = cut
                else:
                    job.write_spans = cut

    def _task(self, job: JobState, kind: str, span, **more) -> tasks.Task:
        self.serial += 1
        return tasks.Task(
            self.serial, job.index, job.ref, kind, tuple(span), versions=self.versions, **more
        )

    def _check(self, scheduler, todo) -> None:
        def source():
            for job in todo:
                m = len(job.run.job.specs)
                job.lo, job.hi = np.full((m, 2), np.inf), np.full((m, 2), -np.inf)
                for span in job.check_spans:
                    yield self._task(job, tasks.CHECK, span, drawn=job.run.drawn)

        def merge(job, result):
            if result.bounds is not None:
                lo, hi = result.bounds
                job.lo, job.hi = np.minimum(job.lo, lo), np.maximum(job.hi, hi)

        total = sum(b - a for job in todo for a, b in job.check_spans)
        with self.progress.stage("checking", total) as bar:
            self._drive(scheduler, source(), bar, merge)

    def _write(self, scheduler, todo) -> None:
        def source():
            for job in todo:
                if job.status != PENDING:
                    continue
                try:
                    self._begin(job)
                except CcmError as exc:
                    self._fail(job, f"{job.spec.title}: {exc}")
                    continue
                job.remaining = len(job.write_spans)
                for span in job.write_spans:
                    if self._kept(job, span):
                        job.remaining -= 1
                        yield span[1] - span[0]
                    else:
                        yield self._write_task(job, span)
                if job.remaining == 0 and job.status == WRITING:
                    task = self._finish_task(job)
                    if task is not None:
                        yield task

        def done(job, result):
            if result.task.kind == tasks.FINISH:
                self._finish(job, result.files)
                return None
            if result.metrics is not None:
                job.metrics.append((result.task.span[0], result.metrics))
            job.remaining -= 1
            return self._finish_task(job) if job.remaining == 0 else None

        total = sum(b - a for job in todo if job.status == PENDING for a, b in job.write_spans)
        with self.progress.stage("writing", total) as bar:
            self._drive(scheduler, source(), bar, done)

    def _write_task(self, job: JobState, span) -> tasks.Task:
        run = job.run
        return self._task(
            job,
            tasks.WRITE,
            span,
            views=tuple(job.views) if job.views is not None else None,
            resume=run.resuming,
            npys=tuple(str(npy.tmp) for npy in job.npys),
            npy_span=run.frames,
        )

    def _finish_task(self, job: JobState) -> tasks.Task | None:
        """Every frame of the job is written: rename its npy files into place
        and hand the rest of its end (compare outputs, hashing every file) to
        a worker; None if that fails, or if the job's end is under way
        already (its last range may come back before the source has moved on
        from the job)."""
        if job.finishing:
            return None
        job.finishing = True
        try:
            for npy in job.npys:
                npy.commit()
        except CcmError as exc:
            self._fail(job, f"{job.spec.title}: {exc}")
            self._clean_up(job)
            return None
        npys = tuple(os.path.abspath(npy.path) for npy in job.npys)
        job.npys = []
        metrics = tuple(m for _, m in sorted(job.metrics, key=lambda item: item[0]))
        job.metrics = []
        return self._task(
            job,
            tasks.FINISH,
            job.run.frames,
            views=tuple(job.views) if job.views is not None else None,
            npys=npys,
            npy_span=job.run.frames,
            metrics=metrics,
        )

    def _kept(self, job: JobState, span) -> bool:
        """Under ``--resume``, whether a write task would have nothing to do:
        every file of its frames exists, and nothing else needs its frames."""
        run = job.run
        if not run.resuming or job.npys or run.extras is not None:
            return False
        return all(files.is_regular(path) for path in run.frame_files(span))

    def _drive(self, scheduler, source, bar, on_result) -> None:
        """Keep ``scheduler.slots`` tasks from ``source`` submitted (an int
        from it counts that many frames kept), hand each task's result to
        ``on_result(job, result)``, and submit again the tasks whose worker
        died, up to `schedulers.RETRIES` times."""
        in_flight: dict = {}
        again: deque = deque()  # first: tasks to submit again, and follow-ups
        attempts: dict = {}
        while True:
            while len(in_flight) < scheduler.slots:
                if again:
                    task = again.popleft()
                else:
                    task = next(source, None)
                    if task is None:
                        break
                    if isinstance(task, int):
                        bar.update(task)
                        continue
                job = self.jobs[task.job]
                if job.status in (FAILED, INVALID):
                    continue
                in_flight[scheduler.submit(task)] = task
                job.in_flight += 1
            if not in_flight:
                return
            died = False
            for handle in scheduler.wait(list(in_flight), timeout=0.5):
                task = in_flight.pop(handle)
                job = self.jobs[task.job]
                job.in_flight -= 1
                kind, value = scheduler.outcome(handle)
                if kind == schedulers.DIED:
                    attempts[task.serial] = attempts.get(task.serial, 0) + 1
                    if attempts[task.serial] <= schedulers.RETRIES:
                        again.append(task)
                        died = True
                        continue
                    a, b = task.span
                    value = f"{value}; frames {a}:{b} tried {attempts[task.serial]} times"
                if kind != schedulers.OK:
                    self._fail(job, f"{job.spec.title}: {value}")
                elif value.error is not None:
                    self._fail(job, f"{job.spec.title}: {self._error_text(job, value.error)}")
                elif job.status not in (FAILED, INVALID):
                    follow = on_result(job, value)
                    if follow is not None:
                        again.append(follow)
                    if task.kind != tasks.FINISH:
                        bar.update(task.frames)
                if job.status == FAILED and job.in_flight == 0:
                    self._clean_up(job)
            if died:
                scheduler.recover()

    @staticmethod
    def _error_text(job: JobState, error) -> str:
        """A worker's error as one line, its file named as the jobs file names it."""
        message, file, path = error
        shown = {job.ref.rig: job.spec.rig, job.ref.anim: job.spec.anim}
        file = shown.get(file, file)
        return str(CcmError(message, file=file, path=path))

    def _fail(self, job: JobState, message: str) -> None:
        job.status, job.error = FAILED, message
        if not self.keep_going:
            raise JobError(message, file=self.jobs_file)

    # -- a job's folder --------------------------------------------------------------

    def _begin(self, job: JobState) -> None:
        """Claim the job's folder, mark its manifest started, make its npy
        temporaries at full size; ``views`` from the bounds checked."""
        from ccm_cli.output import npy_header

        run = job.run
        run.lock.acquire()
        job.locked = True
        job.status = WRITING
        if run.replaced:
            run.manifest.remove(run.replaced)
        run.begin(job.folders())
        job.views = runs.view_boxes(job.lo, job.hi) if run.drawn else None
        run.record_views(job.views)
        if "npy" in run.formats:
            start, stop = run.frames
            n = run.job.rig.n
            head = npy_header(stop - start, n)
            name = runs.npy_name(run.frames, run.job.count)
            for folder in run.folders:
                npy = files.AtomicFile(folder / name)
                job.npys.append(npy)
                npy.write(head)
                try:
                    npy.fh.flush()
                    size = len(head) + (stop - start) * n * 16
                    os.ftruncate(npy.fh.fileno(), size)
                    if hasattr(os, "posix_fallocate"):
                        os.posix_fallocate(npy.fh.fileno(), 0, size)
                except OSError as exc:
                    raise OutputError(
                        f"cannot write: {exc.strerror or exc}", file=str(npy.path)
                    ) from None

    def _finish(self, job: JobState, hashes: dict) -> None:
        """The job's last task is done: remove what workers that died left in
        its folders, write the manifest (with the files' digests the finish
        task read), release the folder."""
        run = job.run
        try:
            for folder in [*job.folders(), run.out]:
                files.remove_temporaries(folder)
            written = [run.out / rel for rel in hashes]
            run.manifest.finish(written, {run.out / rel: sha for rel, sha in hashes.items()})
        except CcmError as exc:
            self._clean_up(job)
            self._fail(job, f"{job.spec.title}: {exc}")
            return
        job.status = COMPLETE
        run.lock.release()
        job.locked = False

    def _clean_up(self, job: JobState) -> None:
        """A job that stopped before its end: its npy temporaries and what
        its workers left are removed, its lock released; its manifest stays
        marked incomplete, for ``--resume``."""
        for npy in job.npys:
            npy.abort()
        job.npys = []
        if job.locked:
            for folder in [*job.folders(), job.run.out]:
                files.remove_temporaries(folder)
            job.run.lock.release()
            job.locked = False

    def _write_batch_file(self) -> None:
        """``OUT/batch.json``: every job's status and manifest (no timings,
        so the same batch gives the same bytes)."""
        listed = []
        for job in self.jobs:
            spec = job.spec
            entry = {
                "job": spec.name,
                "table": spec.where,
                "rig": spec.rig,
                "animation": spec.anim,
                "command": spec.command,
                "methods": list(spec.methods),
                "status": job.status,
                "manifest": None,
                "error": job.error,
            }
            if job.run is not None:
                entry["frames"] = list(job.run.frames)
                if job.run.manifest.path.exists():
                    entry["manifest"] = f"{spec.name}/{job.run.manifest.path.name}"
            listed.append(entry)
        counts = {}
        for job in self.jobs:
            counts[job.status] = counts.get(job.status, 0) + 1
        data = {
            "format": FORMAT,
            "version": 1,
            "ccm": __version__,
            "jobs_file": os.path.basename(self.jobs_file),
            "status": dict(sorted(counts.items())),
            "jobs": listed,
        }
        text = json.dumps(data, indent=1) + "\n"
        files.atomic_write(self.out / BATCH_FILE, text.encode())
