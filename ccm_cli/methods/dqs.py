"""Dual quaternion skinning in 2D: dual complex numbers (docs/method.md §8; Kavan,
Collins, Zara and O'Sullivan 2008; Matsuda, Kaji and Ochiai 2016).

A planar rigid motion ``x -> R(theta) x + t`` is the unit dual quaternion with
real part ``cos(theta/2) + sin(theta/2) k`` and dual part ``(1/2) t q_r``, whose
only components are along ``i`` and ``j``: four numbers
``(c, s, d_x, d_y) = (cos(theta/2), sin(theta/2), (c t_x + s t_y)/2, (c t_y - s t_x)/2)``.
The dual part is orthogonal to the real part by construction, so a weighted
blend is made unit by dividing by the norm of its real part alone. Each bone's
motion is ``W_j B_j^-1``; before blending, every influence is flipped to the
hemisphere of the vertex's largest-weight bone (the shortest rotation). The
pivot's own term keeps the blend's real part away from zero, so the division is
always defined.
"""

from __future__ import annotations

import numpy as np

from ccm_cli import tol
from ccm_cli.errors import InputError
from ccm_cli.methods import Chunk, Method, register
from ccm_cli.methods.lbs import TRANSPOSE_BLOCK_BYTES


def rotation_angles(linear: np.ndarray) -> np.ndarray:
    """Angle of the rotation nearest each 2x2 linear part, (...,) radians.

    For ``[[a, b], [c, d]]`` the nearest rotation (in the Frobenius norm) has
    angle ``atan2(c - b, a + d)``.
    """
    a, b = linear[..., 0, 0], linear[..., 0, 1]
    c, d = linear[..., 1, 0], linear[..., 1, 1]
    return np.arctan2(c - b, a + d)


def dual_complex(skin: np.ndarray) -> np.ndarray:
    """Unit dual complex numbers of rigid motions.

    Parameters
    ----------
    skin : (..., 3, 3) float, rigid affine matrices (checked by `rigid_error`)

    Returns
    -------
    (..., 4) float, ``(c, s, d_x, d_y)``
    """
    half = rotation_angles(skin[..., :2, :2]) / 2.0
    c, s = np.cos(half), np.sin(half)
    tx, ty = skin[..., 0, 2], skin[..., 1, 2]
    return np.stack([c, s, 0.5 * (c * tx + s * ty), 0.5 * (c * ty - s * tx)], axis=-1)


def rigid_error(skin: np.ndarray) -> np.ndarray:
    """Largest entry of ``|linear part - nearest rotation|``, (...,)."""
    linear = skin[..., :2, :2]
    theta = rotation_angles(linear)
    c, s = np.cos(theta), np.sin(theta)
    return np.max(
        np.abs(
            np.stack(
                [
                    linear[..., 0, 0] - c,
                    linear[..., 0, 1] + s,
                    linear[..., 1, 0] - s,
                    linear[..., 1, 1] - c,
                ],
                axis=-1,
            )
        ),
        axis=-1,
    )


#: Vertices per block of the blend: a block's product and its temporaries
#: (vertices x chunk frames) stay in L2.
BLOCK_VERTICES = 512


