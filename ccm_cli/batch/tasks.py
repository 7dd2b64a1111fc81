"""The tasks of a batch: what a worker does with a frame range of one job, and
how a job's frames are cut into tasks.

A task is small and self-contained (paths, method specs, the frame range,
the view boxes), so it pickles in microseconds and runs on any worker that
sees the client's paths: a process of this machine's pool or a Dask worker
on another machine. A worker loads a job once and keeps it for the job's
next tasks (`CACHED_JOBS`); a forked local worker finds the client's own
jobs already loaded.

There are two kinds. A *check* task evaluates its frames and checks them as
a run's first pass does (`run.Job.bounds`), returning the bounds of what is
drawn, which the client merges by min and max into each method's view box.
A *write* task evaluates its frames again and writes their files
(`run.Run.write_frames`), each atomically; for ``npy`` it writes its frames
into the job's ``vertices.npy`` temporary, which the client made at full size
and renames when every task is done; for ``compare`` it returns the metrics
of its frames. The bytes of every file are those ``ccm deform`` and ``ccm
compare`` write, because the engine evaluates aligned chunks whatever the
range asked for (`pipeline`). A task never touches a manifest: the client
writes them.

Workers must run what the client runs: the same ccm, numpy, matplotlib and
shapely, and OpenBLAS on one thread (the thread count changes the last bits
of a product). A task refuses a worker that does not (`check_worker`).
"""

from __future__ import annotations

import math
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli.errors import CcmError, InputError, UsageError

CHECK = "check"
WRITE = "write"
FINISH = "finish"

#: Seconds of work a task aims at: the per-task cost (pickling, the
#: scheduler's round trip, a worker's renderers) is a few milliseconds.
TASK_SECONDS = 1.0
#: ... but a small batch is cut finer, into about this many tasks per worker,
#: so that every worker has work and they finish together ...
TASKS_PER_SLOT = 4
#: ... down to this.
MIN_TASK_SECONDS = 0.05
#: Rough seconds to evaluate one vertex-frame of one method (the engine's
#: slowest methods on the 2-core reference machine, docs/performance.md).
EVAL_SECONDS = 1.5e-8
#: A task shorter than an evaluation chunk evaluates the whole chunk; such
#: re-evaluation may cost at most this share of the task.
REEVALUATION_SHARE = 0.25
#: Rough seconds to write one file (open, write, rename) beside encoding it.
FILE_SECONDS = 2e-3
#: Jobs a worker keeps loaded, and runs (with their renderers) it keeps ready.
CACHED_JOBS = 4


@dataclass(frozen=True)
class JobRef:
    """What a worker needs to rebuild a job: absolute paths and the inputs'
    sha256 as the client read them."""

    rig: str
    anim: str
    methods: tuple
    command: str
    out: str
    formats: tuple
    size: int
    frames: str | None
    overlay: bool
    gif: bool
    rig_sha256: str
    anim_sha256: str

    @property
    def key(self) -> tuple:
        return (self.rig, self.anim, self.methods, self.rig_sha256, self.anim_sha256)


@dataclass(frozen=True)
class Task:
    """Frames ``A <= n < B`` (``span``) of job number ``job``.

    ``drawn`` (check): gather the bounds of what is drawn. ``views`` (write,
    finish): each method's view box; ``resume``: keep frames whose files
    exist; ``npys``: the job's vertices.npy temporaries (write) or files
    (finish), one per method, holding the frames of ``npy_span``;
    ``metrics`` (finish, compare): the write tasks' `Result.metrics` in frame
    order. ``versions``: the client's (`versions`).
    """

    serial: int
    job: int
    ref: JobRef
    kind: str
    span: tuple
    drawn: bool = False
    views: tuple | None = None
    resume: bool = False
    npys: tuple = ()
    npy_span: tuple = (0, 0)
    metrics: tuple = ()
    versions: tuple = ()

    @property
    def frames(self) -> int:
        return self.span[1] - self.span[0]


@dataclass
class Result:
    """What a task gives back: ``bounds`` (check: ``(lo, hi)``, each
    (methods, 2)), ``metrics`` (write, compare: the chunks' frame numbers and
    per method their `metrics.FrameMetrics`), ``files`` (finish: every file
    of the job, relative to its folder, with its digest), or ``error``:
    ``(message, file, path)`` of the `CcmError` it met."""

    task: Task
    bounds: tuple | None = None
    metrics: tuple | None = None
    files: dict | None = None
    error: tuple | None = None
    worker: str = field(default_factory=lambda: f"{os.uname().nodename} pid {os.getpid()}")
    seconds: float = 0.0


# -- the worker side --------------------------------------------------------------

_JOBS: OrderedDict = OrderedDict()
_RUNS: OrderedDict = OrderedDict()


def remember(ref: JobRef, job) -> None:
    """Keep the client's loaded ``job`` for ``ref``: forked workers inherit it."""
    _JOBS[ref.key] = job


