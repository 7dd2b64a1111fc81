"""Closed cardinal splines through a part's fixed vertices: the math CCM's free
vertices run on (docs/method.md "CCM free vertices: cardinal spline" and "Degenerate
cases"; the paper's section on cardinal splines).

Knots ``t_{i+1} = t_i + |P_{i+1} - P_i|^alpha`` (alpha 1 chord length, the
paper's choice; 0.5 centripetal; 0 uniform), each zero spacing replaced by the
mean non-zero spacing of its outline (1 if there is none). Tangents are the
paper's finite differences ``m_i = (1 - q)(P_{i+1} - P_{i-1}) / (t_{i+1} -
t_{i-1})``, not the Barry-Goldman form three.js uses; with uniform knots and
q = 0 the spline is Catmull-Rom. A segment from ``P_a`` to ``P_b = P_{a+1}`` is
the cubic Hermite curve ``S(u) = h00 P_a + h10 h m_a + h01 P_b + h11 h m_b``
with ``h = t_b - t_a``, ``u`` in [0, 1].

Neighbours wrap around the closed outline. The functions are batched over
frames and segments: a segment is evaluated from its *window*, the points
``P_{a-1}, P_a, P_{a+1}, P_{a+2}``, as x and y planes ``(2, F, S, 4)``, and its
*ends* ``P_a, P_b, h m_a, h m_b`` ``(2, F, S, 4)``, which the Hermite basis
(`basis_matrix`, for fixed parameters) or the power-basis cubics
(`power_coefficients` and `evaluate`, for parameters that vary by frame) turn
into points. ``methods/ccm.py`` decides which vertices the spline runs through
and where the free ones sit on it.
"""

from __future__ import annotations

import numpy as np

#: ``parameterization`` setting -> alpha.
ALPHA = {"chord": 1.0, "centripetal": 0.5, "uniform": 0.0}


def window_indices(segments: np.ndarray, count: int) -> np.ndarray:
    """The windows of segments of a closed spline through ``count`` points.

    Parameters
    ----------
    segments : (S,) int, segment a runs from point a to point a+1 (mod count)
    count : int

    Returns
    -------
    (S, 4) int, the points a-1, a, a+1, a+2 (mod count) of each segment
    """
    return (segments[:, None] + np.arange(-1, 3)) % count


def _spacing(dx: np.ndarray, dy: np.ndarray, alpha: float) -> np.ndarray:
    """``|(dx, dy)|^alpha``, 0 where the chord is 0."""
    chord = np.sqrt(dx * dx + dy * dy)
    spacing = chord if alpha == 1.0 else chord**alpha
    return np.where(chord > 0, spacing, 0.0)


def window_spacings(windows: np.ndarray, *, alpha: float) -> np.ndarray:
    """Knot spacings within each window, zero spacings left as they are
    (`knot_spacings` replaces them; it needs the whole outline).

    Parameters
    ----------
    windows : (2, F, S, 4) float, x and y planes of ``P_{a-1} .. P_{a+2}``
    alpha : float

    Returns
    -------
    (F, S, 3) float, ``t_a - t_{a-1}``, ``t_{a+1} - t_a``, ``t_{a+2} - t_{a+1}``
    """
    step = windows[..., 1:] - windows[..., :-1]  # (2, F, S, 3)
    return _spacing(step[0], step[1], alpha)


def knot_spacings(points: np.ndarray, *, alpha: float) -> np.ndarray:
    """Spacings ``t_{i+1} - t_i`` of a closed spline's knots, the last one
    closing the loop; each zero spacing replaced by the mean of the non-zero
    ones of its frame (1 when there is none).

    Parameters
    ----------
    points : (F, m, 2) float
    alpha : float

    Returns
    -------
    (F, m) float, ``[:, i]`` the spacing from point i to point i+1 (mod m)
    """
    step = np.roll(points, -1, axis=1) - points
    spacing = _spacing(step[..., 0], step[..., 1], alpha)
    nonzero = spacing > 0
    count = nonzero.sum(axis=1, keepdims=True)
    mean = np.where(count > 0, spacing.sum(axis=1, keepdims=True) / np.maximum(count, 1), 1.0)
    return np.where(nonzero, spacing, mean)


def tangents(windows: np.ndarray, spacing: np.ndarray, *, tension) -> np.ndarray:
    """Cardinal tangents ``(1 - q)(P_{i+1} - P_{i-1}) / (t_{i+1} - t_{i-1})``
    at the two middle points of each window.

    Parameters
    ----------
    windows : (2, F, S, 4) float, x and y planes of ``P_{a-1} .. P_{a+2}``
    spacing : (F, S, 3) float, from `window_spacings`, no zeros
    tension : float, or (S, 2) float (anything broadcastable to (F, S, 2)):
        q in [-1, 1] of each point a tangent is at, ``P_a`` then ``P_b``

    Returns
    -------
    (2, F, S, 2) float, x and y planes of ``m_a``, ``m_b``
    """
    diff = windows[..., 2:] - windows[..., :2]  # P_{a+1} - P_{a-1}, P_{a+2} - P_a
    span = spacing[..., :2] + spacing[..., 1:]  # t_{a+1} - t_{a-1}, t_{a+2} - t_a
    return (1.0 - tension) * diff / span


