"""Frame files' names and encoders: vertex CSVs and ``vertices.npy``, written
through `files` (a temporary name, then a rename)."""

from __future__ import annotations

import io
import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ccm_cli.errors import OutputError
from ccm_cli.files import AtomicFile
from ccm_cli.layout import PartLayout


def frame_name(frame: int, width: int, ext: str) -> str:
    """``frame_00012.png`` with ``width`` digits."""
    return f"frame_{frame:0{width}d}.{ext}"


def frame_width(count: int) -> int:
    """Digits of frame numbers: max(5, digits of the last frame index)."""
    return max(5, len(str(max(count - 1, 0))))


def _cell(text: str) -> str:
    """A CSV cell (RFC 4180 quoting where needed), escaped for %-formatting."""
    if any(c in text for c in ',"\r\n'):
        text = '"' + text.replace('"', '""') + '"'
    return text.replace("%", "%%")


class CsvWriter:
    """Vertex CSVs (the README's Commands): ``part,vertex,x,y``, shortest round-trip floats.

    The rows are one %-format template made once per rig, so a frame is
    encoded by a single formatting call (``%r`` is ``repr``, the shortest
    string that reads back as the same float)."""

    def __init__(self, parts: list[PartLayout]):
        rows = (f"{_cell(p.name)},{i},%r,%r\n" for p in parts for i in range(p.n))
        self.template = "part,vertex,x,y\n" + "".join(rows)

    def encode(self, vertices: np.ndarray) -> bytes:
        # + 0.0 turns -0.0 into 0.0, so equal positions print equal text.
        return (self.template % tuple((vertices + 0.0).ravel().tolist())).encode()


#: Chunks handed to the writing thread and not yet written, at most.
NPY_PENDING = 2


def npy_header(frames: int, n: int) -> bytes:
    """The npy header of a ``vertices.npy`` of shape (frames, n, 2), float64:
    its data follows at ``len(header)``, frame f at ``f * n * 16`` bytes on."""
    header = io.BytesIO()
    fields = {
        "descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)),
        "fortran_order": False,
        "shape": (frames, n, 2),
    }
    try:
        np.lib.format.write_array_header_1_0(header, fields)
    except ValueError:  # a header too long for version 1.0
        header = io.BytesIO()
        np.lib.format.write_array_header_2_0(header, fields)
    return header.getvalue()


class NpyWriter:
    """``vertices.npy`` written under a temporary name and renamed into place
    when complete, with its digest (the manifest's, `manifest.digest_name`)
    computed on the way.

    The caller's thread makes each chunk's bytes (``+ 0.0``, so -0.0 is
    written as 0.0); one thread hashes them and another writes them with
    ``pwrite``, while the next chunk is evaluated (BLAKE3, sha256 and the
    write all let go of the GIL). Two threads, not one: on tmpfs, writing
    320 MB (allocating its pages) takes 230-350 ms and BLAKE3 170-230 here,
    together more than the engine's LBS pass. Plain writes cost less than the memory map
    this replaced: no page faults for the copy, no pages of the output
    resident in the process (memory stays flat in the animation's length), and
    no zero-filled reservation (``posix_fallocate`` of 320 MB took 0.26 s on
    tmpfs). A full disk is an `OutputError` at the write that meets it, and the
    temporary is removed.

    Parameters
    ----------
    path : Path, the file to write
    frames, n : the array's shape is (frames, n, 2), float64
    digest : str or None, the digest's name (`manifest.DIGESTS`); None: the
        manifest's default
    """

    def __init__(self, path: Path, frames: int, n: int, *, digest: str | None = None):
        from ccm_cli import manifest

        self.path = Path(path)
        self.frames = frames
        self.digest = digest or manifest.digest_name()
        #: the file's hex digest by `digest`, once closed (None if written out of order)
        self.hexdigest = None
        self._next = 0
        self._pending = deque()
        self._threads = None
        self._buffers = [None] * (NPY_PENDING + 1)
        self._turn = 0
        self._file = AtomicFile(self.path)
        self.tmp = self._file.tmp
        self._frame_bytes = n * 2 * np.dtype(np.float64).itemsize
        try:
            self._head = npy_header(frames, n)
            fh = self._file.fh
            fh.write(self._head)
            fh.flush()
            os.ftruncate(fh.fileno(), len(self._head) + frames * self._frame_bytes)
            self._fd = fh.fileno()
            self._hasher = manifest.hasher(self.digest)
            self._hasher.update(self._head)
        except OSError as exc:
            self.abort()
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(path)) from exc

    def write(self, index: int, positions: np.ndarray) -> None:
        """Frames ``index, index + 1, ...`` of the file. Written in order, they
        are hashed as they come; out of order, the file is hashed at the end."""
        if index < 0 or index + len(positions) > self.frames:
            raise ValueError(f"frames {index} to {index + len(positions)} of {self.frames}")
        if index != self._next:
            self._hasher = None
        self._next = index + len(positions)
        if self._threads is None:
            self._threads = [ThreadPoolExecutor(1, thread_name_prefix="ccm-npy") for _ in "hw"]
        while len(self._pending) >= NPY_PENDING:
            self._result(self._pending.popleft())
        # A ring of NPY_PENDING + 1 buffers, none of them in the thread's hands
        # now: fresh 10 MB arrays would fault in their pages at every chunk.
        self._turn = (self._turn + 1) % (NPY_PENDING + 1)
        buffer = self._buffers[self._turn]
        if buffer is None or buffer.size < positions.size:
            buffer = self._buffers[self._turn] = np.empty(positions.size)
        data = buffer[: positions.size].reshape(positions.shape)
        np.add(positions, 0.0, out=data)  # -0.0 becomes 0.0
        offset = len(self._head) + index * self._frame_bytes
        view = memoryview(data).cast("B")
        hashing, writing = self._threads
        jobs = [writing.submit(self._write_at, view, offset)]
        if self._hasher is not None:
            jobs.append(hashing.submit(self._hasher.update, view))
        self._pending.append(jobs)

    def _write_at(self, view: memoryview, offset: int) -> None:
        while len(view):
            done = os.pwrite(self._fd, view, offset)
            view, offset = view[done:], offset + done

    def _result(self, jobs) -> None:
        try:
            for job in jobs:
                job.result()
        except OSError as exc:
            self.abort()
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(self.path)) from exc

    def drain(self) -> None:
        """Wait for the hashing and writing threads and stop them (before the
        process forks)."""
        try:
            while self._pending:
                self._result(self._pending.popleft())
        finally:
            self._stop()

    def close(self) -> None:
        """Rename into place and set `hexdigest`. No fsync: the pages are in
        the page cache, which every reader of the file sees, and reach the
        disk as usual (as the bytes of `atomic_write` do)."""
        self.drain()
        self._file.commit()
        if self._hasher is not None and self._next == self.frames:
            self.hexdigest = self._hasher.hexdigest()

    def abort(self) -> None:
        for jobs in self._pending:
            for job in jobs:
                job.cancel()
        self._stop()
        self._pending.clear()
        self._file.abort()

    def _stop(self) -> None:
        for thread in self._threads or ():
            thread.shutdown(wait=True)
        self._threads = None