def versions() -> tuple:
    """What a worker must share with the client for the same bytes."""
    from importlib.metadata import PackageNotFoundError, version

    from ccm_cli import __version__

    found = [("ccm", __version__), ("numpy", np.__version__)]
    for name in ("matplotlib", "shapely"):
        try:
            found.append((name, version(name)))
        except PackageNotFoundError:
            found.append((name, "none"))
    return tuple(found)


def check_worker(expected: tuple) -> None:
    """Refuse a worker whose outputs could differ from the client's."""
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        raise UsageError(
            f"worker {os.uname().nodename} pid {os.getpid()}: OPENBLAS_NUM_THREADS is "
            f"{os.environ.get('OPENBLAS_NUM_THREADS')!r}; expected 1 (the thread count changes "
            "the last bits of the outputs): start workers through `dask worker`'s nanny, "
            "which sets it, or with OPENBLAS_NUM_THREADS=1"
        )
    mine = versions()
    if expected and mine != tuple(expected):
        theirs = dict(expected)
        diff = [f"{k} {v} (client {theirs.get(k)})" for k, v in mine if theirs.get(k) != v]
        raise UsageError(
            f"worker {os.uname().nodename} pid {os.getpid()} runs "
            + ", ".join(diff)
            + "; expected the client's versions, so that outputs are the same bytes"
        )


def _job(ref: JobRef):
    from ccm_cli import manifest, pipeline
    from ccm_cli.run import Job

    job = _JOBS.get(ref.key)
    if job is not None:
        _JOBS.move_to_end(ref.key)
        return job
    for path, expected in ((ref.rig, ref.rig_sha256), (ref.anim, ref.anim_sha256)):
        if manifest.sha256(path) != expected:
            raise InputError(
                "is not the file the batch's client read (changed since, or this worker "
                "sees another file at that path); expected workers to share the client's files",
                file=path,
            )
    job = Job(ref.rig, ref.anim, pipeline.parse_specs(ref.methods), warn=lambda line: None)
    _JOBS[ref.key] = job
    while len(_JOBS) > CACHED_JOBS:
        _JOBS.popitem(last=False)
    return job


def _run(task: Task, job):
    """The job's `run.Run` for ``task`` (claiming nothing), kept for the
    job's next tasks so that its renderers are made once."""
    from ccm_cli.run import Options, Report, Run

    ref = task.ref
    key = (ref, task.views, task.resume)
    run = _RUNS.get(key)
    if run is not None and run.job is job:
        _RUNS.move_to_end(key)
        return run
    extras = None
    if ref.command == "compare":
        from ccm_cli.comparison import CompareOutputs

        extras = CompareOutputs(overlay=ref.overlay, gif=ref.gif)
    options = Options(
        out=Path(ref.out),
        formats=ref.formats,
        frames=ref.frames,
        size=ref.size,
        jobs=1,
        resume=task.resume,
    )
    run = Run(
        job, options, command=ref.command, extras=extras, report=Report(lambda m: None), claim=False
    )
    _RUNS[key] = run
    while len(_RUNS) > CACHED_JOBS:
        _RUNS.popitem(last=False)
    return run


def run_task(task: Task) -> Result:
    """Run one task in a worker. A `CcmError` comes back as the result's
    ``error``; anything else is the scheduler's to report."""
    start = time.perf_counter()
    result = _run_task(task)
    result.seconds = time.perf_counter() - start
    return result


def _run_task(task: Task) -> Result:
    try:
        check_worker(task.versions)
        job = _job(task.ref)
        if task.kind == CHECK:
            lo, hi = job.bounds(task.span, views=task.drawn)
            return Result(task, bounds=(lo, hi) if task.drawn else None)
        if task.kind == WRITE:
            return _write(task, job)
        return _finish(task, job)
    except CcmError as exc:
        return Result(task, error=(exc.message, exc.file, exc.path))


def _write(task: Task, job) -> Result:
    run = _run(task, job)
    tap = _NpyTap(task.npys, task.npy_span, job.rig.n) if task.npys else None
    try:
        run.write_frames(task.span, task.views, tap=tap)
    finally:
        if tap is not None:
            tap.close()
    extras = run.extras
    if extras is None:
        return Result(task)
    # The metrics of this range only: the run's extras gather them across
    # the ranges it writes.
    metrics = (extras.frames, extras.results)
    extras.frames, extras.results = [], [[] for _ in extras.results]
    return Result(task, metrics=metrics)