def hermite_ends(windows: np.ndarray, spacing: np.ndarray, *, tension) -> np.ndarray:
    """The Hermite ends ``P_a, P_b, h m_a, h m_b`` of each window's segment,
    with ``h = t_b - t_a`` and the tangents of `tangents`.

    Parameters
    ----------
    windows : (2, F, S, 4) float, x and y planes of ``P_{a-1} .. P_{a+2}``
    spacing : (F, S, 3) float, from `window_spacings`, no zeros
    tension : float or (S, 2) float, as for `tangents`

    Returns
    -------
    (2, F, S, 4) float, C-contiguous: as rows (2F, 4S), columns (segment, end)
    """
    scaled = tangents(windows, spacing, tension=tension)
    scaled *= spacing[..., 1:2]  # h m_a, h m_b
    return np.concatenate([windows[..., 1:3], scaled], axis=-1)


def power_coefficients(ends: np.ndarray) -> np.ndarray:
    """The segments' cubics ``S(u) = a0 + a1 u + a2 u^2 + a3 u^3`` from their
    Hermite ends, with the derivative's ``3 a3`` and ``2 a2``.

    Parameters
    ----------
    ends : (2, ..., 4) float, from `hermite_ends`

    Returns
    -------
    (6, 2, ...) float, ``a0 a1 a2 a3 3a3 2a2``
    """
    p_a, p_b, m_a, m_b = (ends[..., k] for k in range(4))
    a2 = 3.0 * (p_b - p_a) - 2.0 * m_a - m_b
    a3 = 2.0 * (p_a - p_b) + m_a + m_b
    return np.stack([p_a, m_a, a2, a3, 3.0 * a3, 2.0 * a2])


def evaluate(coefficients: np.ndarray, segment: np.ndarray, u: np.ndarray, *, derivative: bool):
    """Points (and u-derivatives) of the cubics at parameters that vary by
    frame, by Horner's rule: ``S = ((a3 u + a2) u + a1) u + a0``,
    ``S' = (3 a3 u + 2 a2) u + a1``.

    Parameters
    ----------
    coefficients : (6, 2, F, S) float, from `power_coefficients`
    segment : (r,) int, each point's segment
    u : (F, r) float in [0, 1]
    derivative : bool

    Returns
    -------
    points, derivatives : (2, F, r) float each; derivatives None unless asked for
    """
    a0, a1, a2, a3, a3x3, a2x2 = coefficients[..., segment]
    points = a3 * u
    points += a2
    points *= u
    points += a1
    points *= u
    points += a0
    if not derivative:
        return points, None
    slope = a3x3 * u
    slope += a2x2
    slope *= u
    slope += a1
    return points, slope


def hermite_basis(u: np.ndarray) -> np.ndarray:
    """The Hermite basis at ``u``, in the order of the ends.

    Parameters
    ----------
    u : (r,) float

    Returns
    -------
    (r, 4) float, ``h00 h01 h10 h11`` (the weights of ``P_a, P_b, h m_a, h m_b``)
    """
    u2 = u * u
    u3 = u2 * u
    return np.stack([2 * u3 - 3 * u2 + 1, -2 * u3 + 3 * u2, u3 - 2 * u2 + u, u3 - u2], axis=-1)


def hermite_basis_derivative(u: np.ndarray) -> np.ndarray:
    """Derivatives of `hermite_basis` with respect to ``u``, (r, 4) float."""
    u2 = u * u
    return np.stack([6 * u2 - 6 * u, -6 * u2 + 6 * u, 3 * u2 - 4 * u + 1, 3 * u2 - 2 * u], axis=-1)


def basis_matrix(
    segment: np.ndarray, u: np.ndarray, n_segments: int, *, derivative: bool = False
) -> np.ndarray:
    """The dense matrix that takes the ends of ``n_segments`` consecutive
    segments to points (or u-derivatives) at fixed parameters: ``ends`` as
    rows (2F, 4 n_segments) times it gives (2F, r).

    Parameters
    ----------
    segment : (r,) int, each point's segment, 0 .. n_segments - 1
    u : (r,) float in [0, 1]
    n_segments : int
    derivative : bool, the basis of `hermite_basis_derivative`

    Returns
    -------
    (4 n_segments, r) float, column j `hermite_basis` at ``u[j]`` in rows
    ``4 segment[j] .. 4 segment[j] + 3``, zero elsewhere
    """
    basis = (hermite_basis_derivative if derivative else hermite_basis)(u)
    rows = np.arange(len(u))
    dense = np.zeros((4 * n_segments, len(u)))
    for k in range(4):
        dense[4 * segment + k, rows] = basis[:, k]
    return dense
