"""Exporters: a method's frames taken back to engines (``ccm export``).

`export` evaluates a method over every frame of an animation and writes one
glTF 2.0 file that plays those frames in any glTF runtime: the rig as a
skinned mesh, the animation's bone channels, and the method's correction over
linear blend skinning as morph targets in rest space (`bake` has the
arithmetic, `gltf` the file, `mesh` the triangles). Nothing here prints: the
caller gets a `Report` and the warnings through ``warn``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ccm_cli import files, pipeline
from ccm_cli.errors import UsageError
from ccm_cli.exporters import bake
from ccm_cli.exporters.bake import DEFAULT_TOL, SVD, Playback, distance, per_frame, worst

#: ``--targets`` values: one target per frame, a fixed count, or the fewest
#: that reach the tolerance.
PER_FRAME, AUTO = None, "auto"


@dataclass
class Report:
    """What an export wrote and how closely the file plays the method.

    Attributes
    ----------
    paths : list of Path, the files written (``.glb``, or ``.gltf`` and ``.bin``)
    bytes : int, their total size
    frames : int
    targets : int, morph targets stored
    mode : "none", "per-frame" or "svd"
    error : float, the worst distance (rig units) between a vertex as the file
        plays it and as the method places it, over every frame
    size : float, the rig's size (diagonal of its bind bounding box)
    where : str, the vertex and frame of that worst error
    """

    paths: list
    bytes: int
    frames: int
    targets: int
    mode: str
    error: float
    size: float
    where: str

    @property
    def relative(self) -> float:
        return self.error / self.size

    def summary(self, spec: str) -> str:
        kind = {
            "none": "no morph targets",
            "per-frame": f"{self.targets} morph targets (one per frame)",
            "svd": f"{self.targets} morph targets (truncated SVD)",
        }[self.mode]
        return (
            f"wrote {self.paths[0]} ({self.bytes:,} bytes"
            + (f" with {self.paths[1].name}" if len(self.paths) > 1 else "")
            + f"): {spec}, {self.frames} frames, {kind}; worst error {self.error:.3g} rig units "
            f"({self.relative:.3g} of the rig's size) at {self.where}"
        )


def parse_targets(text: str | None):
    """``--targets``: None (one per frame), ``"auto"`` or a count >= 0."""
    if text is None:
        return PER_FRAME
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        count = int(text)
    except ValueError:
        count = -1
    if count < 0:
        raise UsageError(f"--targets {text!r}: expected a number of morph targets >= 0, or auto")
    return count


def output_paths(out, *, gltf: bool, force: bool, inputs=()) -> list[Path]:
    """The files an export to ``out`` writes, checked before any work:
    the right suffix, not an input, not existing unless ``force``."""
    out = Path(out)
    suffix = ".gltf" if gltf else ".glb"
    if out.suffix.lower() != suffix:
        flag = "with --gltf" if gltf else "without --gltf"
        raise UsageError(f"-o {str(out)!r}: expected a {suffix} file {flag}")
    paths = [out] + ([out.with_suffix(".bin")] if gltf else [])
    sources = {os.path.realpath(p) for p in inputs}
    for path in paths:
        if os.path.realpath(path) in sources:
            raise UsageError(f"{path}: is an input file; expected another output path")
        if os.path.isdir(path):
            raise UsageError(f"{path}: is a folder; expected a file path")
        if os.path.lexists(path) and not force:
            raise UsageError(f"{path}: exists; use --force to replace it")
    return paths


def export(
    rig_path,
    anim_path,
    out,
    *,
    spec: str = "ccm",
    gltf: bool = False,
    targets=PER_FRAME,
    tol: float | None = None,
    force: bool = False,
    warn=print,
) -> Report:
    """Write ``out`` (a ``.glb``, or with ``gltf`` a ``.gltf`` and its ``.bin``)
    playing ``anim_path`` on ``rig_path`` as method ``spec`` computes it.

    ``targets``: `PER_FRAME` (one morph target per frame), a count (a
    truncated SVD of the per-frame displacements) or `AUTO` (the fewest whose
    worst vertex error is at most ``tol`` rig units, by default `DEFAULT_TOL`
    of the rig's size). Nothing is written on an error.
    """
    paths = output_paths(out, gltf=gltf, force=force, inputs=[rig_path, anim_path])
    method_spec = pipeline.parse_spec(spec)
    if tol is not None and not tol > 0:
        raise UsageError(f"--tol {tol}: expected a tolerance > 0 (rig units)")
    rig, animator = pipeline.load(rig_path, anim_path)
    method = method_spec.build(rig)
    for line in dict.fromkeys(method.warnings):
        warn(line)
    corrective = method_spec.name != "lbs"
    if not corrective and targets not in (PER_FRAME, AUTO, 0):
        raise UsageError(f"--targets {targets}: lbs has no correction over LBS to store")
    if isinstance(targets, int) and targets > animator.count:
        raise UsageError(
            f"--targets {targets}: expected at most {animator.count}, the animation's frames"
        )
    if tol is not None and targets != AUTO:
        warn(f"--tol {tol:g} is for --targets auto; ignored")
    tol = DEFAULT_TOL * rig.size if tol is None else float(tol)

    from ccm_cli.exporters import mesh

    triangles, notes = mesh.part_triangles(rig)
    for line in notes:
        warn(line)
    play = Playback.from_rig(rig, animator, triangles)
    evaluator = pipeline.Evaluator(rig, animator, [method], anim_file=str(anim_path))

    # One pass: the method's positions and, for a corrective method, the
    # rest-space displacements that reach them through the file's skinning.
    count, n = animator.count, rig.n
    positions = np.empty((count, n, 2))
    deltas = np.zeros((count, n, 2)) if corrective else None
    truncated = play.influences.truncated
    cut = (0.0, 0, 0)
    for chunk, keep, (p,) in evaluator.run():
        frames = chunk.frames[keep]
        p = p[keep]
        positions[frames] = p
        skin = play.skin(frames)
        if corrective:
            deltas[frames] = bake.rest_corrections(
                skin,
                play.influences,
                play.rest,
                p,
                size=rig.size,
                frames=frames,
                rig=rig,
                label=method_spec.text,
                file=str(anim_path),
            )
        if truncated.any():
            plain = bake.skin_apply(skin, play.influences, play.rest)
            err = distance(plain, chunk.lbs[keep])[:, truncated]
            e, f, v = worst(err, frames)
            if e > cut[0]:
                cut = (e, f, int(np.nonzero(truncated)[0][v]))
    if truncated.any():
        warn(_truncation_warning(rig, play.influences, cut, corrective))

    if not corrective:
        mode = "none"
    elif targets is PER_FRAME:
        play.basis = per_frame(deltas, len(str(max(count - 1, 0)))).rounded()
        mode = "per-frame"
    else:
        svd = SVD(deltas)
        count_ = targets if targets != AUTO else _fewest(play, svd, positions, tol, rig)
        play.basis = svd.basis(min(count_, svd.rank)).rounded()
        mode = "svd"
    if play.basis is not None and not play.basis.count:
        play.basis, mode = None, "none"

    error, frame, vertex = _error(play, positions)
    from ccm_cli.exporters import gltf as gltf_writer

    name = rig.name or Path(rig_path).stem
    extras = {
        "ccm": {
            "method": method_spec.text,
            "fps": float(animator.fps),
            "frames": count,
            "morph_targets": mode,
        }
    }
    doc, blob = gltf_writer.document(
        play, name=name, animation=_anim_name(anim_path), extras=extras
    )
    files.make_folder(paths[0].parent)
    if gltf:
        files.atomic_write(paths[1], blob)
        files.atomic_write(paths[0], gltf_writer.gltf_json(doc, paths[1].name))
    else:
        files.atomic_write(paths[0], gltf_writer.glb(doc, blob))
    return Report(
        paths=paths,
        bytes=sum(p.stat().st_size for p in paths),
        frames=count,
        targets=0 if play.basis is None else play.basis.count,
        mode=mode,
        error=error,
        size=rig.size,
        where=f"{rig.vertex_name(vertex)}, frame {frame}",
    )


def _anim_name(anim_path) -> str:
    """``walk`` for ``hero.walk.anim.json``; the file's stem otherwise."""
    name = Path(anim_path).name
    for suffix in (".json", ".anim"):
        name = name.removesuffix(suffix)
    return name.rsplit(".", 1)[-1] or name


def _blocks(count: int, n: int):
    size = pipeline.chunk_frames(n)
    for lo in range(0, count, size):
        yield np.arange(lo, min(lo + size, count))


def _error(play: Playback, positions: np.ndarray) -> tuple[float, int, int]:
    """The worst distance between the file's playback and ``positions`` (F, n, 2)."""
    best = (0.0, 0, 0)
    for frames in _blocks(play.count, play.rig.n):
        e = worst(distance(play.positions(frames), positions[frames]), frames)
        if e[0] > best[0] or np.isnan(e[0]):
            best = e
    return best


def _fewest(play: Playback, svd: SVD, positions: np.ndarray, tol: float, rig) -> int:
    """The fewest SVD targets whose playback is within ``tol`` of ``positions``:
    doubling, then bisection (the worst error falls with the count; the count
    returned is one that was measured to pass)."""

    def error(count: int) -> float:
        play.basis = svd.basis(count).rounded() if count else None
        return _error(play, positions)[0]

    if error(0) <= tol:
        return 0
    top = error(svd.rank)
    if not top <= tol:
        raise UsageError(
            f"--tol {tol:g}: not reached even with {svd.rank} morph targets (worst error "
            f"{top:.3g} rig units, {top / rig.size:.3g} of the rig's size, at float32 "
            "precision); expected a larger --tol"
        )
    lo, hi = 0, svd.rank  # error(lo) > tol >= error(hi)
    step = 1
    while step < hi:
        if error(step) <= tol:
            hi = step
            break
        lo, step = step, step * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if error(mid) <= tol:
            hi = mid
        else:
            lo = mid
    return hi


def _truncation_warning(rig, infl, cut, corrective: bool) -> str:
    count = int(np.count_nonzero(infl.truncated))
    v = int(np.argmax(infl.dropped))
    e, f, where = cut
    tail = (
        "the morph targets carry the difference"
        if corrective
        else "the file's skinning differs from ccm's LBS by that much"
    )
    return (
        f"{count} vertices have more than 4 bone influences: kept the 4 largest and "
        f"renormalized (up to {infl.dropped[v]:.3g} of weight dropped, at {rig.vertex_name(v)}); "
        f"skinning with them moves a vertex up to {e:.3g} rig units ({e / rig.size:.3g} of the "
        f"rig's size) from LBS with every influence, at {rig.vertex_name(where)}, frame {f}; "
        + tail
    )
