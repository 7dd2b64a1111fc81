"""Generate the shipped sample ``samples/cylinder/`` (the paper's Fig. 1 "hand").

A flat two-bone cylinder: bone ``upper`` at the origin along +x, bone ``lower``
its child at x = 100, both 100 long. The outline is a strip of half-width
``HALF_WIDTH`` from x = 0 to x = 200, top edge left to right, then bottom edge
right to left (clockwise with y up). The elbow band x in [50, 150] is sampled
every 5 units with smoothstep weights; the two vertices at x = 100 carry
(0.5, 0.5) and form the only control cluster ``elbow``.

Sample positions are not hand tuned: they come from :func:`ideal_bend`, a
geometric ideal bend (centreline = straight upper part, circular fillet of
radius ``FILLET_RADIUS`` tangent to both bone lines, straight lower part; the
cross-section is carried perpendicular to the centreline). See
``samples/cylinder/README.md`` for the construction and why.

Run ``python samples/make_cylinder.py [OUT_DIR]`` (default: ``samples/cylinder``
next to this file). Output is deterministic: stable key order, numbers rounded
to ``DECIMALS`` decimals.

Pure numpy + json; every function except :func:`write_sample` and :func:`main`
is pure.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

HALF_WIDTH = 10.0
"""Half-width h of the strip (the SPEC example uses 10)."""

FILLET_RADIUS = 2.0 * HALF_WIDTH
"""Radius r of the ideal bend's centreline fillet. r = 2h: the inner edge keeps
radius r - h = h (r = h would shrink it to a point), and at the animation's
largest angle, 135 deg, the fillet band |x - 100| <= r tan(67.5 deg) = 48.3
stays inside the weighted band [50, 150], so every rigid vertex stays exactly
rigid in the ideal for the whole animation."""

JOINT_X = 100.0
"""Bind x of the joint (the ``lower`` bone's origin)."""

LENGTH = 200.0
"""Total length of the strip (two bones of 100)."""

BAND = (50.0, 150.0)
"""Mixed-weight band: weights go from ``upper`` to ``lower`` by a smoothstep."""

BAND_STEP = 5.0
"""Vertex spacing inside the band."""

RIGID_STATIONS = ((0.0, 25.0), (175.0, 200.0))
"""Extra rigid stations left and right of the band (the band ends are rigid too)."""

DECIMALS = 6
"""Numbers in the JSON files are rounded to this many decimals."""

SAMPLE_ANGLES = {"bend45": 45.0, "bend90": 90.0}
"""The named poses: rotation offsets of ``lower`` in degrees."""

CLUSTER_POSE = "bend90"
"""CCM's single sample pose."""

PSD_POSES = ("bend45", "bend90")
"""PSD's two sample poses."""

PSD_PER_EDGE = 3
"""PSD shapes name this many vertices per edge nearest the joint (3 + 3 = 6)."""

# Animation: (time s, lower rotation deg, curve of the interval that starts here).
EASE_IN_OUT = [0.42, 0.0, 0.58, 1.0]
ANIM_FPS = 24
ANIM_KEYS = (
    (0.0, 0.0, EASE_IN_OUT),
    (1.5, 90.0, "linear"),
    (2.25, 135.0, "linear"),
    (3.5, 0.0, None),
)


def stations() -> np.ndarray:
    """Bind x of the vertices along one edge, increasing, from 0 to ``LENGTH``."""
    lo, hi = BAND
    n = int(round((hi - lo) / BAND_STEP))
    band = lo + BAND_STEP * np.arange(n + 1)
    return np.concatenate([np.array(RIGID_STATIONS[0]), band, np.array(RIGID_STATIONS[1])])


def bind_outline(xs: np.ndarray, h: float = HALF_WIDTH) -> np.ndarray:
    """The closed outline (2n, 2): top edge (y = +h) left to right, then bottom
    edge (y = -h) right to left."""
    top = np.stack([xs, np.full_like(xs, h)], axis=1)
    bottom = np.stack([xs[::-1], np.full_like(xs, -h)], axis=1)
    return np.concatenate([top, bottom])


def lower_weight(x: float) -> float:
    """Weight of ``lower`` at bind x: smoothstep 3u^2 - 2u^3 over the band, rounded
    to ``DECIMALS`` (exact in decimal at the shipped stations, so upper = 1 - lower
    makes the sum exactly 1 in decimal)."""
    lo, hi = BAND
    u = min(max((x - lo) / (hi - lo), 0.0), 1.0)
    return round(3.0 * u * u - 2.0 * u * u * u, DECIMALS)


def weight_map(x: float) -> dict[str, float]:
    """Per-vertex weights ``{"upper": ..., "lower": ...}`` without zero entries
    (a weight of exactly 1 is written as the integer 1)."""
    wl = lower_weight(x)
    wu = round(1.0 - wl, DECIMALS)
    out = {}
    if wu > 0.0:
        out["upper"] = _num(wu)
    if wl > 0.0:
        out["lower"] = _num(wl)
    return out


def _rotate(points: np.ndarray, angle_rad: float, centre: tuple[float, float]) -> np.ndarray:
    """Rotate points (N, 2) counter-clockwise by angle_rad about centre."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    d = points - np.asarray(centre)
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1) + centre


def rigid_lower(points: np.ndarray, angle_deg: float, joint_x: float = JOINT_X) -> np.ndarray:
    """Rigid motion of the ``lower`` bone: rotation by angle_deg about (joint_x, 0)."""
    return _rotate(np.asarray(points, dtype=float), math.radians(angle_deg), (joint_x, 0.0))


def fillet_half_length(angle_deg: float, radius: float = FILLET_RADIUS) -> float:
    """Distance a = r tan(|theta|/2) from the joint to each tangent point of the
    fillet; bind vertices with |x - joint| < a lie on the arc."""
    return radius * math.tan(math.radians(abs(angle_deg)) / 2.0)


def ideal_bend(
    points,
    angle_deg: float,
    *,
    joint_x: float = JOINT_X,
    radius: float = FILLET_RADIUS,
) -> np.ndarray:
    """Map bind points (N, 2) of a strip along the x axis to an ideal bend of the
    ``lower`` part by angle_deg (counter-clockwise, |angle| < 180) about
    (joint_x, 0); ``upper`` stays put.

    The ideal centreline is the upper bone's line up to its tangent point
    (joint_x - a, 0), a circular arc of ``radius`` tangent to both bone lines
    (a = r tan(|theta|/2)), then the rotated lower bone's line from its tangent
    point on. A bind point (x, y) maps to centreline(x) + y * N(x), N the unit
    normal (tangent turned +90 deg), with the parameterisation:

    - x <= joint_x - a: unchanged (upper's rigid motion, the identity);
    - x >= joint_x + a: lower's rigid motion, exactly;
    - in between: the bind length 2a maps uniformly onto the arc (length r |theta|,
      shorter than 2a), i.e. angle phi = theta (x - (joint_x - a)) / (2a).

    Cross-sections stay perpendicular to the centreline and keep their width, so
    the inner side never collapses (for radius > |y|). At angle 0 this is the
    identity. Pure: returns a new array.
    """
    p = np.array(points, dtype=float).reshape(-1, 2)
    if not abs(angle_deg) < 180.0:
        raise ValueError(f"ideal_bend: |angle| must be < 180 deg, got {angle_deg}")
    if angle_deg < 0.0:
        # Mirror in the x axis: bending by -theta is the mirror image of bending by theta.
        mirrored = p * np.array([1.0, -1.0])
        return ideal_bend(mirrored, -angle_deg, joint_x=joint_x, radius=radius) * np.array(
            [1.0, -1.0]
        )
    theta = math.radians(angle_deg)
    a = fillet_half_length(angle_deg, radius)
    x, y = p[:, 0], p[:, 1]
    out = p.copy()
    far = x >= joint_x + a
    out[far] = rigid_lower(p[far], angle_deg, joint_x)
    arc = (x > joint_x - a) & ~far
    if np.any(arc):
        phi = theta * (x[arc] - (joint_x - a)) / (2.0 * a)
        cx, cy = joint_x - a, radius  # fillet centre, on the inner (+y) side
        px, py = cx + radius * np.sin(phi), cy - radius * np.cos(phi)
        nx, ny = -np.sin(phi), np.cos(phi)
        out[arc] = np.stack([px + y[arc] * nx, py + y[arc] * ny], axis=1)
    return out


def cluster_indices(xs: np.ndarray) -> tuple[int, int]:
    """Outline indices (top, bottom) of the two vertices at x = ``JOINT_X``."""
    (hits,) = np.nonzero(np.isclose(xs, JOINT_X))
    if len(hits) != 1:
        raise ValueError("the stations must contain the joint exactly once")
    i = int(hits[0])
    return i, 2 * len(xs) - 1 - i


def psd_indices(xs: np.ndarray, per_edge: int = PSD_PER_EDGE) -> list[int]:
    """The ``per_edge`` mixed-weight vertices nearest the joint on each edge,
    as sorted outline indices (6 in all by default; includes the cluster)."""
    n = len(xs)
    mixed = [i for i in range(n) if len(weight_map(float(xs[i]))) == 2]
    near = sorted(mixed, key=lambda i: (abs(xs[i] - JOINT_X), i))[:per_edge]
    return sorted([i for i in near] + [2 * n - 1 - i for i in near])


def _num(v: float) -> float | int:
    """Round to ``DECIMALS``; integral values become ints and -0 becomes 0."""
    r = round(float(v), DECIMALS)
    if r == 0.0:
        return 0
    return int(r) if r.is_integer() else r


def _positions(outline: np.ndarray, indices: list[int], angle_deg: float) -> dict[str, list]:
    """``{"index": [x, y]}`` of the ideal bend of the given vertices."""
    ideal = ideal_bend(outline[indices], angle_deg)
    return {str(i): [_num(px), _num(py)] for i, (px, py) in zip(indices, ideal, strict=True)}


def build_rig() -> dict:
    """The rig document (ccm-rig version 1)."""
    xs = stations()
    outline = bind_outline(xs)
    top, bottom = cluster_indices(xs)
    psd = psd_indices(xs)
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "cylinder",
        "note": (
            "Generated by samples/make_cylinder.py (do not edit by hand). Paper Fig. 1 "
            "two-bone cylinder; sample positions from the script's ideal_bend "
            f"(circular centreline fillet of radius {_num(FILLET_RADIUS)})."
        ),
        "bones": [
            {
                "name": "upper",
                "parent": None,
                "x": 0,
                "y": 0,
                "rotation": 0,
                "scale": [1, 1],
                "length": _num(JOINT_X),
            },
            {
                "name": "lower",
                "parent": "upper",
                "x": _num(JOINT_X),
                "y": 0,
                "rotation": 0,
                "scale": [1, 1],
                "length": _num(LENGTH - JOINT_X),
            },
        ],
        "parts": [
            {
                "name": "arm",
                "outline": [[_num(px), _num(py)] for px, py in outline],
                "weights": [weight_map(float(px)) for px, _ in outline],
                "clusters": [{"name": "elbow", "vertices": [top, bottom]}],
            }
        ],
        "poses": {name: {"lower": {"rotation": _num(a)}} for name, a in SAMPLE_ANGLES.items()},
        "cluster_samples": [
            {
                "pose": CLUSTER_POSE,
                "part": "arm",
                "positions": _positions(outline, [top, bottom], SAMPLE_ANGLES[CLUSTER_POSE]),
            }
        ],
        "psd_shapes": [
            {
                "pose": pose,
                "part": "arm",
                "positions": _positions(outline, psd, SAMPLE_ANGLES[pose]),
            }
            for pose in PSD_POSES
        ],
        "settings": {
            "tension": -0.5,
            "parameterization": "chord",
            "free_parameter": "bind",
            "detail": True,
            "rbf_width": None,
            "rbf_regularization": 0,
        },
    }


def build_anim() -> dict:
    """The animation document (ccm-anim version 1): lower 0 -> 90 (eased) -> 135
    -> back to 0. Frames 18, 36, 64 and 74 land exactly on 45, 90, 90 and 45 deg."""
    keys = []
    for t, value, curve in ANIM_KEYS:
        key = {"t": _num(t), "value": _num(value)}
        if curve is not None and curve != "linear":
            key["curve"] = [_num(c) for c in curve]
        keys.append(key)
    return {
        "format": "ccm-anim",
        "version": 1,
        "fps": ANIM_FPS,
        "duration": _num(ANIM_KEYS[-1][0]),
        "tracks": {"lower": {"rotation": keys}},
    }


def _is_scalar(v) -> bool:
    return not isinstance(v, dict | list)


def _is_leaf(obj) -> bool:
    """Goes on one line: a list of scalars, or a dict of scalars and lists of scalars
    (a weight map, a bone, a key, a sample's positions). Lists of lists (an outline)
    go one item a line."""
    if isinstance(obj, list):
        return all(_is_scalar(v) for v in obj)
    return all(_is_scalar(v) or (isinstance(v, list) and _is_leaf(v)) for v in obj.values())


def dumps(obj, indent: int = 0) -> str:
    """Deterministic JSON: containers of scalars on one line, others one item a line."""
    if not isinstance(obj, dict | list) or _is_leaf(obj):
        return json.dumps(obj, separators=(", ", ": "))
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(obj, dict):
        items = [f"{inner}{json.dumps(k)}: {dumps(v, indent + 2)}" for k, v in obj.items()]
        open_, close = "{", "}"
    else:
        items = [f"{inner}{dumps(v, indent + 2)}" for v in obj]
        open_, close = "[", "]"
    if not items:
        return open_ + close
    return open_ + "\n" + ",\n".join(items) + "\n" + pad + close


def render() -> dict[str, str]:
    """File name -> file text of the sample."""
    return {"rig.json": dumps(build_rig()) + "\n", "anim.json": dumps(build_anim()) + "\n"}


def write_sample(out_dir: Path, files: dict[str, str] | None = None) -> list[Path]:
    """Write the sample's files (by default this one's `render`) into out_dir
    (created if missing)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in (render() if files is None else files).items():
        path = out_dir / name
        path.write_text(text, encoding="utf-8", newline="\n")
        written.append(path)
    return written


def main(
    argv: list[str] | None = None,
    *,
    script: str = "make_cylinder.py",
    sample: str = "cylinder",
    files=render,
) -> int:
    """``python samples/SCRIPT [OUT_DIR]``: write the sample, by default into samples/SAMPLE."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) > 1:
        print(f"usage: python samples/{script} [OUT_DIR]", file=sys.stderr)
        return 2
    out_dir = Path(argv[0]) if argv else Path(__file__).resolve().parent / sample
    for path in write_sample(out_dir, files()):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
