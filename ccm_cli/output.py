"""Writing outputs safely: every file goes to a temporary name in its folder
and is renamed into place, so an interrupted run leaves only whole files."""

from __future__ import annotations

import mmap
import os
from pathlib import Path

import numpy as np

from ccm_cli.errors import OutputError
from ccm_cli.layout import PartLayout

TEMP_PREFIX = ".ccm-tmp-"


def temp_path(path: Path) -> Path:
    """A temporary sibling of ``path`` that ccm recognises as its own."""
    return path.with_name(f"{TEMP_PREFIX}{os.getpid()}-{path.name}")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(path)) from exc
    except BaseException:
        # Interrupted between open and rename: leave no temporary file behind.
        tmp.unlink(missing_ok=True)
        raise


def frame_name(frame: int, width: int, ext: str) -> str:
    """``frame_00012.png`` with ``width`` digits."""
    return f"frame_{frame:0{width}d}.{ext}"


def frame_width(count: int) -> int:
    """Digits of frame numbers: max(5, digits of the last frame index)."""
    return max(5, len(str(max(count - 1, 0))))


class CsvWriter:
    """Vertex CSVs (SPEC §5): ``part,vertex,x,y``, shortest round-trip floats."""

    def __init__(self, parts: list[PartLayout]):
        self.prefix = [f"{p.name},{i}," for p in parts for i in range(p.n)]

    def encode(self, vertices: np.ndarray) -> bytes:
        # + 0.0 turns -0.0 into 0.0, so equal positions print equal text.
        xy = (vertices + 0.0).tolist()
        rows = [f"{pre}{x!r},{y!r}" for pre, (x, y) in zip(self.prefix, xy, strict=True)]
        return ("part,vertex,x,y\n" + "\n".join(rows) + "\n").encode()


#: Bytes of written npy frames after which their pages are handed back to the OS.
NPY_RELEASE_BYTES = 64 << 20


class NpyWriter:
    """``vertices.npy`` written through a memory-mapped temporary file and
    renamed into place when complete.

    Written pages are flushed and dropped from this process every
    `NPY_RELEASE_BYTES`: otherwise every page of the output stays resident and
    the memory grows with the animation (1.7 GB for 5,000 frames of 20,000
    vertices)."""

    def __init__(self, path: Path, frames: int, n: int):
        self.path = Path(path)
        self.tmp = temp_path(self.path)
        self._released = 0
        try:
            self.array = np.lib.format.open_memmap(
                self.tmp, mode="w+", dtype=np.float64, shape=(frames, n, 2)
            )
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(path)) from exc

    def write(self, index: int, positions: np.ndarray) -> None:
        self.array[index : index + len(positions)] = positions + 0.0
        self._release(index + len(positions))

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
        self.array.flush()
        mm.madvise(mmap.MADV_DONTNEED, self._released, end - self._released)
        self._released = end

    def close(self) -> None:
        self.array.flush()
        del self.array
        try:
            os.replace(self.tmp, self.path)
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", file=str(self.path)) from exc

    def abort(self) -> None:
        self.array = None
        self.tmp.unlink(missing_ok=True)