class Blend:
    """DQS for one rig's points as dense products, built once per rig.

    The hemisphere flip of bone j for a vertex is ``sign(r_j . r_pivot)``
    (real parts), which depends on the frame and on the vertex only through
    its pivot (largest-weight) bone. So the vertices are grouped by pivot, and
    a group's blend, with its flipped ``q_j``, is linear in the weights: for
    ``v0 = x + iy`` as a complex number, real part ``r = sum w_j r_j`` and dual
    part ``d = sum w_j d_j`` (``r_j = c_j + i s_j``, ``d_j = d_xj + i d_yj``),
    the normalized blend moves ``v0`` to

        v' = r (r v0 + 2 d) / |r|^2

    (rotation ``r^2/|r|^2``, translation ``2 r d/|r|^2``). ``u = r v0 + 2d``
    and ``r`` come out of two GEMMs per block of a group, ``G @ R_u`` and
    ``G @ R_r`` with ``G[v, (j, c)] = w_vj (x, y, 1)_c`` (as in LBS), ``R_u``
    holding, per frame, the flipped ``[[c, -s, 2 d_x], [s, c, 2 d_y]]`` and
    ``R_r`` ``(c, s)`` on the homogeneous row. Block shapes are fixed by the
    rig, so a frame's bits depend only on the chunk's size.

    Parameters
    ----------
    weights : (n, B) float
    rest : (n, 2) float
    """

    def __init__(self, weights: np.ndarray, rest: np.ndarray):
        n = len(rest)
        # The pivot: the first of the largest weights (a stable sort's first pick).
        pivot = np.argmax(weights, axis=1)
        homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
        order, pair_pivot, pair_bone, self.blocks = [], [], [], []
        for p in np.unique(pivot):
            members = np.nonzero(pivot == p)[0]
            bones = np.nonzero(np.any(weights[members] > 0, axis=0))[0]
            first_pair, first_row = len(pair_bone), sum(map(len, order))
            pair_pivot += [p] * len(bones)
            pair_bone += bones.tolist()
            for lo in range(0, len(members), BLOCK_VERTICES):
                rows = members[lo : lo + BLOCK_VERTICES]
                w = weights[rows][:, bones]
                g = np.ascontiguousarray(
                    (w[:, :, None] * homo[rows][:, None, :]).reshape(len(rows), -1)
                )
                row = first_row + lo
                self.blocks.append((row, row + len(rows), 3 * first_pair, 3 * len(pair_bone), g))
            order.append(members)
        #: rows of the vertex-major result, in vertex order
        self.order = np.concatenate(order)
        self.row = np.empty(n, dtype=np.int64)
        self.row[self.order] = np.arange(n)
        self.pair_pivot = np.array(pair_pivot, dtype=np.int64)
        self.pair_bone = np.array(pair_bone, dtype=np.int64)
        self._frames = None

    def _buffers(self, f: int) -> None:
        if self._frames == f:
            return
        n, pairs = len(self.row), len(self.pair_bone)
        self._frames = f
        self._r = np.zeros((pairs, 3, 2, f, 2))  # the zeros (rows x, y for r) stay zero
        self._u = np.empty((BLOCK_VERTICES, 2 * f))
        self._real = np.empty((BLOCK_VERTICES, 2 * f))
        self._by_row = np.empty((n, f), dtype=np.complex128)
        # The transpose back to vertex order, by blocks that stay in L2: a
        # slice where a block's rows are consecutive, else a gather.
        step = max(64, TRANSPOSE_BLOCK_BYTES // (16 * max(f, 1)))
        self._transpose = []
        for lo in range(0, n, step):
            rows = self.row[lo : lo + step]
            if np.all(np.diff(rows) == 1):
                rows = slice(int(rows[0]), int(rows[-1]) + 1)
            self._transpose.append((lo, lo + step, rows))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Positions (F, n, 2) for bone dual complex numbers ``q`` (F, B, 4)."""
        f = q.shape[0]
        self._buffers(f)
        qb = q[:, self.pair_bone]  # (F, P, 4)
        qp = q[:, self.pair_pivot]
        same = qb[..., 0] * qp[..., 0] + qb[..., 1] * qp[..., 1] >= 0.0
        qs = (qb * np.where(same, 1.0, -1.0)[..., None]).transpose(1, 2, 0)  # (P, 4, F)
        c, s = qs[:, 0], qs[:, 1]
        r = self._r
        r[:, 0, 0, :, 0] = c
        r[:, 0, 0, :, 1] = s
        np.negative(s, out=r[:, 1, 0, :, 0])
        r[:, 1, 0, :, 1] = c
        np.multiply(qs[:, 2], 2.0, out=r[:, 2, 0, :, 0])
        np.multiply(qs[:, 3], 2.0, out=r[:, 2, 0, :, 1])
        r[:, 2, 1, :, 0] = c
        r[:, 2, 1, :, 1] = s
        flat = r.reshape(-1, 4 * f)
        # u and r by separate products: contiguous, their elementwise passes
        # run ~1.5x faster than on the halves of one.
        flat_u, flat_r = flat[:, : 2 * f], flat[:, 2 * f :]
        by_row = self._by_row
        for row_lo, row_hi, lo, hi, g in self.blocks:
            m = row_hi - row_lo
            u = np.matmul(g, flat_u[lo:hi], out=self._u[:m]).view(np.complex128)  # (m, F)
            real = np.matmul(g, flat_r[lo:hi], out=self._real[:m]).view(np.complex128)
            norm2 = real.real * real.real
            norm2 += real.imag * real.imag
            np.divide(1.0, norm2, out=norm2)
            dest = by_row[row_lo:row_hi]
            np.multiply(u, real, out=dest)
            # Scaled by parts: a broadcast over a last axis of two, (m, F, 2) by
            # (m, F, 1), runs at a third of the speed.
            np.multiply(dest.real, norm2, out=dest.real)
            np.multiply(dest.imag, norm2, out=dest.imag)
        out = np.empty((f, len(self.row)), dtype=np.complex128)
        for lo, hi, rows in self._transpose:
            out[:, lo:hi] = by_row[rows].T
        return out.view(np.float64).reshape(f, -1, 2)


@register
class DQS(Method):
    name = "dqs"

    def __init__(self, rig, settings):
        super().__init__(rig, settings)
        self.blend = Blend(rig.weights, rig.rest)
        self.used = np.any(rig.weights > 0, axis=0)  # (B,) bones that carry weight

    def check(self, chunk: Chunk) -> None:
        bad = (rigid_error(chunk.skin) > tol.RIGID_MOTION) & self.used  # (F, B)
        if not bad.any():
            return
        f, b = (int(a[0]) for a in np.nonzero(bad))
        linear = chunk.skin[f, b, :2, :2]
        entries = ", ".join(f"{v:.12g}" for v in linear.ravel().tolist())
        raise InputError(
            f"frame {int(chunk.frames[f])}: bone {self.rig.skeleton.names[b]!r} has scale or "
            f"shear in its motion W B^-1 (linear part [{entries}], "
            f"{float(rigid_error(chunk.skin[f, b])):.3g} from a rotation); dqs blends rigid "
            "motions only (rotation and translation)"
        )

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        return self.blend(dual_complex(chunk.skin))
