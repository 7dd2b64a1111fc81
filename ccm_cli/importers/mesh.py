"""Shared pieces of the importers: 2D transforms and their decomposition into
ccm's bone values (docs/method.md §1, ``T · R · S``), triangle-mesh topology (the
boundary loop that becomes a part's outline, docs/method.md §7.4), ear clipping, weight
normalization, names and the rounding that keeps the written files stable.

Everything here is plain numpy on arrays; the format readers sit around it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ccm_cli import limits, tol
from ccm_cli.errors import InputError

#: Digits kept in written numbers: far below any tolerance the tests use, and
#: it keeps float noise (1e-17 residues, -0.0) out of the files.
DIGITS = 12


def clean(x: float) -> float:
    """``x`` rounded to `DIGITS` significant digits, without negative zero."""
    x = float(f"{float(x):.{DIGITS}g}")
    return x + 0.0 if x != 0 else 0.0


def decompose2(m: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Split a (3, 3) affine matrix into ccm's bone values.

    Returns ``(x, y, rotation_deg, sx, sy, skew)`` with ``m = T R S`` exactly
    when ``skew`` (the cosine between the transformed axes) is 0 and the scales
    are not within `tol.SCALE_SNAP` of 1 (those are read as 1); a reflection shows
    as a negative ``sy``.
    """
    a = m[:2, :2]
    sx = math.hypot(a[0, 0], a[1, 0])
    rotation = math.degrees(math.atan2(a[1, 0], a[0, 0]))
    sy = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / sx if sx > 0 else 0.0
    sx = 1.0 if abs(sx - 1.0) <= tol.SCALE_SNAP else sx
    sy = 1.0 if abs(sy - 1.0) <= tol.SCALE_SNAP else sy
    col1 = math.hypot(a[0, 1], a[1, 1])
    skew = 0.0
    if sx > 0 and col1 > 0:
        skew = abs(a[0, 0] * a[0, 1] + a[1, 0] * a[1, 1]) / (sx * col1)
    return float(m[0, 2]), float(m[1, 2]), rotation, sx, sy, skew


def wrap_degrees(d: float) -> float:
    """``d`` wrapped to (-180, 180]."""
    d = math.fmod(d, 360.0)
    if d <= -180.0:
        d += 360.0
    elif d > 180.0:
        d -= 360.0
    return d


def unwrap_degrees(values) -> list[float]:
    """Consecutive angles made to take the short way (each step in (-180, 180]),
    the first wrapped to (-180, 180]."""
    out: list[float] = []
    for v in values:
        out.append(wrap_degrees(v) if not out else out[-1] + wrap_degrees(v - out[-1]))
    return out


