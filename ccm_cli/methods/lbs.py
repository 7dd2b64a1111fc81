"""Linear blend skinning: ``v' = sum_j w_j W_j B_j^-1 v0`` (SPEC §3).

The whole chunk is one matrix product (BLAS GEMM): with
``G[(j, c), v] = w_vj v0_vc`` (homogeneous ``v0``, built once per rig) and the
chunk's skinning matrices laid out as ``R[(f, a), (j, c)] = skin[f, j, a, c]``,
``R @ G`` holds every coordinate of every frame, frames by rows: x and y
planes, which one strided copy interleaves into ``(F, n, 2)``. (That
orientation runs at ~250 M vertex-frames/s at 32 bones here, against ~200 for
``G^T @ R^T`` plus its transpose.) A sparse form (at most four influences per
vertex) does 8x fewer flops at 32 bones, but its gathers cost more than the
GEMM saves (docs/performance.md). Each output element is one dot product over
``(j, c)``, so a frame's bits depend only on the chunk's shape, which the
aligned chunks of `pipeline` fix by the rig.
"""

from __future__ import annotations

import numpy as np

from ccm_cli.methods import Chunk, Method, register

#: Bytes of the (rows x frames) blocks the GEMM result is transposed in: a
#: block that stays in L2 transposes at ~3x numpy's plain strided copy.
TRANSPOSE_BLOCK_BYTES = 1 << 19


class Skinning:
    """LBS for one rig's points: ``G`` built once, applied to chunks.

    Parameters
    ----------
    weights : (n, B) float
    rest : (n, 2) float
    """

    def __init__(self, weights: np.ndarray, rest: np.ndarray):
        n = len(rest)
        # Bones that weigh on no point add exact zeros: leave them out of the product.
        self.bones = np.nonzero(np.any(weights > 0, axis=0))[0]
        homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
        w = weights[:, self.bones]
        self.g = np.ascontiguousarray((w[:, :, None] * homo[:, None, :]).reshape(n, -1).T)
        self._buffer = None

    def __call__(self, skin: np.ndarray) -> np.ndarray:
        """LBS positions, (F, n, 2), for skinning matrices ``skin`` (F, B, 3, 3)."""
        f = skin.shape[0]
        n = self.g.shape[1]
        r = skin[:, self.bones, :2, :].transpose(0, 2, 1, 3).reshape(f * 2, -1)
        # The product goes to a buffer kept for the next chunk: a fresh 10 MB
        # array costs as much in page faults as the GEMM itself.
        if self._buffer is None or self._buffer.shape != (f * 2, n):
            self._buffer = np.empty((f * 2, n))
        planes = np.matmul(r, self.g, out=self._buffer).reshape(f, 2, n)
        out = np.empty((f, n, 2))
        out[..., 0] = planes[:, 0]
        out[..., 1] = planes[:, 1]
        return out


def blend_linear(weights: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """The 2x2 linear parts of the blends ``M = sum_j w_j W_j B_j^-1``, one
    GEMM for the chunk.

    Parameters
    ----------
    weights : (m, B) float
    skin : (F, B, 3, 3) float

    Returns
    -------
    (m, F, 2, 2) float, vertex-major
    """
    f, nb = skin.shape[:2]
    lin = np.ascontiguousarray(skin[:, :, :2, :2].transpose(1, 0, 2, 3)).reshape(nb, f * 4)
    return (weights @ lin).reshape(len(weights), f, 2, 2)


@register
class LBS(Method):
    name = "lbs"

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        return chunk.lbs
