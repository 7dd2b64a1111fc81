"""Linear blend skinning: ``v' = sum_j w_j W_j B_j^-1 v0`` (SPEC §3).

Each chunk is a few matrix products (BLAS GEMM): with ``G[(j, c), v] =
w_vj v0_vc`` (homogeneous ``v0``, built once per rig) and the chunk's skinning
matrices laid out as ``R[(f, a), (j, c)] = skin[f, j, a, c]``, ``R @ G`` holds
every coordinate of every frame, frames by rows: x and y planes, which one
strided copy interleaves into ``(F, n, 2)`` (that orientation runs at ~250 M
vertex-frames/s at 32 bones here, against ~200 for ``G^T @ R^T`` and its
transpose). The product is cut into blocks of consecutive vertices, each over
the bones that weigh on it, which on an outline are a few neighbouring ones.
A sparse form (at most four influences per vertex, gathered) costs more in
gathers than it saves (docs/performance.md). Each output element is one dot
product over ``(j, c)``, so a frame's bits depend only on the chunk's shape,
which the aligned chunks of `pipeline` fix by the rig.
"""

from __future__ import annotations

import numpy as np

from ccm_cli.methods import Chunk, Method, register

#: Bytes of the (rows x frames) blocks the GEMM result is transposed in: a
#: block that stays in L2 transposes at ~3x numpy's plain strided copy.
TRANSPOSE_BLOCK_BYTES = 1 << 19


#: Vertices per block of the product: consecutive vertices of an outline are
#: bound to a few neighbouring bones, so a block multiplies by those only.
BLOCK_VERTICES = 2048


class Skinning:
    """LBS for one rig's points: ``G`` built once, applied to chunks.

    The points are cut into blocks of `BLOCK_VERTICES` consecutive points, and
    each block's product runs over the bones that weigh on that block alone:
    for an outline, whose neighbouring vertices share their bones, this
    divides the work by (bones / bones per block) at no cost where every bone
    weighs everywhere.

    Parameters
    ----------
    weights : (n, B) float
    rest : (n, 2) float
    """

    def __init__(self, weights: np.ndarray, rest: np.ndarray):
        n = len(rest)
        homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
        self.n = n
        self.blocks = []
        for lo in range(0, n, BLOCK_VERTICES):
            hi = min(lo + BLOCK_VERTICES, n)
            w = weights[lo:hi]
            # Bones that weigh on no point of the block add exact zeros: leave them out.
            bones = np.nonzero(np.any(w > 0, axis=0))[0]
            g = (w[:, bones, None] * homo[lo:hi, None, :]).reshape(hi - lo, -1).T
            self.blocks.append((lo, hi, bones, np.ascontiguousarray(g)))

    def __call__(self, skin: np.ndarray) -> np.ndarray:
        """LBS positions, (F, n, 2), for skinning matrices ``skin`` (F, B, 3, 3)."""
        f = skin.shape[0]
        rows = skin[:, :, :2, :].transpose(0, 2, 1, 3)  # (F, 2, B, 3)
        out = np.empty((f, self.n, 2))
        for lo, hi, bones, g in self.blocks:
            r = rows[:, :, bones].reshape(f * 2, -1)
            planes = (r @ g).reshape(f, 2, hi - lo)
            out[:, lo:hi, 0] = planes[:, 0]
            out[:, lo:hi, 1] = planes[:, 1]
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
