"""Frame files' names and encoders: vertex CSVs and ``vertices.npy``, written
through `files` (a temporary name, then a rename)."""

from __future__ import annotations

import hashlib
import io
import mmap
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
    """Vertex CSVs (SPEC §5): ``part,vertex,x,y``, shortest round-trip floats.

    The rows are one %-format template made once per rig, so a frame is
    encoded by a single formatting call (``%r`` is ``repr``, the shortest
    string that reads back as the same float)."""

    def __init__(self, parts: list[PartLayout]):
        rows = (f"{_cell(p.name)},{i},%r,%r\n" for p in parts for i in range(p.n))
        self.template = "part,vertex,x,y\n" + "".join(rows)

    def encode(self, vertices: np.ndarray) -> bytes:
        # + 0.0 turns -0.0 into 0.0, so equal positions print equal text.
        return (self.template % tuple((vertices + 0.0).ravel().tolist())).encode()


#: Bytes of written npy frames after which their pages are handed back to the OS.
NPY_RELEASE_BYTES = 64 << 20

#: Chunks handed to the hashing thread and not yet hashed, at most.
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
    """``vertices.npy`` written through a memory-mapped temporary file and
    renamed into place when complete, with its sha256 computed on the way.

    The file's size is reserved when it is created, so a full disk is a clean
    error up front rather than a fault in the middle of the run. Frames are
    copied into the map by the caller's thread; a second thread hashes them and
    hands their pages back to the OS every `NPY_RELEASE_BYTES` (otherwise every
    page of the output stays resident and the memory grows with the animation:
    1.7 GB for 5,000 frames of 20,000 vertices). Hashing as the frames are
    written overlaps the hash with the evaluation of the next chunk and spares
    reading the file back for the manifest.
    """

    def __init__(self, path: Path, frames: int, n: int):
        self.path = Path(path)
        self.frames = frames
        self.sha256 = None
        self._released = 0
        self._next = 0
        self._pending = deque()
        self._thread = None
        self.array = None
        self._file = AtomicFile(self.path, readable=True)
        self.tmp = self._file.tmp
        try:
            dtype = np.dtype(np.float64)
            shape = (frames, n, 2)
            head = npy_header(frames, n)
            fh = self._file.fh
            fh.write(head)
            fh.flush()
            size = len(head) + frames * n * 2 * dtype.itemsize
            os.ftruncate(fh.fileno(), size)
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fh.fileno(), 0, size)
            self.array = np.memmap(fh, dtype=dtype, mode="r+", offset=len(head), shape=shape)
            self._digest = hashlib.sha256(head)
        except OSError as exc:
            self.abort()
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(path)) from exc

    def write(self, index: int, positions: np.ndarray) -> None:
        """Frames ``index, index + 1, ...`` of the file. Written in order, they
        are hashed as they come; out of order, the file is hashed at the end."""
        target = self.array[index : index + len(positions)]
        np.add(positions, 0.0, out=target)  # + 0.0 turns -0.0 into 0.0
        if index != self._next:
            self._digest = None
        self._next = index + len(positions)
        if self._thread is None:
            self._thread = ThreadPoolExecutor(1, thread_name_prefix="ccm-npy")
        while len(self._pending) >= NPY_PENDING:
            self._pending.popleft().result()
        self._pending.append(self._thread.submit(self._hash_and_release, target, self._next))

    def _hash_and_release(self, frames: np.ndarray, frames_done: int) -> None:
        if self._digest is not None:
            self._digest.update(frames)  # hashlib lets go of the GIL for large buffers
        self._release(frames_done)

    def _release(self, frames_done: int) -> None:
        mm = getattr(self.array, "_mmap", None)  # numpy keeps the mmap object here
        if mm is None or not hasattr(mm, "madvise") or not hasattr(mmap, "MADV_DONTNEED"):
            return
        # np.memmap maps from the allocation granule holding the data's offset.
        offset = getattr(self.array, "offset", 0) % mmap.ALLOCATIONGRANULARITY
        end = offset + frames_done * self.array.shape[1] * 2 * self.array.itemsize
        end -= end % mmap.PAGESIZE
        if end - self._released < NPY_RELEASE_BYTES:
            return
        # Dropping a shared file mapping's pages keeps their data: dirty pages
        # stay in the page cache and reach the file as usual.
        mm.madvise(mmap.MADV_DONTNEED, self._released, end - self._released)
        self._released = end

    def drain(self) -> None:
        """Wait for the hashing thread and stop it (before the process forks)."""
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            if self._thread is not None:
                self._thread.shutdown(wait=True)
                self._thread = None

    def close(self) -> None:
        """Rename into place and set `sha256`.

        The map is closed without msync: its dirty pages are in the page cache,
        which every reader of the file sees, and reach the disk as usual (as
        the bytes of `atomic_write` do). Syncing 320 MB here cost 0.2 s."""
        self.drain()
        self.array = None
        self._file.commit()
        if self._digest is not None and self._next == self.frames:
            self.sha256 = self._digest.hexdigest()

    def abort(self) -> None:
        for job in self._pending:
            job.cancel()
        if self._thread is not None:
            self._thread.shutdown(wait=True)
            self._thread = None
        self._pending.clear()
        self.array = None
        self._file.abort()
