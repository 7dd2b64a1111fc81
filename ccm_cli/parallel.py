"""Rendering frames in worker processes (``--jobs N``).

The parent evaluates the chunks (the engine is BLAS- and numpy-bound and gains
nothing from more processes); the frame files (SVG, PNG, CSV) are drawn and
encoded by ``jobs - 1`` worker processes *and by the parent itself*: evaluation
of the small rigs one draws takes a few per cent of the drawing, so a parent
that only fed the workers would leave its core idle, and a parent that draws
from the first frame hides the workers' start-up (~1 s: an interpreter, numpy
and matplotlib each). Each worker holds one `render.FrameRenderer` per
method (and, for ``ccm compare``, the renderer of its side-by-side frames),
built once in the pool's initializer and reused for every frame. A task is a
batch of consecutive frames of one `Target`: a method's folder, or the
compare frames that show every method at once: positions and bone segments as compact float64
arrays, never one frame at a time. The parent keeps every worker's queue a
couple of tasks deep and draws any batch that finds the queues full itself,
so the load balances without a schedule; the last frames submitted are held
back and shared out in small tasks at the end, so that the processes finish
together. Tasks are sized by an estimate of the drawing they hold
(`frame_seconds`). Workers write their files themselves
(`output.atomic_write`), so only frame counts travel back.

Workers are forked where that is known to be safe, and spawned elsewhere
(`start_method`). A forked worker starts in milliseconds with matplotlib
already imported, where a spawned one spends ~1 s of a core importing it, which
on two cores cost a third of the speed-up of a 240-frame run
(docs/performance.md). Forking a process with BLAS threads is what can
deadlock: an OpenMP runtime (MKL, or an OpenBLAS built with OpenMP) in the
child finds thread state the fork did not copy. numpy's own wheels use a
pthreads OpenBLAS, which stops its threads in a ``pthread_atfork`` handler
before the fork, and the parent runs no other thread; so `start_method` forks
only on Linux with numpy on a pthreads OpenBLAS. Workers ignore SIGINT (set
before they start, so forked and spawned ones alike inherit it), so Ctrl-C
reaches the parent alone, which terminates the pool and removes the workers'
half-written temporary files. A run with one job, or with too few frames to
repay a pool, renders in-process through the same `FrameWriter`, so the
bytes never depend on ``--jobs``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ccm_cli import files, frameformats
from ccm_cli.errors import CcmError, OutputError
from ccm_cli.files import atomic_write
from ccm_cli.output import CsvWriter, frame_name

#: Seconds of drawing per task (estimated by `frame_seconds`): enough to
#: amortize a task's pickling and hand-over (~1 ms), so 8 PNG frames of 512 px
#: but ~30 SVG or CSV frames of 1,000 vertices, at most `MAX_TASK_FRAMES`.
TASK_SECONDS = 0.04
MAX_TASK_FRAMES = 64
#: The same for the last frames of a run (`RenderPool.drain`): one PNG frame.
TAIL_TASK_SECONDS = 0.005
#: Below this many frame files a pool does not repay its start-up.
MIN_POOL_FRAMES = 48
#: In-process seconds of drawing below which a pool of spawned workers does
#: not repay their start-up (~1 s each, in parallel, while the parent draws).
MIN_POOL_SECONDS = 2.0
#: The same for forked workers, which start in milliseconds; the bound is
#: their first frame (matplotlib's figure) and the pickling of positions.
MIN_FORK_POOL_SECONDS = 0.25
#: Rough in-process costs measured on the 2-core reference machine
#: (docs/performance.md): a 512 px PNG frame, and SVG or CSV text per vertex.
PNG_SECONDS = 0.005
TEXT_SECONDS_PER_VERTEX = 1.2e-6


def frame_seconds(formats, n_vertices: int, size: int = 512) -> float:
    """Rough in-process seconds to write one frame in each of ``formats``."""
    return sum(
        PNG_SECONDS * (size / 512) ** 2 if f == "png" else TEXT_SECONDS_PER_VERTEX * n_vertices
        for f in formats
        if frameformats.FORMATS[f].per_frame
    )


def task_frames(seconds: float, per_frame: float) -> int:
    """Frames of about ``seconds`` of drawing, 1 to `MAX_TASK_FRAMES`."""
    if not per_frame > 0:
        return MAX_TASK_FRAMES
    return max(1, min(MAX_TASK_FRAMES, round(seconds / per_frame)))


def worth_a_pool(files: int, seconds: float) -> bool:
    """Whether ``files`` frame files that take about ``seconds`` in-process
    (`FrameWriter.seconds` times frames) repay a pool."""
    if files < MIN_POOL_FRAMES:
        return False
    least = MIN_POOL_SECONDS
    if start_method() == "fork":
        least = min(least, MIN_FORK_POOL_SECONDS)
    return seconds >= least


#: Tasks queued per worker: one to draw and one waiting, so a worker never
#: waits for the parent, which draws the batches that find the queues full.
TASKS_PER_WORKER = 2


#: "fork" or "spawn"; None chooses by `start_method`.
START_METHOD: str | None = None


def start_method() -> str:
    """ "fork" on Linux when numpy's BLAS is a pthreads OpenBLAS (fork-safe),
    else "spawn"."""
    if START_METHOD is not None:
        return START_METHOD
    if not sys.platform.startswith("linux"):
        return "spawn"
    try:
        blas = np.__config__.CONFIG["Build Dependencies"]["blas"]
        name = str(blas.get("name", "")).lower()
        config = str(blas.get("openblas configuration", "")).lower()
    except (AttributeError, KeyError, TypeError):
        return "spawn"
    if "openblas" in name and "openmp" not in config:
        return "fork"
    return "spawn"


def default_jobs() -> int:
    """The number of cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class Target:
    """Where one kind of frame goes: a folder, the renderer that draws it and
    the formats written there. A method's frames take positions (n, 2) per
    frame; the compare frames (``together``) every method's at once, (m, n, 2).

    ``csv`` is the rig's `output.CsvWriter` where ``formats`` has csv.
    """

    folder: Path
    renderer: object
    formats: tuple
    together: bool = False
    csv: object = None

    def __post_init__(self):
        self.folder = Path(self.folder)
        self.formats = tuple(f for f in frameformats.FORMATS if f in self.formats)
        self.encoders = [
            (frameformats.FORMATS[f].ext, frameformats.FORMATS[f].encoder()) for f in self.formats
        ]


