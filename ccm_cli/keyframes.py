"""Keyframe sampling (the README's Formats): a key's curve shapes the interval from that key
to the next — linear, step, or a cubic Bézier easing with CSS ``cubic-bezier``
meaning; before the first key and after the last the value holds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LINEAR, STEP, BEZIER = 0, 1, 2

#: Bisection steps for the Bézier easing: 2**-60 of the interval, exact to
#: float64 and the same bits on every machine (no data-dependent iteration).
_BISECT = 60


@dataclass(frozen=True)
class Channel:
    """One animated channel.

    Attributes
    ----------
    t : (K,) float, strictly increasing key times
    values : (K, D) float
    kind : (K,) int, LINEAR / STEP / BEZIER of the interval after each key
    bezier : (K, 4) float, (x1, y1, x2, y2) where kind is BEZIER
    """

    t: np.ndarray
    values: np.ndarray
    kind: np.ndarray
    bezier: np.ndarray

    @classmethod
    def from_keys(cls, keys) -> Channel:
        """From format keys (objects with ``t``, ``value``, ``curve``)."""
        t = np.array([k.t for k in keys], dtype=np.float64)
        values = np.array([np.atleast_1d(k.value) for k in keys], dtype=np.float64)
        kind = np.zeros(len(keys), dtype=np.int64)
        bezier = np.zeros((len(keys), 4))
        for i, k in enumerate(keys):
            if k.curve == "step":
                kind[i] = STEP
            elif not isinstance(k.curve, str):
                kind[i] = BEZIER
                bezier[i] = k.curve
        return cls(t, values, kind, bezier)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Values at ``times`` (F,), shape (F, D)."""
        return sample_channels([self], times)[0]

    def _intervals(self, times: np.ndarray):
        """Per time: the keys around it, the fraction between them, and the
        Bézier parameters where that interval eases (``None`` if none does)."""
        k = len(self.t)
        i = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, k - 1)
        j = np.minimum(i + 1, k - 1)
        span = self.t[j] - self.t[i]
        inside = (times > self.t[0]) & (times < self.t[-1]) & (span > 0)
        u = np.where(inside, (times - self.t[i]) / np.where(span > 0, span, 1.0), 0.0)
        u = np.clip(u, 0.0, 1.0)
        kind = self.kind[i]
        u = np.where(kind == STEP, 0.0, u)
        # At and after the last key the value holds at the last key's value.
        u = np.where(times >= self.t[-1], 1.0, u)
        eased = (kind == BEZIER) & inside
        return i, j, u, eased


def sample_channels(channels, times: np.ndarray) -> list:
    """Values of several channels at ``times`` (F,), one (F, D) array each.

    The Bézier easings of every channel are solved together, in one
    bisection: its cost is per call, not per value.
    """
    times = np.asarray(times, dtype=np.float64)
    parts = [ch._intervals(times) for ch in channels]
    xs = [u[eased] for (_, _, u, eased) in parts]
    params = [ch.bezier[i[eased]] for ch, (i, _, _, eased) in zip(channels, parts, strict=True)]
    if any(len(x) for x in xs):
        solved = cubic_bezier_ease(np.concatenate(xs), np.concatenate(params))
        offsets = np.cumsum([0] + [len(x) for x in xs])
        for n, (_, _, u, eased) in enumerate(parts):
            u[eased] = solved[offsets[n] : offsets[n + 1]]
    out = []
    for ch, (i, j, u, _) in zip(channels, parts, strict=True):
        a, b = ch.values[i], ch.values[j]
        out.append(a + (b - a) * u[:, None])
    return out


def cubic_bezier_ease(x: np.ndarray, params: np.ndarray) -> np.ndarray:
    """CSS ``cubic-bezier(x1, y1, x2, y2)`` easing: the curve from (0, 0) to
    (1, 1) with those control points, read as y at abscissa ``x``.

    Parameters
    ----------
    x : (F,) float in [0, 1]
    params : (F, 4) float, (x1, y1, x2, y2) with x1, x2 in [0, 1]
    """
    x1, y1, x2, y2 = (params[:, c] for c in range(4))

    def bez(s, p1, p2):
        r = 1.0 - s
        return 3.0 * r * r * s * p1 + 3.0 * r * s * s * p2 + s * s * s

    # x(s) is monotone for x1, x2 in [0, 1]: bisection always converges.
    lo = np.zeros_like(x)
    hi = np.ones_like(x)
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        below = bez(mid, x1, x2) < x
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return bez(0.5 * (lo + hi), y1, y2)