def signed_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon (n, 2), positive counter-clockwise."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def ear_clip(points: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate a simple polygon (n, 2) by ear clipping; indices into
    ``points``, triangles counter-clockwise. A degenerate polygon falls back to
    a fan, so every index still appears."""
    n = len(points)
    if n < 3:
        return []
    order = list(range(n))
    if signed_area(points) < 0:
        order.reverse()
    tris: list[tuple[int, int, int]] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(order) > 3 and guard < 10 * n * n:
        guard += 1
        m = len(order)
        for k in range(m):
            i, j, l = order[k - 1], order[k], order[(k + 1) % m]
            a, b, c = points[i], points[j], points[l]
            if cross(a, b, c) <= 0:
                continue
            inside = False
            for q in order:
                if q in (i, j, l):
                    continue
                p = points[q]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i, j, l))
                order.pop(k)
                break
        else:  # no ear (degenerate or self-intersecting): fan the rest
            tris.extend((order[0], order[k], order[k + 1]) for k in range(1, len(order) - 1))
            return tris
    tris.append((order[0], order[1], order[2]))
    return tris


@dataclass
class MeshPart:
    """One part cut from a triangle mesh: the outer boundary loop as outline,
    every other vertex of the component as interior, in the mesh's index order.

    Attributes
    ----------
    outline, interior : list of int
        Mesh vertex indices.
    triangles : (T, 3) int
        Over the part's own numbering (outline first, then interior).
    holes : int
        Boundary loops other than the outline (their vertices are interior).
    """

    outline: list[int]
    interior: list[int]
    triangles: np.ndarray
    holes: int = 0
    notes: list[str] = field(default_factory=list)


def mesh_parts(
    triangles: np.ndarray, points: np.ndarray, *, file: str, what: str
) -> list[MeshPart]:
    """Cut a triangle mesh into parts, one per connected component.

    Parameters
    ----------
    triangles : (T, 3) int
    points : (n, 2) float, bind positions (to orient loops and pick the outer one)

    The outline of a component is its boundary loop of largest area, made
    counter-clockwise and started at its smallest vertex index, so the result
    does not depend on how the source happened to order its triangles.
    """
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    triangles = triangles[
        (triangles[:, 0] != triangles[:, 1])
        & (triangles[:, 1] != triangles[:, 2])
        & (triangles[:, 0] != triangles[:, 2])
    ]
    if len(triangles) == 0:
        raise InputError(f"{what}: no triangles", file=file)
    # Connected components (union-find over the triangles' vertices).
    parent = {int(v): int(v) for v in np.unique(triangles)}

    def find(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b, c in triangles.tolist():
        for u, w in ((a, b), (b, c)):
            ru, rw = find(u), find(w)
            if ru != rw:
                parent[max(ru, rw)] = min(ru, rw)
    comp_of_tri = np.array([find(int(t[0])) for t in triangles])
    parts = []
    for root in sorted(set(comp_of_tri.tolist())):
        tris = triangles[comp_of_tri == root]
        parts.append(_component(tris, points, file=file, what=what))
    return parts


def _component(tris: np.ndarray, points: np.ndarray, *, file: str, what: str) -> MeshPart:
    edges: dict[tuple[int, int], int] = {}
    for a, b, c in tris.tolist():
        for u, w in ((a, b), (b, c), (c, a)):
            key = (min(u, w), max(u, w))
            edges[key] = edges.get(key, 0) + 1
    boundary = sorted(k for k, count in edges.items() if count == 1)
    if not boundary:
        raise InputError(f"{what}: the mesh is closed (no boundary loop)", file=file)
    nbrs: dict[int, list[int]] = {}
    for u, w in boundary:
        nbrs.setdefault(u, []).append(w)
        nbrs.setdefault(w, []).append(u)
    bad = sorted(v for v, ns in nbrs.items() if len(ns) != 2)
    if bad:
        raise InputError(
            f"{what}: the mesh's boundary is not a set of simple loops "
            f"(vertex {bad[0]} has {len(nbrs[bad[0]])} boundary edges)",
            file=file,
        )
    loops: list[list[int]] = []
    seen: set[int] = set()
    for start in sorted(nbrs):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        prev, cur = start, min(nbrs[start])
        while cur != start:
            loop.append(cur)
            seen.add(cur)
            a, b = nbrs[cur]
            prev, cur = cur, (b if a == prev else a)
        loops.append(loop)
    areas = [signed_area(points[loop]) for loop in loops]
    outer = max(range(len(loops)), key=lambda i: (abs(areas[i]), -i))
    outline = loops[outer]
    if areas[outer] < 0:
        outline = [outline[0]] + outline[:0:-1]
    if len(outline) < 3:
        raise InputError(f"{what}: the boundary loop has fewer than 3 vertices", file=file)
    on_outline = set(outline)
    interior = sorted(set(np.unique(tris).tolist()) - on_outline)
    index = {v: i for i, v in enumerate(outline + interior)}
    local = np.array([[index[v] for v in t] for t in tris.tolist()], dtype=np.int64)
    return MeshPart(outline, interior, local, holes=len(loops) - 1)


def normalize_weights(pairs: list[tuple[str, float]], *, file: str, what: str) -> dict[str, float]:
    """A weight map summing to 1: equal names merged, zeros dropped, divided by
    the sum, written in a stable order (largest first, then by name)."""
    merged: dict[str, float] = {}
    for name, w in pairs:
        if w > 0:
            merged[name] = merged.get(name, 0.0) + float(w)
    total = sum(merged.values())
    if not total > 0 or not math.isfinite(total):
        raise InputError(f"{what}: weights sum to {total}, expected a positive sum", file=file)
    items = sorted(merged.items(), key=lambda kv: (-kv[1], kv[0]))
    out = {name: clean(w / total) for name, w in items}
    out = {name: w for name, w in out.items() if w > 0}
    # Rounding can leave the sum a few 1e-12 off; give the residue to the largest.
    residue = 1.0 - sum(out.values())
    first = next(iter(out))
    out[first] = clean(out[first] + residue)
    return out


def unique_names(names: list[str], fallback: str) -> list[str]:
    """Names made unique deterministically: empty ones become ``fallback<i>``,
    repeats get ``_2``, ``_3``, ... in order of appearance."""
    taken: set[str] = set()
    out = []
    for i, name in enumerate(names):
        base = name or f"{fallback}{i}"
        cand, k = base, 2
        while cand in taken:
            cand, k = f"{base}_{k}", k + 1
        taken.add(cand)
        out.append(cand)
    return out


def say(name) -> str:
    """A name as messages quote it: on one line (newlines and other control
    characters escaped, as ``repr`` does) and cut when very long."""
    text = str(name)
    if len(text) > 80:
        text = f"{text[:60]}...({len(text)} characters)"
    return repr(text)


def file_stem(name: str) -> str:
    """A name that is safe inside a file name (``walk/left`` -> ``walk_left``)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")
    return stem or "animation"


def detect_fps(times, *, default: float = 24.0) -> float:
    """The common frame rate on whose grid every key time lies, among the usual
    ones, or ``default``."""
    times = [float(t) for t in times]
    for fps in (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 120.0):
        if all(abs(t * fps - round(t * fps)) < tol.FPS_GRID for t in times):
            return fps
    return default


def check_frames(times, fps: float, *, file: str, what: str) -> None:
    """Refuse an animation whose key times span more frames at ``fps`` than
    ``CCM_MAX_FRAMES`` allows, before any of it is resampled on that grid."""
    span = max(times) - min(0.0, *times)
    frames = span * fps
    if limits.FRAMES.exceeded(frames):
        raise InputError(
            f"{what}: keys over {span:.6g} s at {fps:g} fps: " + limits.FRAMES.message(frames),
            file=file,
        )
