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
    """

    pose: list
    vertex: np.ndarray
    position: np.ndarray

    @property
    def poses(self) -> list:
        """The distinct poses used, in order of first use."""
        return list(dict.fromkeys(self.pose))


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
    bone_index: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.rest)

    @classmethod
    def from_rig(cls, rig, *, file: str = "rig.json") -> RigData:
        skeleton, order = _skeleton(rig)
        bone_index = {name: i for i, name in enumerate(skeleton.names)}
        nb = skeleton.n

        parts, rest, weights, kinds, clusters = [], [], [], [], []
        start = 0
        for part in rig.parts:
            n_out, n_int = len(part.outline), len(part.interior)
            tris = np.asarray(part.triangles, dtype=np.int64).reshape(-1, 3)
            parts.append(PartLayout(part.name, start, n_out, n_int, tris))
            rest.append(np.asarray(part.outline, dtype=np.float64).reshape(-1, 2))
            if n_int:
                rest.append(np.asarray(part.interior, dtype=np.float64).reshape(-1, 2))
            w = np.zeros((n_out + n_int, nb))
            for i, wmap in enumerate(list(part.weights) + list(part.interior_weights)):
                for bone, value in wmap.items():
                    w[i, bone_index[bone]] += value
            w /= w.sum(axis=1, keepdims=True)
            weights.append(w)
            kind = np.full(n_out + n_int, INTERIOR, dtype=np.int8)
            rigid = np.any(w[:n_out] >= 1.0 - tol.RIGID, axis=1)
            kind[:n_out] = np.where(rigid, RIGID, FREE)
            members = sorted({v for c in part.clusters for v in c.vertices})
            kind[members] = CLUSTER
            kinds.append(kind)
            clusters.append(np.array(members, dtype=np.int64) + start)
            start += n_out + n_int
        rest = np.concatenate(rest)
        weights = np.concatenate(weights)
        kinds = np.concatenate(kinds)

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

        def samples(entries) -> Samples:
            pose, vertex, position = [], [], []
            for entry in entries:
                for key, pos in entry.positions.items():
                    pose.append(entry.pose)
                    vertex.append(part_start[entry.part] + int(key))
                    position.append(pos)
            return Samples(
                pose,
                np.array(vertex, dtype=np.int64),
                np.array(position, dtype=np.float64).reshape(-1, 2),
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
            cluster_samples=samples(rig.cluster_samples),
            psd_shapes=samples(rig.psd_shapes),
            clusters=clusters,
            settings=rig.settings.model_dump(),
            file=file,
            bone_index=bone_index,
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
