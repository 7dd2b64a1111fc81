"""2D affine transforms as 3x3 homogeneous matrices acting on column vectors
(docs/method.md §1): ``L = T(x, y) · R(rotation) · S(sx, sy)``, rotation in degrees,
counter-clockwise, y up. Every function is batched over leading axes."""

from __future__ import annotations

import numpy as np

from ccm_cli import tol


def trs(x, y, rotation_deg, sx, sy) -> np.ndarray:
    """Matrices ``T(x, y) · R(rotation) · S(sx, sy)``.

    Parameters
    ----------
    x, y, rotation_deg, sx, sy : (...) float, broadcast together

    Returns
    -------
    (..., 3, 3) float
    """
    x, y, rotation_deg, sx, sy = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (x, y, rotation_deg, sx, sy))
    )
    theta = np.radians(rotation_deg)
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros(x.shape + (3, 3))
    out[..., 0, 0] = c * sx
    out[..., 0, 1] = -s * sy
    out[..., 1, 0] = s * sx
    out[..., 1, 1] = c * sy
    out[..., 0, 2] = x
    out[..., 1, 2] = y
    out[..., 2, 2] = 1.0
    return out


def rotation(theta) -> np.ndarray:
    """2x2 rotation matrices for angles ``theta`` (radians), shape (..., 2, 2)."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def det2(m: np.ndarray) -> np.ndarray:
    """Determinant of the 2x2 linear part of (..., >=2, >=2) matrices."""
    return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]


def is_singular(m: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """Whether the 2x2 linear part of each matrix is numerically singular.

    Scale-aware: ``|det| <= tol.SINGULAR * scale^2``, ``scale`` by default the
    largest entry (a zero matrix is singular). A blend passes the scale of
    the matrices it blends, so cancellation counts as singular.
    """
    lin = m[..., :2, :2]
    big = np.max(np.abs(lin), axis=(-2, -1)) if scale is None else np.asarray(scale)
    return ~(np.abs(det2(lin)) > tol.SINGULAR * big * big)


def inverse_affine(m: np.ndarray) -> np.ndarray:
    """Inverse of affine (..., 3, 3) matrices (last row 0 0 1), via the 2x2 part.

    The caller checks `is_singular` first where singular input is possible.
    """
    lin = m[..., :2, :2]
    d = det2(lin)
    inv = np.empty_like(m)
    inv[..., 0, 0] = lin[..., 1, 1] / d
    inv[..., 0, 1] = -lin[..., 0, 1] / d
    inv[..., 1, 0] = -lin[..., 1, 0] / d
    inv[..., 1, 1] = lin[..., 0, 0] / d
    t = m[..., :2, 2]
    inv[..., 0, 2] = -(inv[..., 0, 0] * t[..., 0] + inv[..., 0, 1] * t[..., 1])
    inv[..., 1, 2] = -(inv[..., 1, 0] * t[..., 0] + inv[..., 1, 1] * t[..., 1])
    inv[..., 2, :2] = 0.0
    inv[..., 2, 2] = 1.0
    return inv


def apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply affine matrices to points: ``(..., 3, 3)`` with ``(..., 2)`` -> ``(..., 2)``."""
    return np.einsum("...ij,...j->...i", m[..., :2, :2], points) + m[..., :2, 2]


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3x3 product without BLAS, so each product is the same bits
    whatever the batch it sits in (frames computed in different chunks match)."""
    return np.einsum("...ij,...jk->...ik", a, b)


def matmul_last(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`matmul` for matrices laid out with the batch last: ``(3, 3, ...)``
    times ``(3, 3, ...)`` (broadcast), the same sums in the same order, so
    the same bits as `matmul` of the transposed arrays (a test). Each term is
    one elementwise pass over contiguous frames: for a chain of bones, where
    the world matrices are one product per bone, this takes 52-65 ns per
    product against 445-550 for `matmul`'s einsum over strided (F, 3, 3)
    slices (1,024 frames, CPU time)."""
    out = a[:, 0, None] * b[None, 0]
    out += a[:, 1, None] * b[None, 1]
    out += a[:, 2, None] * b[None, 2]
    return out
