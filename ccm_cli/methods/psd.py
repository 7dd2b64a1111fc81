"""Pose space deformation (Lewis, Cordner and Fong 2000), corrections in rest
space (docs/method.md "PSD"): ``v' = M(W) (v0 + sum_k c_k(W) delta_k(v))`` with
``delta_k(v) = M(X_k)^-1 s - v0`` for the vertices a shape at ``X_k`` names.
The weights ``c`` are one interpolation for the rig (``pose_space=global``) or
one per part, over the joints that drive the vertices its shapes name
(`posespace.interpolations`).

``M(W) v0`` is LBS; the rest is added to each block of the LBS product while
it is in cache (`lbs.Skinning`'s ``patch``), so PSD writes its result once.
The corrected vertices of a block are taken in spans of consecutive columns
(a vertex no shape names, inside a span, gets an exact zero): slices, not
index arrays, since adding into a slice of the planes runs ~5x faster than
numpy's fancy indexing. A span's correction
``sum_j w_j L_j(W) sum_k c_k(W) delta_k(v)`` (``L_j`` the linear part of
``W_j B_j^-1``) is bilinear in the chunk's ``L`` and ``c``, so it is one GEMM
over the span's (bone, component, pose) triples,
``R[(f, a), (j, b, k)] = L_j(f)[a, b] c_k(f)`` with
``G[(j, b, k), v] = w_vj delta_k(v)_b``: 4 b k multiply-adds per vertex-frame,
for the b bones and k poses of the span. Where ``b k`` is large (many shapes
over one region), two GEMMs (``sum_k c_k delta_k`` over the poses,
``sum_j w_j L_j`` over the bones) and a few elementwise passes are cheaper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccm_cli import posespace, transforms
from ccm_cli.errors import InputError
from ccm_cli.methods import Chunk, Method, register
from ccm_cli.methods.lbs import Skinning

#: Corrected vertices of one block farther apart than this many columns go
#: to separate spans (the columns between two spans are not computed).
SPAN_GAP = 32
#: Up to this many (bone, pose) pairs a span's correction is one GEMM (4 per
#: pair multiply-adds per vertex-frame); beyond, the elementwise form (about
#: as costly as ~70 pairs) is used.
FOLDED_PAIRS = 64


@dataclass
class _Span:
    """Consecutive columns of one LBS block that hold corrected vertices.

    Attributes
    ----------
    columns : slice, into the block's planes
    scope : int, the interpolation (`posespace.Scope`) that weighs its vertices
    poses : (k,) int, the sample poses naming any of them, as columns of that
        scope's weights (after the rest pose's)
    bones : (b,) int, the bones that weigh on a corrected vertex of the span
    folded : (b 2 k, s) float, ``G[(j, b, k), v] = w_vj delta_k(v)_b`` or None
    delta : (k, 2 s) float, ``delta[k, (b, v)]`` (0 where not named), unless folded
    weights : (b, s) float, 0 for the columns no shape names, unless folded
    """

    columns: slice
    scope: int
    poses: np.ndarray
    bones: np.ndarray
    folded: np.ndarray | None = None
    delta: np.ndarray | None = None
    weights: np.ndarray | None = None

    @classmethod
    def build(cls, columns, scope, poses, bones, delta, weights) -> _Span:
        """From the span's deltas (k, 2, s) and weights (b, s)."""
        if len(poses) * len(bones) <= FOLDED_PAIRS:
            g = weights[:, None, None, :] * delta.transpose(1, 0, 2)[None]  # (j, b, k, s)
            return cls(columns, scope, poses, bones, folded=g.reshape(-1, g.shape[-1]))
        return cls(
            columns,
            scope,
            poses,
            bones,
            delta=delta.reshape(len(poses), -1),
            weights=weights.copy(),
        )

    def add(self, planes, linear, c) -> None:
        """Add the correction to ``planes`` (F, 2, block) for ``linear``
        (F, 2, 2, B), ``L_j(f)[a, b]`` by ``[f, a, b, j]``, and ``c`` (F, K)."""
        f = len(c)
        lin = linear[..., self.bones]  # (F, a, b, j)
        cols = self.columns
        if self.folded is not None:
            r = lin.transpose(0, 1, 3, 2)[..., None] * c[:, None, None, None, self.poses]
            s = self.folded.shape[1]
            planes[:, :, cols] += (r.reshape(2 * f, -1) @ self.folded).reshape(f, 2, s)
            return
        s = self.weights.shape[1]
        # Rest-space corrections (F, 2, s) and blends (F, 4, s), frames by rows.
        correction = (c[:, self.poses] @ self.delta).reshape(f, 2, s)
        m = (lin.reshape(4 * f, -1) @ self.weights).reshape(f, 4, s)
        x, y = correction[:, 0], correction[:, 1]
        for a in (0, 1):
            moved = m[:, 2 * a] * x
            moved += m[:, 2 * a + 1] * y
            planes[:, a, cols] += moved