def _finish(task: Task, job) -> Result:
    """Every frame of the job is written: write the compare outputs (from
    the write tasks' metrics) and hash every file for the manifest."""
    from ccm_cli import files
    from ccm_cli.comparison import CompareOutputs
    from ccm_cli.run import Options, Report, Run

    ref = task.ref
    options = Options(out=Path(ref.out), formats=ref.formats, frames=ref.frames, size=ref.size)
    extras = CompareOutputs(overlay=ref.overlay, gif=ref.gif) if ref.command == "compare" else None
    run = Run(
        job, options, command=ref.command, extras=extras, report=Report(lambda m: None), claim=False
    )
    written = run.frame_files() + [Path(path) for path in task.npys]
    if extras is not None:
        run.views = task.views
        extras.start(run)
        if extras.collector is not None:
            # The page holds the frames' vertices: evaluated again here, the
            # same bits as the write tasks' (`pipeline`).
            for chunk, keep, positions in job.evaluator.run(*run.frames):
                extras.collector.feed(chunk, keep, positions)
        for frames, results in task.metrics:
            extras.frames += frames
            for mine, theirs in zip(extras.results, results, strict=True):
                mine += theirs
        written += extras.finish()
    from ccm_cli import manifest

    digest = manifest.digest_name()  # the manifest's: BLAKE3 unless CCM_DIGEST says
    hashes = {
        path.relative_to(run.out).as_posix(): files.digest(path, manifest.hasher(digest))
        for path in written
    }
    return Result(task, files=hashes)


class _NpyTap:
    """Writes the frames of each chunk into the job's vertices.npy
    temporaries (one per method), at their place: the header, then frame f
    of the file at ``f * n * 16`` bytes. ``+ 0.0`` as `output.NpyWriter` does."""

    def __init__(self, paths, span, n: int):
        from ccm_cli.errors import OutputError
        from ccm_cli.output import npy_header

        self.start = span[0]
        self.row = n * 2 * 8
        self.head = len(npy_header(span[1] - span[0], n))
        self.fds = []
        flags = os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        for path in paths:
            try:
                self.fds.append((os.open(path, flags), path))
            except OSError as exc:
                self.close()
                raise OutputError(f"cannot write: {exc.strerror or exc}", file=path) from None

    def __call__(self, chunk, keep, positions) -> None:
        from ccm_cli.errors import OutputError

        idx = np.flatnonzero(keep)
        if not len(idx):
            return
        a, b = int(idx[0]), int(idx[-1]) + 1
        offset = self.head + (int(chunk.frames[a]) - self.start) * self.row
        for (fd, path), pos in zip(self.fds, positions, strict=True):
            data = memoryview(np.ascontiguousarray(pos[a:b] + 0.0, dtype=np.float64)).cast("B")
            done = 0
            try:
                while done < len(data):
                    done += os.pwrite(fd, data[done:], offset + done)
            except OSError as exc:
                raise OutputError(f"cannot write: {exc.strerror or exc}", file=path) from None

    def close(self) -> None:
        for fd, _ in self.fds:
            os.close(fd)
        self.fds = []


# -- cutting jobs into tasks ------------------------------------------------------


def frame_seconds(run) -> tuple[float, float]:
    """Rough seconds to check, and to write, one frame of a `run.Run`: its
    cost grows with vertices × methods (evaluation) and with the files drawn."""
    from ccm_cli import parallel

    n = run.job.rig.n
    m = len(run.job.specs)
    check = n * m * EVAL_SECONDS
    draw = 0.0
    if run.framed:
        draw += m * parallel.frame_seconds(run.framed, n, run.options.size)
        draw += m * len(run.framed) * FILE_SECONDS
    if run.extras is not None:
        panels = 1 if getattr(run.extras, "overlay", False) else m
        draw += parallel.PNG_SECONDS * panels * (run.options.size / 512) ** 2 + FILE_SECONDS
    return check, check + draw


def task_seconds(total: float, slots: int) -> float:
    """Seconds of work per task for a phase of ``total`` seconds on ``slots``."""
    return max(MIN_TASK_SECONDS, min(TASK_SECONDS, total / (TASKS_PER_SLOT * max(1, slots))))


def split(span, per_frame: float, evaluate: float, chunk: int, seconds: float) -> list[tuple]:
    """Cut frames ``A <= n < B`` into ranges of about ``seconds`` of work,
    ``per_frame`` seconds a frame of which ``evaluate`` is evaluation, where
    the engine evaluates chunks of ``chunk`` aligned frames. Ranges of a
    chunk or more are whole chunks (their ends aligned); shorter ones are
    kept long enough that re-evaluating their chunk costs at most
    `REEVALUATION_SHARE`."""
    start, stop = span
    if stop <= start:
        return []
    count = stop - start if per_frame <= 0 else max(1, int(seconds / per_frame))
    if count >= chunk:
        count -= count % chunk
        edges = range(start - start % count + count, stop, count)
    else:
        least = chunk * evaluate / (evaluate + REEVALUATION_SHARE * per_frame) if per_frame else 1
        count = min(chunk, max(count, math.ceil(least)))
        edges = range(start + count, stop, count)
    bounds = [start, *edges, stop]
    return list(zip(bounds[:-1], bounds[1:], strict=True))
