"""Linear blend skinning: ``v' = sum_j w_j W_j B_j^-1 v0`` (docs/method.md §4).

Each chunk is a few matrix products (BLAS GEMM): with ``G[(j, c), v] =
w_vj v0_vc`` (homogeneous ``v0``, built once per rig) and the chunk's skinning
matrices laid out as ``R[(f, a), (j, c)] = skin[f, j, a, c]``, ``R @ G`` holds
every coordinate of every frame, frames by rows: x and y planes, which one
strided copy interleaves into ``(F, n, 2)`` (that orientation runs at ~250 M
vertex-frames/s at 32 bones here, against ~200 for ``G^T @ R^T`` and its
transpose, and beats a complex GEMM that would write (x, y) pairs directly).
The product is cut into blocks of consecutive vertices, each over the bones
that weigh on it (`partition`). A sparse form (at most four influences per
vertex, gathered) costs more in gathers than it saves (docs/performance.md).
Each output element is one dot product over ``(j, c)``, so a frame's bits
depend only on the chunk's shape, which the aligned chunks of `pipeline` fix
by the rig.
"""

from __future__ import annotations

import numpy as np

from ccm_cli.methods import Chunk, Method, register

#: Bytes of the (rows x frames) blocks the GEMM result is transposed in: a
#: block that stays in L2 transposes at ~3x numpy's plain strided copy.
TRANSPOSE_BLOCK_BYTES = 1 << 19

#: Block boundaries of the product fall on multiples of this many vertices
#: (and on the ends of runs of wanted vertices).
GRANULE = 64
#: Most vertices in one block: its (2F x block) product stays in L2.
BLOCK_VERTICES = 2048
#: What a block costs beyond its arithmetic, in vertex-bones (one vertex times
#: one bone of the product, 6 multiply-adds per frame): the Python, gather and
#: BLAS call overheads of a block (~10 us) are worth ~1,000 of them at the
#: 32-frame chunks of a 20,000-vertex rig (512 to 1,536 measure the same).
BLOCK_COST = 1024
#: What a vertex that no one wants costs when a block takes it in (to save a
#: block), in vertex-bones: its share of the interleaving copy.
VERTEX_COST = 8


def partition(weights: np.ndarray, wanted: np.ndarray | None = None) -> list:
    """Blocks of consecutive vertices for the product, each with the bones
    that weigh on it: the cut that minimizes ``sum over blocks of BLOCK_COST +
    vertices x (bones + VERTEX_COST)`` (dynamic programming over cuts at
    `GRANULE` multiples and at the ends of runs of wanted vertices; gaps
    shorter than `GRANULE` between them are computed too).

    On an outline, consecutive vertices share a few bones and the blocks come
    out long; where vertices weigh on bones from all over the rig (parts that
    cross branches of the tree), they come out shorter, so that no block
    multiplies by bones most of its vertices do not use.

    Parameters
    ----------
    weights : (n, B) float
    wanted : (n,) bool or None (all): vertices whose positions are needed;
        the others are computed only where that saves a block

    Returns
    -------
    list of ``(lo, hi, bones)``: vertex range and (b,) int bone indices
    """
    n = len(weights)
    wanted = np.ones(n, dtype=bool) if wanted is None else np.asarray(wanted, dtype=bool)
    idx = np.nonzero(wanted)[0]
    if not len(idx):
        return []
    # Gaps shorter than a granule are computed anyway: skipping one would not
    # pay for a block, and their ends would multiply the cuts to try.
    breaks = np.nonzero(np.diff(idx) > GRANULE)[0]
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks] + 1, idx[-1:] + 1])
    cuts = {int(c) for c in starts} | {int(c) for c in ends}
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        cuts.update(range(a - a % GRANULE + GRANULE, b, GRANULE))
    cuts = np.array(sorted(cuts))
    # Per interval between cuts: its bones (as an int bit set) and whether it is wanted.
    used = np.logical_or.reduceat(weights[: cuts[-1]] > 0, cuts[:-1], axis=0)
    packed = np.packbits(used, axis=1, bitorder="little")
    masks = [int.from_bytes(row.tobytes(), "little") for row in packed]
    inside = np.zeros(len(cuts) - 1, dtype=bool)
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        inside[np.searchsorted(cuts, a) : np.searchsorted(cuts, b)] = True
    inside = inside.tolist()
    pos = cuts.tolist()
    # best[j]: least cost of covering the wanted vertices below pos[j]; the
    # last step there is a block from pos[start[j]], or a skipped gap.
    best = [0.0] + [np.inf] * (len(pos) - 1)
    start = [0] * len(pos)
    block = [False] * len(pos)
    for j in range(1, len(pos)):
        if not inside[j - 1]:
            best[j], start[j] = best[j - 1], j - 1
        mask = 0
        for i in range(j - 1, -1, -1):
            size = pos[j] - pos[i]
            if size > BLOCK_VERTICES:
                break
            mask |= masks[i]
            cost = best[i] + BLOCK_COST + size * (mask.bit_count() + VERTEX_COST)
            if cost < best[j]:
                best[j], start[j], block[j] = cost, i, True
    blocks = []
    j = len(pos) - 1
    while j > 0:
        i = start[j]
        if block[j]:
            bones = np.nonzero(np.logical_or.reduce(used[i:j], axis=0))[0]
            blocks.append((pos[i], pos[j], bones))
        j = i
    return blocks[::-1]


