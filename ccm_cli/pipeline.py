"""From files to positions: animation sampling and chunked evaluation over
frames (method specs are `ccm_cli.methods.specs`, re-exported here).

Frames are evaluated in chunks whose bounds are multiples of a chunk size fixed
by the rig alone, so every frame is computed by the same operations on the same
arrays whatever range a run asks for: a ``--frames`` shard writes the same bytes
as the full run, and memory stays bounded on long animations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ccm_cli import formats, tol, transforms
from ccm_cli.errors import InputError
from ccm_cli.keyframes import Channel, sample_channels
from ccm_cli.methods import Chunk
from ccm_cli.methods.lbs import Skinning
from ccm_cli.methods.specs import MethodSpec, parse_spec, parse_specs  # noqa: F401 (re-exported)
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

#: Vertex-frames per chunk (positions of one method: 16 MiB of float64).
CHUNK_VERTEX_FRAMES = 1 << 20
MAX_CHUNK_FRAMES = 256
#: Frames whose poses are sampled in one call. Keyframe sampling is elementwise
#: in time (each frame's bits are its own), and its Python overhead per call
#: dominates at small chunks, so poses are sampled for many chunks at once.
POSE_BLOCK_FRAMES = 4096
#: Most bone-frames whose world and skinning matrices are computed in one
#: call (two arrays of 18 MiB). The world matrices are a loop over the bones
#: (a child after its parent), one batched product per bone: per 32-frame
#: chunk, a 128-bone chain cost 16 ns per vertex-frame in that loop's calls
#: alone; per block of chunks, a fraction of that.
MATRIX_BLOCK_BONE_FRAMES = 1 << 18


# -- animation --------------------------------------------------------------


def frame_count(anim) -> int:
    """``floor(duration * fps + 0.5) + 1`` frames (the README's Formats)."""
    return math.floor(anim.duration * anim.fps + 0.5) + 1


class Animator:
    """Samples an animation's tracks at frames, as pose offsets (docs/method.md §1)."""

    def __init__(self, rig: RigData, anim):
        self.bones = rig.skeleton.n
        self.fps = float(anim.fps)
        self.count = frame_count(anim)
        self.channels = []
        for bone, track in anim.tracks.items():
            b = rig.bone_index[bone]
            for name in ("rotation", "translation", "scale"):
                keys = getattr(track, name)
                if keys:
                    self.channels.append((b, name, Channel.from_keys(keys)))

    def poses(self, frames: np.ndarray) -> Poses:
        """Poses at frame indices (F,)."""
        times = np.asarray(frames, dtype=np.float64) / self.fps
        poses = Poses.rest(len(times), self.bones)
        sampled = sample_channels([channel for _, _, channel in self.channels], times)
        for (b, name, _), values in zip(self.channels, sampled, strict=True):
            if name == "rotation":
                poses.rotation[:, b] = values[:, 0]
            else:
                getattr(poses, name)[:, b] = values
        return poses


# -- evaluation -------------------------------------------------------------


def chunk_frames(n_vertices: int) -> int:
    """Frames per chunk for a rig of ``n_vertices``: a power of two, fixed by the rig."""
    size = MAX_CHUNK_FRAMES
    while size > 1 and size * n_vertices > CHUNK_VERTEX_FRAMES:
        size //= 2
    return size


def chunks(count: int, start: int, stop: int, size: int):
    """Aligned chunks covering frames ``start <= n < stop`` of ``count``.

    Yields ``(frames, keep)``: every frame of an aligned chunk, and the mask of
    those inside the range.
    """
    for first in range(start - start % size, stop, size):
        frames = np.arange(first, min(first + size, count))
        yield frames, (frames >= start) & (frames < stop)


@dataclass
class Evaluator:
    """A rig, an animation and methods, evaluated chunk by chunk."""

    rig: RigData
    animator: Animator
    methods: list
    anim_file: str = "anim.json"

    @property
    def count(self) -> int:
        return self.animator.count

    @property
    def chunk_size(self) -> int:
        return chunk_frames(self.rig.n)

    @cached_property
    def skinning(self) -> Skinning:
        return Skinning(self.rig.weights, self.rig.rest)

    def _poses(self, start: int, stop: int):
        """Yield ``(frames, keep, poses, (world, skin))`` per aligned chunk,
        poses sampled and matrices computed in blocks of whole chunks
        (`POSE_BLOCK_FRAMES`, `MATRIX_BLOCK_BONE_FRAMES`)."""
        size = self.chunk_size
        most = min(POSE_BLOCK_FRAMES, MATRIX_BLOCK_BONE_FRAMES // max(self.rig.skeleton.n, 1))
        block = max(size, most - most % size)
        first = start - start % size
        for lo in range(first, stop, block):
            hi = min(lo + block, stop - (stop - first) % -size, self.count)
            poses = self.animator.poses(np.arange(lo, hi))
            world = self.rig.skeleton.world_last(poses).transpose(1, 2, 0, 3)  # (3, 3, B, F)
            skin = transforms.matmul_last(world, self.rig.bind_inv.transpose(1, 2, 0)[..., None])
            world, skin = (np.ascontiguousarray(m.transpose(3, 2, 0, 1)) for m in (world, skin))
            for frames, keep in chunks(self.count, max(start, lo), min(stop, hi), size):
                part = slice(frames[0] - lo, frames[-1] + 1 - lo)
                yield frames, keep, poses[part], (world[part], skin[part])

    def run(self, start: int = 0, stop: int | None = None):
        """Yield ``(chunk, keep, positions)`` per chunk, positions one (F, n, 2)
        array per method, with every method's preconditions checked."""
        stop = self.count if stop is None else stop
        for frames, keep, poses, matrices in self._poses(start, stop):
            chunk = Chunk(self.rig, poses, frames, skinning=self.skinning, matrices=matrices)
            out = []
            for method in self.methods:
                try:
                    method.check(chunk)
                except InputError as exc:
                    exc.file = exc.file or self.anim_file
                    raise
                positions = method.evaluate(chunk)
                self._check_finite(method, chunk, positions)
                out.append(positions)
            yield chunk, keep, out

    def _check_finite(self, method, chunk, positions) -> None:
        # One sum is ~10x cheaper than isfinite over the array, and is finite
        # whenever every term is (short of overflow, which the full test then clears).
        total = np.sum(positions)
        if np.isfinite(total) and abs(total) <= tol.MAX_COORDINATE:
            return
        bad = ~(np.abs(positions) <= tol.MAX_COORDINATE).all(axis=-1)  # NaN is bad too
        if not bad.any():
            return
        f, v = (int(a[0]) for a in np.nonzero(bad))
        value = positions[f, v].tolist()
        raise InputError(
            f"frame {int(chunk.frames[f])}: {method.name} gives a non-finite or out-of-range "
            f"position {value} for {self.rig.vertex_name(v)}; expected finite positions "
            f"within {tol.MAX_COORDINATE:g} (check scales and weights)",
            file=self.anim_file,
        )


def load(rig_path, anim_path, rig=None):
    """Load and check both files, returning ``(RigData, Animator)``; ``rig``,
    the `formats.Rig` of ``rig_path`` when the caller has loaded it already."""
    rig = formats.load_rig(rig_path) if rig is None else rig
    anim = formats.load_anim(anim_path, rig=rig)
    data = RigData.from_rig(rig, file=str(rig_path))
    return data, Animator(data, anim)


def evaluate_positions(rig, anim, spec: str = "ccm", frames=None) -> np.ndarray:
    """Positions of every vertex at the given frames (all by default), (F, n, 2).

    ``rig`` and ``anim`` are `formats.Rig`/`formats.Animation` models (or a
    `RigData` for ``rig``). For scripts and tests; the CLI streams instead.
    """
    data = rig if isinstance(rig, RigData) else RigData.from_rig(rig)
    animator = Animator(data, anim)
    method = parse_spec(spec).build(data)
    frames = np.arange(animator.count) if frames is None else np.asarray(frames, dtype=np.int64)
    evaluator = Evaluator(data, animator, [method])
    out = []
    lo, hi = (int(frames.min()), int(frames.max()) + 1) if len(frames) else (0, 0)
    for chunk, keep, (positions,) in evaluator.run(lo, hi):
        wanted = np.isin(chunk.frames, frames) & keep
        if wanted.any():
            out.append(positions[wanted])
    result = np.concatenate(out) if out else np.zeros((0, data.n, 2))
    order = np.searchsorted(np.unique(frames), frames)
    return result[order]
