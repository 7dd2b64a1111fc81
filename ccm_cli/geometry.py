"""Polygon geometry the methods need: mean value coordinates (Hormann and
Floater 2006)."""

from __future__ import annotations

import numpy as np


def mean_value_coordinates(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Mean value coordinates of points with respect to a closed polygon.

    The signed-angle form of Hormann and Floater, "Mean value coordinates for
    arbitrary planar polygons" (2006), eq. (11): valid for polygons that are not
    star-shaped and for points outside. On a vertex the coordinate is that
    vertex's indicator; on an edge, linear interpolation of the edge.

    Parameters
    ----------
    polygon : (m, 2) float, the outline in order
    points : (p, 2) float

    Returns
    -------
    (p, m) float, rows summing to 1
    """
    s = polygon[None, :, :] - points[:, None, :]  # (p, m, 2)
    s_next = np.roll(s, -1, axis=1)
    r = np.linalg.norm(s, axis=-1)
    r_next = np.roll(r, -1, axis=1)
    cross = s[..., 0] * s_next[..., 1] - s[..., 1] * s_next[..., 0]  # 2 A_i
    dot = np.einsum("pmd,pmd->pm", s, s_next)  # D_i
    scale = np.max(np.abs(polygon)) + 1.0
    eps = 1e-14 * scale * scale

    out = np.zeros((len(points), len(polygon)))
    on_vertex = r <= 1e-14 * scale
    on_edge = (np.abs(cross) <= eps) & (dot < 0)
    special = np.any(on_vertex, axis=1) | np.any(on_edge, axis=1)

    # tan(alpha_i / 2) = 2 A_i / (r_i r_{i+1} + D_i), stable where A_i -> 0, D_i > 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        tan_half = cross / (r * r_next + dot)
        w = (np.roll(tan_half, 1, axis=1) + tan_half) / r
        general = w / w.sum(axis=1, keepdims=True)
    out[~special] = general[~special]

    for p in np.nonzero(special)[0]:
        v = np.nonzero(on_vertex[p])[0]
        if len(v):
            out[p, v[0]] = 1.0
            continue
        i = np.nonzero(on_edge[p])[0][0]
        j = (i + 1) % len(polygon)
        total = r[p, i] + r_next[p, i]
        out[p, i] = r_next[p, i] / total
        out[p, j] = r[p, i] / total
    return out