def encode_svg(target: Target, frame: int, positions, segments) -> bytes:
    return target.renderer.svg(positions, segments, frame=frame)


def encode_png(target: Target, frame: int, positions, segments) -> bytes:
    return target.renderer.png(positions, segments, frame=frame)


def encode_csv(target: Target, frame: int, positions, segments) -> bytes:
    return target.csv.encode(positions)


class FrameWriter:
    """Writes the frame files of one or more targets: one per method, and
    optionally the compare frames that show every method at once (the last).

    Parameters
    ----------
    targets : list of `Target`
    parts : list of layout.PartLayout, for the CSV rows
    width : int, digits of frame numbers
    """

    def __init__(self, targets, parts, width: int):
        self.targets = list(targets)
        self.n_vertices = sum(part.n for part in parts)
        self.width = width
        if any("csv" in t.formats for t in self.targets):
            csv = CsvWriter(parts)
            for target in self.targets:
                target.csv = csv if "csv" in target.formats else None

    def frame_seconds(self, target: int = 0) -> float:
        """Rough seconds to write one frame of ``target`` (`frame_seconds`);
        a compare frame costs what a PNG frame of as many pixels does (side by
        side, the panels' widths add up)."""
        t = self.targets[target]
        if t.together:
            return PNG_SECONDS * t.renderer.width * t.renderer.height / 512**2
        size = getattr(t.renderer, "size", 512) if t.renderer is not None else 512
        return frame_seconds(t.formats, self.n_vertices, size)

    def seconds(self) -> float:
        """Rough seconds to write everything of one animation frame."""
        return sum(self.frame_seconds(i) for i in range(len(self.targets)))

    def prepare(self) -> None:
        """Get the renderers ready to draw PNG frames (`render.FrameRenderer.prepare`)."""
        for target in self.targets:
            if "png" in target.formats and target.renderer is not None:
                target.renderer.prepare()

    def write(self, target: int, frames, positions: np.ndarray, segments: np.ndarray) -> int:
        """Write frames ``frames`` (k,) of ``targets[target]`` from positions
        (k, n, 2), or (k, m, n, 2) for the compare frames, and bone segments
        (k, B, 2, 2); return k."""
        t = self.targets[target]
        for frame, pos, seg in zip(frames, positions, segments, strict=True):
            frame = int(frame)
            for ext, encode in t.encoders:
                data = encode(t, frame, pos, seg)
                atomic_write(t.folder / frame_name(frame, self.width, ext), data)
        return len(frames)


# -- the worker side ---------------------------------------------------------------

_WRITER: FrameWriter | None = None


def _init_worker(writer: FrameWriter) -> None:
    global _WRITER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WRITER = writer
    try:
        writer.prepare()
    except Exception:  # Pool would restart a worker that raised here, forever
        pass  # the same error comes back from the first frame, as a task's error


def _work(target: int, frames, positions, segments):
    try:
        return _WRITER.write(target, frames, positions, segments), None
    except CcmError as exc:
        # Sent back as text: the parent raises it as its own OutputError.
        return 0, (str(exc.args[0]) if exc.args else str(exc), exc.file)


# -- the parent side ---------------------------------------------------------------