class Skinning:
    """LBS for one rig's points: ``G`` built once, applied to chunks.

    The points are cut into blocks of consecutive points (`partition`), each
    multiplied only by the bones that weigh on it: for an outline, whose
    neighbouring vertices share their bones, this divides the work by about
    (bones / bones per block).

    Parameters
    ----------
    weights : (n, B) float
    rest : (n, 2) float
    wanted : (n,) bool or None: the points whose positions are needed (all by
        default); the others may be left unset in the result
    """

    def __init__(self, weights: np.ndarray, rest: np.ndarray, *, wanted=None):
        n = len(rest)
        homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
        self.n = n
        #: (n,) bool, the points whose positions are computed for sure
        self.wanted = np.ones(n, dtype=bool) if wanted is None else np.asarray(wanted, dtype=bool)
        self.blocks = []
        for lo, hi, bones in partition(weights, self.wanted):
            w = weights[lo:hi, bones]
            g = (w[:, :, None] * homo[lo:hi, None, :]).reshape(hi - lo, -1).T
            self.blocks.append((lo, hi, bones, np.ascontiguousarray(g)))
        self._buffer = np.empty(0)

    def __call__(self, skin: np.ndarray, *, patch=None) -> np.ndarray:
        """LBS positions, (F, n, 2), for skinning matrices ``skin`` (F, B, 3, 3).

        ``patch(i, planes)``, if given, may change block ``i``'s positions
        ``planes`` (F, 2, hi - lo) in place before they are written out (while
        they are in cache): corrective methods add their corrections there.
        """
        f = skin.shape[0]
        rows = np.ascontiguousarray(skin[:, :, :2, :].transpose(0, 2, 1, 3))  # (F, 2, B, 3)
        out = np.empty((f, self.n, 2))
        size = 2 * f * max((hi - lo for lo, hi, _, _ in self.blocks), default=0)
        if self._buffer.size < size:
            self._buffer = np.empty(size)
        for i, (lo, hi, bones, g) in enumerate(self.blocks):
            r = rows[:, :, bones].reshape(f * 2, -1)
            product = self._buffer[: 2 * f * (hi - lo)].reshape(2 * f, hi - lo)
            planes = np.matmul(r, g, out=product).reshape(f, 2, hi - lo)
            if patch is not None:
                patch(i, planes)
            out[:, lo:hi, 0] = planes[:, 0]
            out[:, lo:hi, 1] = planes[:, 1]
        return out


@register
class LBS(Method):
    name = "lbs"

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        return chunk.lbs