@register
class PSD(Method):
    name = "psd"
    settings_keys = ("pose_space", "interpolation", "rbf_width", "rbf_regularization")

    def __init__(self, rig, settings):
        super().__init__(rig, settings)
        shapes = rig.psd_shapes
        groups = _shape_groups(rig)
        self.pose_weights = posespace.interpolations(rig, shapes, groups, settings)
        names = self.pose_weights.names
        self.skinning = Skinning(rig.weights, rig.rest)
        # The corrected vertices, and per sample pose their rest-space deltas.
        self.vertices = np.unique(shapes.vertex)
        delta = np.zeros((len(names), len(self.vertices), 2))
        self.blocks = []
        if not names:
            return
        # Each corrected vertex's scope (its part's group), and each scope's
        # column of every sample pose (-1 where it does not weigh that pose).
        group_of = np.full(rig.n, -1)
        for g, group in enumerate(groups):
            group_of[group.vertices] = g
        scope_of = self.pose_weights.group_scope[group_of[self.vertices]]
        column = np.full((len(self.pose_weights.scopes), len(names)), -1)
        for k, scope in enumerate(self.pose_weights.scopes):
            column[k, scope.poses] = np.arange(len(scope.poses))
        col = np.searchsorted(self.vertices, shapes.vertex)
        row = np.array([names.index(p) for p in shapes.pose], dtype=np.int64)
        world = rig.skeleton.world(rig.named_poses(names))
        skin = transforms.matmul(world, rig.bind_inv)
        w = rig.weights[shapes.vertex]
        blend = np.einsum("sb,sbij->sij", w, skin[row])
        # Singular relative to what was blended: 1/2 I + 1/2 R(180°) is ~1e-17
        # and would pass a test against M's own entries.
        scale = np.einsum("sb,sb->s", w, np.abs(skin[row][..., :2, :2]).max(axis=(-2, -1)))
        singular = transforms.is_singular(blend, scale=scale)
        if np.any(singular):
            i = int(np.nonzero(singular)[0][0])
            raise InputError(
                f"{rig.vertex_name(shapes.vertex[i])} has a singular blend matrix M at pose "
                f"{shapes.pose[i]!r}; expected an invertible M where a PSD shape names it",
                file=rig.file,
                path="psd_shapes",
            )
        local = transforms.apply(transforms.inverse_affine(blend), shapes.position)
        delta[row, col] = local - rig.rest[shapes.vertex]
        named = np.zeros(delta.shape[:2], dtype=bool)
        named[row, col] = True
        for lo, hi, _, _ in self.skinning.blocks:
            a, b = np.searchsorted(self.vertices, [lo, hi])
            # A span is one scope's (its vertices share their weights c).
            gaps = np.diff(self.vertices[a:b]) > SPAN_GAP
            cuts = np.nonzero(gaps | (np.diff(scope_of[a:b]) != 0))[0] + 1
            spans = []
            for group in np.split(np.arange(a, b), cuts) if b > a else []:
                members = self.vertices[group]
                first, size = members[0], members[-1] - members[0] + 1
                at = members - first  # the group's columns within the span
                scope = int(scope_of[group[0]])
                poses = np.nonzero(named[:, group].any(axis=1))[0]
                span_delta = np.zeros((len(poses), 2, size))
                span_delta[:, :, at] = delta[poses][:, group].transpose(0, 2, 1)
                w = rig.weights[members]
                bones = np.nonzero((w > 0).any(axis=0))[0]
                span_weights = np.zeros((len(bones), size))
                span_weights[:, at] = w[:, bones].T
                columns = slice(int(first - lo), int(first - lo + size))
                spans.append(
                    _Span.build(
                        columns, scope, column[scope, poses], bones, span_delta, span_weights
                    )
                )
            self.blocks.append(spans)

    def check(self, chunk: Chunk) -> None:
        self.pose_weights.check_scales(chunk.poses, lambda i: f"frame {chunk.frames[i]}")

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        if not self.pose_weights.names or not len(self.vertices):
            return self.skinning(chunk.skin)
        weights = self.pose_weights.weights(chunk.poses)  # per scope, (F, K_s)
        linear = np.ascontiguousarray(chunk.skin[:, :, :2, :2].transpose(0, 2, 3, 1))

        def patch(i, planes):
            for span in self.blocks[i]:
                span.add(planes, linear, weights[span.scope])

        return self.skinning(chunk.skin, patch=patch)


def _shape_groups(rig) -> list:
    """Per part with PSD shapes, the `posespace.Group` of the vertices they name."""
    shapes = rig.psd_shapes
    groups = []
    for part in rig.parts:
        inside = (shapes.vertex >= part.start) & (shapes.vertex < part.start + part.n)
        if not inside.any():
            continue
        first = int(shapes.entry[np.nonzero(inside)[0][0]])
        label = f"the PSD shapes of part {part.name!r}"
        groups.append(
            posespace.Group(label, f"psd_shapes[{first}]", np.unique(shapes.vertex[inside]))
        )
    return groups