class RenderPool:
    """``jobs - 1`` worker processes and the parent writing frames through
    copies of ``writer``.

    Use as a context manager; `submit` batches of frames, `drain` at the end.
    ``done(k)`` is called in the parent as batches of k frames complete
    (progress bars). Leaving the block by an exception (Ctrl-C) terminates the
    workers at once and removes their temporary files (the parent's own are
    the caller's, as with one job).
    """

    def __init__(self, writer: FrameWriter, jobs: int, done=lambda k: None):
        self.writer = writer
        self.jobs = jobs
        self.workers = max(1, jobs - 1)
        self.done = done
        per_frame = writer.frame_seconds(0)
        self.task_frames = task_frames(TASK_SECONDS, per_frame)
        self.tail_frames = task_frames(TAIL_TASK_SECONDS, per_frame)
        self.pending: deque = deque()
        # Batches submitted but not handed out yet: (target, frames, positions, segments).
        self.held: deque = deque()
        self.held_frames = 0
        self.pool = None
        self.pids: list[int] = []

    @property
    def hold(self) -> int:
        """Frames `submit` keeps back for `drain`: as many as the workers' queues hold."""
        return self.task_frames * TASKS_PER_WORKER * self.workers

    def __enter__(self) -> RenderPool:
        context = multiprocessing.get_context(start_method())
        # Workers inherit an ignored SIGINT, so a Ctrl-C that reaches the process
        # group while a worker is still starting cannot raise there.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            with warnings.catch_warnings():
                # Python >= 3.12 warns on any fork of a process with threads; the
                # BLAS threads are the known-safe case in the module's notes.
                warnings.filterwarnings("ignore", message=r".*use of fork\(\) may lead")
                self.pool = context.Pool(
                    self.workers, initializer=_init_worker, initargs=(self.writer,)
                )
        finally:
            signal.signal(signal.SIGINT, previous)
        self.pids = [p.pid for p in self.pool._pool]
        return self

    def submit(self, target: int, frames, positions: np.ndarray, segments: np.ndarray) -> None:
        """Queue batches of `task_frames` frames to the workers; draw in the
        parent each batch that finds every worker's queue full.

        The last `hold` frames submitted stay back until the next `submit` or
        `drain` (the arrays are kept, not copied: the caller passes fresh
        ones): the run may end here, and at the end they are handed out in
        tasks of `tail_frames` (one PNG frame), so that the parent draws while
        the workers empty their queues and no process waits long for another
        (with 8-frame tasks to the end, the parent waited 20-80 ms for the
        last ones of a 240-frame PNG run, ~1 s with two jobs).
        """
        if len(frames):
            self.held.append((target, frames, positions, segments))
            self.held_frames += len(frames)
        while self.held_frames - self.task_frames >= self.hold:
            self._hand_out(*self._take(TASK_SECONDS))

    def drain(self) -> None:
        """Write the held frames in small tasks, and wait for all."""
        while self.held_frames:
            self._hand_out(*self._take(TAIL_TASK_SECONDS))
        while self.pending:
            self._collect(self.pending.popleft())

    def _take(self, seconds: float):
        """The held frames of about ``seconds`` of drawing (at least one), all
        of one submitted batch."""
        target, frames, positions, segments = self.held[0]
        count = task_frames(seconds, self.writer.frame_seconds(target))
        if len(frames) <= count:
            self.held.popleft()
        else:
            rest = (target, frames[count:], positions[count:], segments[count:])
            self.held[0] = rest
        taken = min(count, len(frames))
        self.held_frames -= taken
        return target, frames[:taken], positions[:taken], segments[:taken]

    def _hand_out(self, target: int, frames, positions, segments) -> None:
        while self.pending and self.pending[0].ready():
            self._collect(self.pending.popleft())
        if len(self.pending) >= TASKS_PER_WORKER * self.workers:
            self.done(self.writer.write(target, frames, positions, segments))
            return
        args = (
            target,
            np.asarray(frames),
            np.ascontiguousarray(positions),
            np.ascontiguousarray(segments),
        )
        self.pending.append(self.pool.apply_async(_work, args))

    def _collect(self, result) -> None:
        # A timed wait keeps the parent responsive to Ctrl-C on every platform.
        while True:
            try:
                count, error = result.get(timeout=0.2)
                break
            except multiprocessing.TimeoutError:
                continue
        if error is not None:
            message, file = error
            raise OutputError(message, file=file)
        self.done(count)

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.drain()
            self.pool.close()
            self.pool.join()
            return
        self.pool.terminate()
        self.pool.join()
        remove_temporaries([t.folder for t in self.writer.targets], self.pids)


def remove_temporaries(folders, pids) -> None:
    """Remove the temporary files that processes ``pids`` left in ``folders``."""
    for folder in folders:
        files.remove_temporaries(folder, pids)


def renderers_for(job, views, size: int, *, markers: bool = True) -> list:
    """One `render.FrameRenderer` per method spec of ``job``."""
    from ccm_cli import render  # matplotlib: only for runs that draw

    rig = job.rig
    return [
        render.FrameRenderer(
            rig.parts, rig.kinds, view, size=size, title=spec.text, markers=markers, rest=rig.rest
        )
        for spec, view in zip(job.specs, views, strict=True)
    ]
