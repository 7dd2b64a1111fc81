"""Dual quaternion skinning in 2D: dual complex numbers (SPEC §3; Kavan,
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


def apply_dual_complex(q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply unit dual complex numbers ``(..., 4)`` to points ``(..., 2)``."""
    c, s, dx, dy = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    cos, sin = c * c - s * s, 2.0 * c * s
    tx, ty = 2.0 * (c * dx - s * dy), 2.0 * (c * dy + s * dx)
    x, y = points[..., 0], points[..., 1]
    return np.stack([cos * x - sin * y + tx, sin * x + cos * y + ty], axis=-1)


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


def blend(weights: np.ndarray, bones: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Per-vertex blend of bone dual complex numbers, normalized.

    Parameters
    ----------
    weights : (n, K) float, each vertex's influences, largest first (0 pads)
    bones : (n, K) int, their bones; column 0 is the vertex's pivot
    q : (F, B, 4) float, per frame and bone

    Returns
    -------
    (F, n, 4) float, unit dual complex numbers
    """
    pivot = q[:, bones[:, 0]]  # (F, n, 4)
    out = np.zeros(pivot.shape)
    # A loop over the few influences per vertex, not over vertices or frames.
    for k in range(bones.shape[1]):
        qk = q[:, bones[:, k]]
        same = qk[..., 0] * pivot[..., 0] + qk[..., 1] * pivot[..., 1] >= 0.0
        w = np.where(same, weights[:, k], -weights[:, k])
        out += w[..., None] * qk
    norm = np.hypot(out[..., 0], out[..., 1])
    return out / norm[..., None]


@register
class DQS(Method):
    name = "dqs"

    def __init__(self, rig, settings):
        super().__init__(rig, settings)
        w = rig.weights
        k = max(1, int(np.max(np.count_nonzero(w > 0, axis=1))))
        # Influences by decreasing weight; ties keep bone order (stable sort).
        order = np.argsort(-w, axis=1, kind="stable")[:, :k]
        self.bones = order
        self.weights = np.take_along_axis(w, order, axis=1)
        self.used = np.any(w > 0, axis=0)  # (B,) bones that carry weight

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
        q = dual_complex(chunk.skin)  # (F, B, 4)
        return apply_dual_complex(blend(self.weights, self.bones, q), self.rig.rest[None])
