"""Closed cardinal splines through a part's fixed vertices (SPEC §3; the paper's
section on cardinal splines).

Knots ``t_{i+1} = t_i + |P_{i+1} - P_i|^alpha`` (alpha 1 chord length, 0.5
centripetal, 0 uniform); finite-difference tangents
``m_i = (1 - q)(P_{i+1} - P_{i-1}) / (t_{i+1} - t_{i-1})`` (the paper's formula, not
the Barry-Goldman form); each segment a cubic Hermite curve. Neighbours wrap
around the closed outline. All functions are batched over frames.
"""

from __future__ import annotations

import numpy as np

#: ``parameterization`` setting -> alpha.
ALPHA = {"chord": 1.0, "centripetal": 0.5, "uniform": 0.0}


def knot_spacings(points: np.ndarray, alpha: float) -> np.ndarray:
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
    chord = np.linalg.norm(np.roll(points, -1, axis=1) - points, axis=-1)
    spacing = chord**alpha if alpha != 1.0 else chord
    spacing = np.where(chord > 0, spacing, 0.0)
    nonzero = spacing > 0
    count = nonzero.sum(axis=1, keepdims=True)
    mean = np.where(count > 0, spacing.sum(axis=1, keepdims=True) / np.maximum(count, 1), 1.0)
    return np.where(nonzero, spacing, mean)


def tangents(points: np.ndarray, spacing: np.ndarray, tension: float) -> np.ndarray:
    """Cardinal tangents ``(1 - q)(P_{i+1} - P_{i-1}) / (t_{i+1} - t_{i-1})``.

    Parameters
    ----------
    points : (F, m, 2) float
    spacing : (F, m) float, from `knot_spacings`
    tension : float, q in [-1, 1]

    Returns
    -------
    (F, m, 2) float
    """
    span = np.roll(spacing, 1, axis=1) + spacing
    diff = np.roll(points, -1, axis=1) - np.roll(points, 1, axis=1)
    return (1.0 - tension) * diff / span[..., None]


def hermite_basis(u: np.ndarray) -> tuple:
    """``h00, h10, h01, h11`` at ``u``."""
    u2 = u * u
    u3 = u2 * u
    return 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2


def hermite_basis_derivative(u: np.ndarray) -> tuple:
    """Derivatives of `hermite_basis` with respect to ``u``."""
    u2 = u * u
    return 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u


def hermite(p_a, m_a, p_b, m_b, h, u, *, derivative: bool = False) -> np.ndarray:
    """Points (or derivatives in ``u``) of the Hermite segments
    ``S(u) = h00 P_a + h10 h m_a + h01 P_b + h11 h m_b``.

    Parameters
    ----------
    p_a, m_a, p_b, m_b : (..., 2) float, end points and tangents
    h : (...) float, the knot spacing ``t_b - t_a``
    u : (...) float in [0, 1]
    """
    b00, b10, b01, b11 = (hermite_basis_derivative if derivative else hermite_basis)(u)
    h = h[..., None]
    return (
        b00[..., None] * p_a
        + (b10[..., None] * h) * m_a
        + b01[..., None] * p_b
        + (b11[..., None] * h) * m_b
    )
