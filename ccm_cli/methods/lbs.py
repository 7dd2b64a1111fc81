"""Linear blend skinning: ``v' = sum_j w_j W_j B_j^-1 v0`` (SPEC §3)."""

from __future__ import annotations

import numpy as np

from ccm_cli.methods import Chunk, Method, register


def skin_points(weights: np.ndarray, rest: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """LBS positions of points.

    One matrix product for the whole chunk: with ``G[v, (j, c)] = w_vj v0_vc``
    (homogeneous ``v0``), ``v'[f, v, a] = sum_(j,c) G[v, (j, c)] skin[f, j, a, c]``.

    Parameters
    ----------
    weights : (n, B) float
    rest : (n, 2) float
    skin : (F, B, 3, 3) float, ``W_j B_j^-1`` per frame

    Returns
    -------
    (F, n, 2) float
    """
    n, nb = weights.shape
    f = skin.shape[0]
    homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
    g = (weights[:, :, None] * homo[:, None, :]).reshape(n, nb * 3)
    r = skin[:, :, :2, :].transpose(1, 3, 0, 2).reshape(nb * 3, f * 2)
    return np.ascontiguousarray((g @ r).reshape(n, f, 2).transpose(1, 0, 2))


def blend_matrices(weights: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """Per-vertex blended matrices ``M = sum_j w_j W_j B_j^-1``.

    Parameters
    ----------
    weights : (m, B) float
    skin : (F, B, 3, 3) float

    Returns
    -------
    (F, m, 3, 3) float
    """
    return np.einsum("mb,fbij->fmij", weights, skin)


@register
class LBS(Method):
    name = "lbs"

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        return chunk.lbs
