"""A validated rig turned into the arrays the engine works on.

`RigData.from_rig` takes the `formats.Rig` model (already checked for types,
names and weights) and builds the skeleton in parents-first order, the flat
vertex arrays (parts in rig order, outline then interior: the CSV order), dense
normalized weights, the named poses as offset arrays and the samples as index
and position arrays. Checks that need arithmetic (a zero-size rig, a singular
bind matrix) are made here, once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain

import numpy as np

from ccm_cli import tol, transforms
from ccm_cli.errors import RigError
from ccm_cli.layout import CLUSTER, FREE, INTERIOR, RIGID, PartLayout
from ccm_cli.posespace import ROTATION, SCALE, TRANSLATION
from ccm_cli.skeleton import Poses, Skeleton


@dataclass(frozen=True)
class Samples:
    """Sampled positions of vertices at named poses.

    Attributes
    ----------
    pose : list of str, length S, the pose each position belongs to
    vertex : (S,) int, flat vertex index
    position : (S, 2) float
    entry : (S,) int, the index of the position's entry in the rig's list
    source : str, that list: ``cluster_samples`` or ``psd_shapes`` (for messages)
    """

    pose: list
    vertex: np.ndarray
    position: np.ndarray
    entry: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    source: str = ""

    @property
    def poses(self) -> list:
        """The distinct poses used, in order of first use."""
        return list(dict.fromkeys(self.pose))

    def path(self, pose: str, vertices: np.ndarray) -> str:
        """The JSON path of the first entry giving a position at ``pose`` of
        one of ``vertices`` (flat indices), ``cluster_samples[3]``."""
        at = np.nonzero((np.array(self.pose) == pose) & np.isin(self.vertex, vertices))[0]
        return f"{self.source}[{int(self.entry[at[0]])}]" if len(at) else self.source


@dataclass(frozen=True)
class Cluster:
    """A control cluster.

    Attributes
    ----------
    part : int, its part's index
    index : int, its index among the part's clusters
    name : str
    vertices : (m,) int, flat indices of its vertices
    tension : float or None, its own spline tension (docs/method.md §7.3)
    """

    part: int
    index: int
    name: str
    vertices: np.ndarray
    tension: float | None = None

    @property
    def path(self) -> str:
        return f"parts[{self.part}].clusters[{self.index}]"


@dataclass
class RigData:
    """Arrays for one rig.

    Attributes
    ----------
    name : str
    skeleton : Skeleton, bones ordered parents first
    parts : list of PartLayout
    rest : (n, 2) float, bind positions of every vertex
    weights : (n, B) float, normalized to sum 1 per vertex
    kinds : (n,) int8, layout.RIGID / FREE / CLUSTER / INTERIOR
    size : float, diagonal of the bind bounding box
    bind : (B, 3, 3) float, bind world matrices ``B_j``
    bind_inv : (B, 3, 3) float
    poses : dict of str to Poses (one frame each), the named poses
    pose_channels : dict of str to list of (bone index, channel) the pose names
    cluster_samples, psd_shapes : Samples
    clusters : list of (P,) arrays, per part the flat indices of its cluster vertices
    cluster_list : list of `Cluster`, every cluster of every part, in rig order
    tension : (n,) float, the tension a cluster sets at its vertices, NaN elsewhere
    settings : dict, the rig's settings
    file : str, for messages
    """

    name: str
    skeleton: Skeleton
    parts: list
    rest: np.ndarray
    weights: np.ndarray
    kinds: np.ndarray
    size: float
    bind: np.ndarray
    bind_inv: np.ndarray
    poses: dict
    pose_channels: dict
    cluster_samples: Samples
    psd_shapes: Samples
    clusters: list
    settings: dict
    file: str = "rig.json"
    cluster_list: list = field(default_factory=list)
    tension: np.ndarray | None = None
    bone_index: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.rest)

    @classmethod
    def from_rig(cls, rig, *, file: str = "rig.json") -> RigData:
        skeleton, order = _skeleton(rig)
        bone_index = {name: i for i, name in enumerate(skeleton.names)}
        nb = skeleton.n

        # Filled part by part: the (n, B) weights are the largest array of a
        # rig, and concatenating per-part copies would write them twice.
        n = sum(len(part.outline) + len(part.interior) for part in rig.parts)
        rest, weights = np.empty((n, 2)), np.zeros((n, nb))
        kinds = np.full(n, INTERIOR, dtype=np.int8)
        parts, clusters, cluster_list = [], [], []
        tension = np.full(n, np.nan)
        start = 0
        for p, part in enumerate(rig.parts):
            n_out, n_int = len(part.outline), len(part.interior)
            stop = start + n_out + n_int
            tris = np.asarray(part.triangles, dtype=np.int64).reshape(-1, 3)
            parts.append(PartLayout(part.name, start, n_out, n_int, tris))
            rest[start : start + n_out] = _points(part.outline)
            rest[start + n_out : stop] = _points(part.interior)
            w = weights[start:stop]
            _fill_weights(w, list(part.weights) + list(part.interior_weights), bone_index)
            w /= w.sum(axis=1, keepdims=True)
            kind = kinds[start:stop]
            rigid = np.any(w[:n_out] >= 1.0 - tol.RIGID, axis=1)
            kind[:n_out] = np.where(rigid, RIGID, FREE)
            members = sorted({v for c in part.clusters for v in c.vertices})
            kind[members] = CLUSTER
            clusters.append(np.array(members, dtype=np.int64) + start)
            for c, cluster in enumerate(part.clusters):
                vertices = np.array(cluster.vertices, dtype=np.int64) + start
                cluster_list.append(Cluster(p, c, cluster.name, vertices, cluster.tension))
                if cluster.tension is not None:
                    # Clusters sharing a vertex set the same tension (formats.semantics).
                    tension[vertices] = cluster.tension
            start = stop

        lo, hi = rest.min(axis=0), rest.max(axis=0)
        size = float(np.hypot(*(hi - lo)))
        if not size > 0:
            raise RigError(
                "every bind vertex is at the same point; expected a rig of non-zero size",
                file=file,
                path="parts",
            )

        bind = skeleton.bind_world()
        degenerate = transforms.is_singular(bind)
        singular = degenerate & np.any(weights > 0, axis=0)
        if np.any(singular):
            j = int(np.nonzero(singular)[0][0])
            why = _zero_scale(skeleton, j)
            raise RigError(
                f"bone {skeleton.names[j]!r} has a singular bind matrix ({why}); "
                "expected an invertible bind pose for a bone that carries weight",
                file=file,
                path=f"bones[{order[j]}]",
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            bind_inv = transforms.inverse_affine(bind)
        # A bone without weight may have a singular bind (a helper scaled to 0):
        # its inverse is never used, but NaN times a zero weight is still NaN.
        bind_inv[degenerate] = 0.0

        poses, pose_channels = {}, {}
        for name, channels in rig.poses.items():
            pose = Poses.rest(1, nb)
            named = []
            for bone, ch in channels.items():
                b = bone_index[bone]
                if ch.rotation is not None:
                    pose.rotation[0, b] = ch.rotation
                    named.append((b, ROTATION))
                if ch.translation is not None:
                    pose.translation[0, b] = ch.translation
                    named.append((b, TRANSLATION))
                if ch.scale is not None:
                    pose.scale[0, b] = ch.scale
                    named.append((b, SCALE))
            poses[name] = pose
            pose_channels[name] = named

        part_start = {
            part.name: layout.start for part, layout in zip(rig.parts, parts, strict=True)
        }

        def samples(entries, source: str) -> Samples:
            pose, vertex, position = [], [np.zeros(0, dtype=np.int64)], []
            counts = []
            for entry in entries:
                count = len(entry.positions)
                counts.append(count)
                pose += [entry.pose] * count
                index = np.fromiter(map(int, entry.positions), dtype=np.int64, count=count)
                vertex.append(part_start[entry.part] + index)
                position += entry.positions.values()
            return Samples(
                pose,
                np.concatenate(vertex),
                _points(position),
                np.repeat(np.arange(len(counts), dtype=np.int64), counts),
                source,
            )

        return cls(
            name=rig.name,
            skeleton=skeleton,
            parts=parts,
            rest=rest,
            weights=weights,
            kinds=kinds,
            size=size,
            bind=bind,
            bind_inv=bind_inv,
            poses=poses,
            pose_channels=pose_channels,
            cluster_samples=samples(rig.cluster_samples, "cluster_samples"),
            psd_shapes=samples(rig.psd_shapes, "psd_shapes"),
            clusters=clusters,
            settings=rig.settings.model_dump(),
            file=file,
            bone_index=bone_index,
            cluster_list=cluster_list,
            tension=tension,
        )

    def vertex_name(self, flat: int) -> str:
        """``part 'arm' vertex 7`` for a flat vertex index."""
        for part in self.parts:
            if part.start <= flat < part.start + part.n:
                return f"part {part.name!r} vertex {int(flat) - part.start}"
        raise IndexError(flat)

    def named_poses(self, names) -> Poses:
        """The named poses stacked, one frame each."""
        return Poses.stack([self.poses[n] for n in names])


def _points(points: list) -> np.ndarray:
    """``[(x, y), ...]`` as an ``(n, 2)`` float array (faster than `np.asarray`
    on a list of tuples)."""
    flat = chain.from_iterable(points)
    return np.fromiter(flat, dtype=np.float64, count=2 * len(points)).reshape(-1, 2)


def _fill_weights(out: np.ndarray, maps: list, bone_index: dict) -> None:
    """Write weight maps (bone name -> weight, one per vertex) into the zeroed
    ``(n, B)`` array `out`, from flat arrays of every entry rather than vertex
    by vertex."""
    counts = np.fromiter(map(len, maps), dtype=np.int64, count=len(maps))
    total = int(counts.sum())
    rows = np.repeat(np.arange(len(maps)), counts)
    names = chain.from_iterable(maps)
    cols = np.fromiter(map(bone_index.__getitem__, names), dtype=np.int64, count=total)
    values = np.fromiter(chain.from_iterable(map(dict.values, maps)), np.float64, count=total)
    # Keys of a map are distinct, so each cell is written once; + 0.0 turns a
    # weight of -0.0 into the 0.0 that adding it to an empty cell gives.
    out[rows, cols] = values + 0.0


def _zero_scale(skeleton: Skeleton, j: int) -> str:
    """Why bone ``j``'s bind matrix is singular: its own scale or an ancestor's."""
    b = j
    while b >= 0:
        if not np.all(np.abs(skeleton.scale[b]) > 0):
            scale = "[" + ", ".join(f"{float(v):g}" for v in skeleton.scale[b]) + "]"
            if b == j:
                return f"its bind scale is {scale}"
            return f"its ancestor {skeleton.names[b]!r} has bind scale {scale}"
        b = int(skeleton.parent[b])
    return "a bind scale of 0, or too small?"


def _skeleton(rig) -> tuple[Skeleton, list]:
    """Bones in parents-first order (roots in listing order, then depth first)
    and, per ordered bone, its index in the rig's list."""
    index = {b.name: i for i, b in enumerate(rig.bones)}
    children = {i: [] for i in range(len(rig.bones))}
    roots = []
    for i, b in enumerate(rig.bones):
        (roots if b.parent is None else children[index[b.parent]]).append(i)
    order = []
    stack = list(reversed(roots))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    position = {i: k for k, i in enumerate(order)}
    bones = [rig.bones[i] for i in order]
    parent = np.array(
        [-1 if b.parent is None else position[index[b.parent]] for b in bones], dtype=np.int64
    )
    skeleton = Skeleton(
        names=[b.name for b in bones],
        parent=parent,
        xy=np.array([[b.x, b.y] for b in bones], dtype=np.float64),
        rotation=np.array([b.rotation for b in bones], dtype=np.float64),
        scale=np.array([b.scale for b in bones], dtype=np.float64).reshape(-1, 2),
        length=np.array([b.length for b in bones], dtype=np.float64),
    )
    return skeleton, order
