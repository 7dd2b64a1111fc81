"""What a rig or an animation must satisfy beyond the shape of each field
(README, "Formats"): unique names, names that resolve (parents, weight maps, poses,
samples, tracks), a forest of bones, weights that sum to 1 (within
`tol.WEIGHT_SUM`; the engine divides them by their sum, docs/method.md), indices
in range, sample vertices in a cluster, no vertex sampled twice in a pose, one
tension per cluster vertex, key times that increase.

Each check takes a parsed model and returns every problem as (location,
message). The checks on large arrays decide for all items at once whether
any can be wrong, and look at them one by one only then: a large valid rig
costs little.
"""

from __future__ import annotations

import difflib
import math
import re
from itertools import chain, repeat

from ccm_cli import tol
from ccm_cli.errors import AnimError, json_path
from ccm_cli.formats.models import Animation, Part, Problem, Rig, Sample, describe, num, plural


def _unknown(what: str, name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f' (did you mean "{close[0]}"?)' if close else ""
    return f"unknown {what} {describe(name)}{hint}"


_INDEX_KEY = re.compile(r"[0-9]+")


def _bone_problems(rig: Rig) -> list[Problem]:
    found: list[Problem] = []
    index: dict[str, int] = {}
    for i, bone in enumerate(rig.bones):
        if bone.name in index:
            found.append(
                (
                    ("bones", i, "name"),
                    f"duplicate bone name {describe(bone.name)} (also bones[{index[bone.name]}])",
                )
            )
        else:
            index[bone.name] = i
    parent: list[int | None] = []
    for i, bone in enumerate(rig.bones):
        if bone.parent is not None and bone.parent not in index:
            found.append((("bones", i, "parent"), _unknown("bone", bone.parent, index)))
        parent.append(index.get(bone.parent) if bone.parent is not None else None)
    # Walk up from each bone; meeting a bone of the current walk closes a cycle.
    state = [0] * len(rig.bones)  # 0 unseen, 1 on the current walk, 2 done
    for start in range(len(rig.bones)):
        walk: list[int] = []
        node: int | None = start
        while node is not None and state[node] == 0:
            state[node] = 1
            walk.append(node)
            node = parent[node]
        if node is not None and state[node] == 1:
            cycle = walk[walk.index(node) :]
            first = min(cycle)
            at = cycle.index(first)
            cycle = cycle[at:] + cycle[:at] + [first]
            names = " -> ".join(rig.bones[j].name for j in cycle)
            found.append((("bones", first, "parent"), f"parents form a cycle: {names}"))
        for j in walk:
            state[j] = 2
    return found


def _weight_problems(weights: dict[str, float], loc: tuple, bones: set[str]) -> list[Problem]:
    found: list[Problem] = [
        ((*loc, name), _unknown("bone", name, bones)) for name in weights if name not in bones
    ]
    try:
        total = math.fsum(weights.values())
    except OverflowError:  # weights near the float range, under a raised CCM_MAX_MAGNITUDE
        total = math.inf
    if abs(total - 1) > tol.WEIGHT_SUM:
        found.append((loc, f"weights sum to {num(total)}, expected 1"))
    return found


def _suspect_maps(maps: list[dict[str, float]], bones: set[str]) -> list[int]:
    """Indices of the weight maps in which `_weight_problems` may find something,
    in order: a sum off 1 or a name not in `bones`.

    The per-vertex work is done by builtins over all maps at once (math.fsum
    rounds exactly, as `_weight_problems` does), so a valid 100,000-vertex part
    costs a few milliseconds; only the maps found here are looked at one by one.
    """
    try:
        sums = list(map(math.fsum, map(dict.values, maps)))
    except OverflowError:  # as in `_weight_problems`: let it look at every map
        return list(range(len(maps)))
    # A narrower window than the tolerance: rounding at its edge cannot hide a
    # map, and one inside it by a hair is simply looked at again.
    lo, hi = 1 - tol.WEIGHT_SUM / 2, 1 + tol.WEIGHT_SUM / 2
    suspect = [v for v, total in enumerate(sums) if not lo <= total <= hi]
    if not bones.issuperset(chain.from_iterable(maps)):
        suspect = sorted({*suspect, *(v for v, w in enumerate(maps) if not bones.issuperset(w))})
    return suspect


def _part_problems(rig: Rig) -> list[Problem]:
    found: list[Problem] = []
    bones = {bone.name for bone in rig.bones}
    seen: dict[str, int] = {}
    for p, part in enumerate(rig.parts):
        at = ("parts", p)
        if part.name in seen:
            found.append(
                (
                    (*at, "name"),
                    f"duplicate part name {describe(part.name)} (also parts[{seen[part.name]}])",
                )
            )
        else:
            seen[part.name] = p
        n_outline, n_interior = len(part.outline), len(part.interior)
        for field, maps, n, what in (
            ("weights", part.weights, n_outline, "outline"),
            ("interior_weights", part.interior_weights, n_interior, "interior"),
        ):
            if len(maps) != n:
                found.append(
                    (
                        (*at, field),
                        f"expected {plural(n, 'weight map')}, one per {what} vertex, "
                        f"got {len(maps)}",
                    )
                )
            for v in _suspect_maps(maps, bones):
                found += _weight_problems(maps[v], (*at, field, v), bones)
        clusters: dict[str, int] = {}
        for c, cluster in enumerate(part.clusters):
            if cluster.name in clusters:
                found.append(
                    (
                        (*at, "clusters", c, "name"),
                        f"duplicate cluster name {describe(cluster.name)} "
                        f"(also parts[{p}].clusters[{clusters[cluster.name]}])",
                    )
                )
            else:
                clusters[cluster.name] = c
            vertices = cluster.vertices
            if max(vertices, default=-1) < n_outline and len(set(vertices)) == len(vertices):
                continue  # all in range and distinct: the loop below would find nothing
            first: dict[int, int] = {}
            for k, vertex in enumerate(vertices):
                where = (*at, "clusters", c, "vertices", k)
                if vertex >= n_outline:
                    found.append((where, _out_of_range(vertex, n_outline, "outline vertices")))
                elif vertex in first:
                    found.append(
                        (where, f"vertex {vertex} is listed twice (also [{first[vertex]}])")
                    )
                else:
                    first[vertex] = k
        if any(cluster.tension is not None for cluster in part.clusters):
            found += _tension_problems(part, at)
        n = n_outline + n_interior
        if part.triangles and max(map(max, part.triangles)) >= n:
            for t, triangle in enumerate(part.triangles):
                for k, vertex in enumerate(triangle):
                    if vertex >= n:
                        what = "outline and interior vertices" if n_interior else "outline vertices"
                        found.append(((*at, "triangles", t, k), _out_of_range(vertex, n, what)))
    return found


def _tension_problems(part: Part, at: tuple) -> list[Problem]:
    """A vertex in two clusters that set different tensions has no one tension."""
    found: list[Problem] = []
    first: dict[int, int] = {}  # vertex -> the first cluster that sets its tension
    for c, cluster in enumerate(part.clusters):
        if cluster.tension is None:
            continue
        for vertex in cluster.vertices:
            other = first.setdefault(vertex, c)
            if other != c and part.clusters[other].tension != cluster.tension:
                found.append(
                    (
                        (*at, "clusters", c, "tension"),
                        f"vertex {vertex} is also in cluster "
                        f"{describe(part.clusters[other].name)} (tension "
                        f"{num(part.clusters[other].tension)}), which sets another tension; "
                        f"expected one tension per vertex, got {num(cluster.tension)}",
                    )
                )
                break
    return found


def _out_of_range(vertex: int, n: int, what: str) -> str:
    shown = vertex if vertex < 10**_INDEX_DIGITS else f"of over {_INDEX_DIGITS} digits"
    return f"vertex index {shown} is out of range: the part has {n} {what} (0 to {n - 1})"


#: Digits beyond which a vertex index key is not turned into an int (Python
#: refuses over 4,300 digits); no part has that many vertices.
_INDEX_DIGITS = 30


def _index(key: str) -> int:
    """A vertex index key (digits) as an int; one of more than `_INDEX_DIGITS`
    digits, leading zeros aside, as 10**_INDEX_DIGITS, beyond every part."""
    digits = key.lstrip("0") or "0"
    return int(digits) if len(digits) <= _INDEX_DIGITS else 10**_INDEX_DIGITS


def _pose_problems(rig: Rig) -> list[Problem]:
    found: list[Problem] = []
    bones = {bone.name for bone in rig.bones}
    used = {s.pose for s in rig.cluster_samples} | {s.pose for s in rig.psd_shapes}
    for pose, channels in rig.poses.items():
        for bone, offsets in channels.items():
            if bone not in bones:
                found.append((("poses", pose, bone), _unknown("bone", bone, bones)))
            # Pose space measures scale by its log (docs/method.md §5.1).
            if pose in used and offsets.scale is not None and min(offsets.scale) <= 0:
                found.append(
                    (
                        ("poses", pose, bone, "scale"),
                        "expected scales > 0 in a sample pose (pose space uses their log), "
                        f"got [{num(offsets.scale[0])}, {num(offsets.scale[1])}]",
                    )
                )
    return found


def _fine_sample(sample: Sample, part: Part, field: str, clustered: set, seen: dict) -> bool:
    """Whether `_sample_problems` would find nothing in the positions of `sample`
    (a sample of `part`): decided for all of them at once, where the loop there
    looks at each key (a PSD shape may give a position for every vertex)."""
    keys = list(sample.positions)
    if not keys:
        return True
    if not all(map(str.isascii, keys)) or not all(map(str.isdigit, keys)):
        return False  # ASCII digits: what _INDEX_KEY matches
    if max(map(len, keys)) > _INDEX_DIGITS:
        return False
    vertices = list(map(int, keys))
    if field == "cluster_samples":
        if max(vertices) >= len(part.outline) or not clustered.issuperset(vertices):
            return False
    elif max(vertices) >= part.n_vertices:
        return False
    triples = set(zip(repeat(sample.pose), repeat(sample.part), vertices))
    return len(triples) == len(keys) and seen.keys().isdisjoint(triples)


def _sample_problems(rig: Rig, field: str) -> list[Problem]:
    found: list[Problem] = []
    parts = {}
    for part in rig.parts:
        parts.setdefault(part.name, part)
    seen: dict[tuple[str, str, int], tuple] = {}
    for s, sample in enumerate(getattr(rig, field)):
        at = (field, s)
        if sample.pose not in rig.poses:
            found.append(((*at, "pose"), _unknown("pose", sample.pose, rig.poses)))
        part = parts.get(sample.part)
        if part is None:
            found.append(((*at, "part"), _unknown("part", sample.part, parts)))
        clustered = {v for cluster in part.clusters for v in cluster.vertices} if part else set()
        if part is not None and _fine_sample(sample, part, field, clustered, seen):
            # Every key is as the loop below wants it: record them as it would.
            for key in sample.positions:
                seen[(sample.pose, sample.part, int(key))] = (*at, "positions", key)
            continue
        for key in sample.positions:
            where = (*at, "positions", key)
            if not _INDEX_KEY.fullmatch(key):
                found.append(
                    (where, f'expected a vertex index (digits, as in "7"), got {describe(key)}')
                )
                continue
            vertex = _index(key)
            if part is not None:
                if field == "cluster_samples":
                    if vertex >= len(part.outline):
                        found.append(
                            (where, _out_of_range(vertex, len(part.outline), "outline vertices"))
                        )
                        continue
                    if vertex not in clustered:
                        found.append(
                            (
                                where,
                                f"vertex {vertex} is in no cluster of part {describe(part.name)}",
                            )
                        )
                        continue
                elif vertex >= part.n_vertices:
                    what = "outline and interior vertices" if part.interior else "outline vertices"
                    found.append((where, _out_of_range(vertex, part.n_vertices, what)))
                    continue
            triple = (sample.pose, sample.part, vertex)
            if triple in seen:
                found.append(
                    (
                        where,
                        f"vertex {vertex} of part {describe(sample.part)} in pose "
                        f"{describe(sample.pose)} is already given at {json_path(seen[triple])}",
                    )
                )
            else:
                seen[triple] = where
    return found


def rig_semantics(rig: Rig) -> list[Problem]:
    """Every problem in a rig that the models cannot see."""
    return (
        _bone_problems(rig)
        + _part_problems(rig)
        + _pose_problems(rig)
        + _sample_problems(rig, "cluster_samples")
        + _sample_problems(rig, "psd_shapes")
    )


def anim_semantics(anim: Animation) -> list[Problem]:
    """Every problem in an animation that the models cannot see (key times)."""
    found: list[Problem] = []
    for bone, track in anim.tracks.items():
        for channel in ("rotation", "translation", "scale"):
            keys = getattr(track, channel) or []
            for k in range(1, len(keys)):
                if not keys[k].t > keys[k - 1].t:
                    found.append(
                        (
                            ("tracks", bone, channel, k, "t"),
                            f"key times must increase strictly: {num(keys[k].t)} "
                            f"follows {num(keys[k - 1].t)}",
                        )
                    )
    return found


def check_anim_against_rig(anim: Animation, rig: Rig, *, file: str) -> list[AnimError]:
    """Tracks must name bones of the rig."""
    bones = {bone.name for bone in rig.bones}
    return [
        AnimError(_unknown("bone", name, bones), file=file, path=json_path(("tracks", name)))
        for name in anim.tracks
        if name not in bones
    ]
