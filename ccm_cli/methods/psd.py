"""Pose space deformation (Lewis, Cordner and Fong 2000), corrections in rest
space (SPEC §3): ``v' = M(W) (v0 + sum_k c_k(W) delta_k(v))`` with
``delta_k(v) = M(X_k)^-1 s - v0`` for the vertices a shape at ``X_k`` names."""

from __future__ import annotations

import numpy as np

from ccm_cli import transforms
from ccm_cli.errors import InputError
from ccm_cli.methods import Chunk, Method, register
from ccm_cli.methods.lbs import blend_linear
from ccm_cli.posespace import sample_rbf


@register
class PSD(Method):
    name = "psd"
    settings_keys = ("rbf_width", "rbf_regularization")

    def __init__(self, rig, settings):
        super().__init__(rig, settings)
        shapes = rig.psd_shapes
        self.rbf, names = sample_rbf(rig, shapes, settings)
        # The corrected vertices, and per sample pose their rest-space deltas.
        self.vertices = np.unique(shapes.vertex)
        self.weights = np.ascontiguousarray(rig.weights[self.vertices])
        self.delta = np.zeros((len(names), len(self.vertices), 2))
        if self.rbf is None:
            return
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
        self.delta[row, col] = local - rig.rest[shapes.vertex]

    def check(self, chunk: Chunk) -> None:
        if self.rbf is not None:
            self.rbf.space.check_scales(chunk.poses, lambda i: f"frame {chunk.frames[i]}")

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        out = chunk.lbs.copy()
        if self.rbf is None or not len(self.vertices):
            return out
        c = self.rbf.weights(chunk.poses)[:, 1:]
        # Vertex-major (v, F, 2): the blends come out of one GEMM that way.
        correction = np.einsum("fk,kvd->vfd", c, self.delta)
        m = blend_linear(self.weights, chunk.skin)  # (v, F, 2, 2)
        x, y = correction[..., 0], correction[..., 1]
        moved = np.stack(
            [m[..., 0, 0] * x + m[..., 0, 1] * y, m[..., 1, 0] * x + m[..., 1, 1] * y], axis=-1
        )
        out[:, self.vertices] += moved.transpose(1, 0, 2)
        return out
