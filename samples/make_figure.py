"""Generate the shipped sample ``samples/figure/``: a small front-facing character.

Twelve bones (``pelvis`` root, ``spine``, ``neck``, ``head``, two arms and two
legs of two bones each; bind rotations 90 and -180, so the hierarchy matters)
and six parts: ``l_leg``, ``r_leg``, ``torso``, ``head``, ``l_arm``, ``r_arm``.
The torso and head are rigid (weight 1 on ``spine`` / ``head``). Each limb is
one outline strip, tapered, built like ``samples/cylinder`` in the limb's own
frame (the upper bone along +x from the origin): rigid vertices at both ends,
smoothstep weights in a band around the joint, the two (0.5, 0.5) vertices at
the joint as the limb's control cluster, a round shoulder cap and a hand (arms)
or a foot (legs) at the far end.

Every sample position comes from ``ideal_bend`` of ``make_cylinder.py`` applied
in the limb's frame and mapped back to the world: one cluster sample (2
vertices) and one PSD shape (6 vertices) per limb, at that limb's bend pose.
Each pose names only its own joint channel, so the four poses are distinct
points of the one pose space the SPEC builds from all of them.

The animation waves the right arm (shoulder raised, elbow 0 -> -90 -> -130 ->
-90 ...) while the legs step, then flexes the left elbow and both knees to
their sample angles in turn. Frames 12 and 60 are exactly at ``r_elbow90``, 72
at ``l_elbow90``, 84 at ``l_knee60`` and 90 at ``r_knee60``; 0 and 96 at rest.
See ``samples/figure/README.md``.

Run ``python samples/make_figure.py [OUT_DIR]`` (default: ``samples/figure``
next to this file). Output is deterministic: stable key order, numbers rounded
to 6 decimals, weights that sum to exactly 1.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _load_cylinder():
    """``samples/make_cylinder.py`` as a module (by path, so this script works
    whether it is run, imported or loaded from a file by a test)."""
    name = "make_cylinder"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / "make_cylinder.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules[name] = module
    return module


_cyl = _load_cylinder()
ideal_bend = _cyl.ideal_bend
dumps = _cyl.dumps

DECIMALS = 6
"""Numbers in the JSON files are rounded to this many decimals."""

# -- skeleton ----------------------------------------------------------------

BONES = (
    # name, parent, x, y, rotation, length (local values, SPEC section 2)
    ("pelvis", None, 0.0, 100.0, 90.0, 20.0),
    ("spine", "pelvis", 20.0, 0.0, 0.0, 48.0),
    ("neck", "spine", 48.0, 0.0, 0.0, 10.0),
    ("head", "neck", 10.0, 0.0, 0.0, 30.0),
    ("l_upper_arm", "spine", 44.0, -25.0, -180.0, 40.0),
    ("l_forearm", "l_upper_arm", 40.0, 0.0, 0.0, 40.0),
    ("r_upper_arm", "spine", 44.0, 25.0, -180.0, 40.0),
    ("r_forearm", "r_upper_arm", 40.0, 0.0, 0.0, 40.0),
    ("l_thigh", "pelvis", 0.0, -10.0, -180.0, 50.0),
    ("l_shin", "l_thigh", 50.0, 0.0, 0.0, 50.0),
    ("r_thigh", "pelvis", 0.0, 10.0, -180.0, 50.0),
    ("r_shin", "r_thigh", 50.0, 0.0, 0.0, 50.0),
)
"""The pelvis points up (+y) from the hips at (0, 100); the spine, neck and head
continue up to the top of the head. Shoulders at (+-25, 164) and hips at
(+-10, 100); arms and legs hang straight down (world rotation -90). ``l_`` is
the character's left, on the viewer's right (+x): the figure faces the viewer."""

# -- limbs (in the limb frame: upper bone along +x from the origin) --------

ARM = {
    "upper_length": 40.0,
    "length": 80.0,
    "half_width": (5.5, 4.0),  # at x = 0 and at x = length, linear in between
    "band": (20.0, 60.0),  # smoothstep weights from upper to lower
    "band_step": 4.0,
    "rigid_stations": ((0.0, 10.0), (70.0, 80.0)),
    "radius": 10.0,  # ideal-bend fillet radius, about twice the half-width at the joint
    "start_cap": "round",
    "end_cap": "hand",
}
LEG = {
    "upper_length": 50.0,
    "length": 100.0,
    "half_width": (7.5, 4.5),
    "band": (25.0, 75.0),
    "band_step": 5.0,
    "rigid_stations": ((0.0, 12.5), (87.5, 100.0)),
    "radius": 12.0,
    "start_cap": "flat",
    "end_cap": "foot",
}

LIMBS = (
    # part, upper bone, lower bone, shape, outward side in the limb frame (+y or -y)
    ("l_leg", "l_thigh", "l_shin", LEG, 1.0),
    ("r_leg", "r_thigh", "r_shin", LEG, -1.0),
    ("l_arm", "l_upper_arm", "l_forearm", ARM, 1.0),
    ("r_arm", "r_upper_arm", "r_forearm", ARM, -1.0),
)
"""Hanging down, a limb frame's +y is the world's +x: outward for ``l_`` limbs,
inward for ``r_`` ones. Feet point outward."""

SHOULDER_CAP_ANGLES = (240.0, 210.0, 180.0, 150.0, 120.0)
"""Round cap behind the upper bone's origin (degrees, clockwise order)."""

HAND = {"centre": 85.0, "radius": 6.0, "angles": (120.0, 80.0, 40.0, 0.0, -40.0, -80.0, -120.0)}
"""A round hand beyond the wrist (x = 80), in the forearm's direction."""

FOOT = ((102.0, 9.0), (104.5, 14.0), (108.0, 15.5), (109.5, 13.0), (109.5, 0.0), (109.5, -5.5))
"""Foot outline beyond the ankle (x = 100) for outward side +y, ordered from +y
to -y; mirrored (and reversed) for outward side -y."""

# -- rigid parts (world coordinates) ------------------------------------------

HEAD = {"centre": (0.0, 193.0), "radii": (13.0, 15.0), "count": 24}
"""An ellipse bound to ``head``; the head bone pivots at (0, 178), its bottom."""

NECK_HALF_WIDTH = 4.5

TORSO_RIGHT = (
    (10.0, 169.5),
    (17.0, 166.5),
    (19.5, 160.0),
    (18.5, 148.0),
    (15.0, 128.0),
    (16.5, 112.0),
    (17.5, 100.0),
)
"""Right half (x > 0) of the torso below the neck, top to bottom; the neck
(half-width ``NECK_HALF_WIDTH``) runs from y = 172 up into the head."""

# -- poses, samples, animation -----------------------------------------------

POSES = {
    "r_elbow90": ("r_forearm", -90.0),
    "l_elbow90": ("l_forearm", 90.0),
    "l_knee60": ("l_shin", 60.0),
    "r_knee60": ("r_shin", -60.0),
}
"""Each limb's bend pose: one joint channel (the lower bone's rotation offset).
Elbows and knees bend outward (away from the body), so ``l_`` bends are
counter-clockwise (+) and ``r_`` bends clockwise (-)."""

POSE_OF_PART = {
    "r_arm": "r_elbow90",
    "l_arm": "l_elbow90",
    "l_leg": "l_knee60",
    "r_leg": "r_knee60",
}

PSD_PER_EDGE = 3
"""PSD shapes name the 3 mixed-weight vertices nearest the joint on each edge."""

ANIM_FPS = 24
ANIM_DURATION = 4.0
EASE = [0.42, 0.0, 0.58, 1.0]
EASE_OUT = [0.0, 0.0, 0.58, 1.0]
ANIM_TRACKS = {
    # bone -> channel -> keys (t, value, curve of the interval that starts here)
    "pelvis": {
        "translation": (
            (1.0, (0.0, 0.0), EASE),
            (1.25, (-2.0, 0.0), EASE),
            (1.5, (0.0, 0.0), EASE),
            (1.75, (2.0, 0.0), EASE),
            (2.0, (0.0, 0.0), None),
        )
    },
    "spine": {"rotation": ((1.0, 0.0, EASE), (1.5, 4.0, EASE), (2.0, 0.0, None))},
    "head": {"rotation": ((1.0, 0.0, EASE), (1.5, 8.0, EASE), (2.0, 0.0, None))},
    "r_upper_arm": {
        "rotation": ((0.5, 0.0, EASE), (1.0, -100.0, None), (2.0, -100.0, EASE), (2.5, 0.0, None))
    },
    "r_forearm": {
        "rotation": (
            (0.0, 0.0, EASE),
            (0.5, -90.0, None),
            (1.0, -90.0, EASE),
            (1.25, -130.0, EASE),
            (1.5, -90.0, EASE),
            (1.75, -130.0, EASE),
            (2.0, -90.0, None),
            (2.5, -90.0, EASE),
            (2.75, 0.0, None),
        )
    },
    "l_upper_arm": {"rotation": ((1.0, 0.0, EASE), (1.5, 15.0, EASE), (2.0, 0.0, None))},
    "l_forearm": {
        "rotation": (
            (1.0, 0.0, EASE),
            (1.5, 40.0, EASE),
            (2.0, 0.0, None),
            (2.75, 0.0, EASE),
            (3.0, 90.0, EASE),
            (3.25, 0.0, None),
        )
    },
    "l_thigh": {"rotation": ((1.0, 0.0, None), (1.25, 6.0, None), (1.5, 0.0, None))},
    "l_shin": {
        "rotation": (
            (1.0, 0.0, EASE_OUT),
            (1.25, 25.0, EASE),
            (1.5, 0.0, None),
            (3.25, 0.0, EASE),
            (3.5, 60.0, EASE),
            (3.75, 0.0, None),
        )
    },
    "r_thigh": {"rotation": ((1.5, 0.0, None), (1.75, -6.0, None), (2.0, 0.0, None))},
    "r_shin": {
        "rotation": (
            (1.5, 0.0, EASE_OUT),
            (1.75, -25.0, EASE),
            (2.0, 0.0, None),
            (3.5, 0.0, EASE),
            (3.75, -60.0, EASE),
            (4.0, 0.0, None),
        )
    },
}
"""0-0.5 s the right elbow bends to -90 (frame 12 = ``r_elbow90``), 0.5-1 s the
right shoulder rises, 1-2 s the forearm waves -90 <-> -130 while the legs step
(knees 30 deg) and the pelvis sways, 2-2.5 s the arm comes down (frame 60 =
``r_elbow90``) and straightens; then the left elbow (frame 72), the left knee
(frame 84) and the right knee (frame 90) bend to their sample angles in turn."""

SAMPLE_FRAMES = {12: "r_elbow90", 60: "r_elbow90", 72: "l_elbow90", 84: "l_knee60", 90: "r_knee60"}
"""Frames whose pose is exactly a named pose (documented; the tests check it)."""

REST_FRAMES = (0, 96)


# -- numbers -------------------------------------------------------------------


def _num(v: float) -> float | int:
    """Round to ``DECIMALS``; integral values become ints and -0 becomes 0."""
    r = round(float(v), DECIMALS)
    if r == 0.0:
        return 0
    return int(r) if r.is_integer() else r


def _point(p) -> list:
    return [_num(p[0]), _num(p[1])]


# -- transforms ----------------------------------------------------------------


def _local_matrix(x: float, y: float, rotation_deg: float) -> np.ndarray:
    """``T(x, y) R(rotation)`` (bind scales are all 1)."""
    t = math.radians(rotation_deg)
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def bind_world() -> dict[str, np.ndarray]:
    """Bind world matrix of every bone (``W_parent L``), rounded so that the
    +-90 deg rotations are exact."""
    world = {}
    for name, parent, x, y, rot, _length in BONES:
        local = _local_matrix(x, y, rot)
        m = local if parent is None else world[parent] @ local
        world[name] = np.round(m, 12) + 0.0
    return world


def _apply(m: np.ndarray, points) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return p @ m[:2, :2].T + m[:2, 2]


def _unapply(m: np.ndarray, points) -> np.ndarray:
    return _apply(np.linalg.inv(m), points)


# -- limb geometry (limb frame) -------------------------------------------------


def stations(shape: dict) -> np.ndarray:
    """Bind x of the vertices along one edge of a limb, increasing."""
    lo, hi = shape["band"]
    n = int(round((hi - lo) / shape["band_step"]))
    band = lo + shape["band_step"] * np.arange(n + 1)
    first, last = shape["rigid_stations"]
    return np.unique(np.concatenate([np.array(first), band, np.array(last)]))


def half_width(shape: dict, x) -> np.ndarray:
    h0, h1 = shape["half_width"]
    return h0 + (h1 - h0) * np.asarray(x, dtype=float) / shape["length"]


def lower_weight(shape: dict, x: float) -> float:
    """Weight of the lower bone at bind x: smoothstep over the band, rounded to
    ``DECIMALS`` (exact in decimal at the shipped stations)."""
    lo, hi = shape["band"]
    u = min(max((x - lo) / (hi - lo), 0.0), 1.0)
    return round(3.0 * u * u - 2.0 * u * u * u, DECIMALS)


def _end_cap(shape: dict, side: float) -> list[tuple[float, float]]:
    """Points beyond the far end (x = length), ordered from +y to -y."""
    if shape["end_cap"] == "hand":
        c, r = HAND["centre"], HAND["radius"]
        return [
            (c + r * math.cos(math.radians(a)), r * math.sin(math.radians(a)))
            for a in HAND["angles"]
        ]
    pts = list(FOOT)
    if side < 0:
        pts = [(x, -y) for x, y in reversed(pts)]
    return pts


def _start_cap(shape: dict) -> list[tuple[float, float]]:
    """Points behind the near end (x = 0), ordered from -y to +y."""
    if shape["start_cap"] == "flat":
        return []
    r = half_width(shape, 0.0)
    return [
        (r * math.cos(math.radians(a)), r * math.sin(math.radians(a))) for a in SHOULDER_CAP_ANGLES
    ]


def limb_outline(shape: dict, side: float) -> tuple[np.ndarray, list[float], int, int]:
    """The limb's closed outline in its frame, clockwise (y up): top edge
    (+y) from x = 0 to the far end, the end cap, the bottom edge back, the start
    cap. Returns (points, lower-bone weight per vertex, top cluster index,
    bottom cluster index)."""
    xs = stations(shape)
    hs = half_width(shape, xs)
    top = [(float(x), float(h)) for x, h in zip(xs, hs, strict=True)]
    bottom = [(float(x), -float(h)) for x, h in zip(xs[::-1], hs[::-1], strict=True)]
    end, start = _end_cap(shape, side), _start_cap(shape)
    points = top + end + bottom + start
    weights = (
        [lower_weight(shape, x) for x in xs]
        + [1.0] * len(end)
        + [lower_weight(shape, x) for x in xs[::-1]]
        + [0.0] * len(start)
    )
    (hits,) = np.nonzero(np.isclose(xs, shape["upper_length"]))
    if len(hits) != 1:
        raise ValueError("the stations must contain the joint exactly once")
    i = int(hits[0])
    n = len(xs)
    return np.array(points), weights, i, n + len(end) + (n - 1 - i)


def psd_indices(shape: dict, lower: list[float], cluster: tuple[int, int]) -> list[int]:
    """The ``PSD_PER_EDGE`` mixed-weight vertices nearest the joint on each edge
    (sorted outline indices; the cluster vertices are among them)."""
    out = []
    for c in cluster:
        mixed = [i for i, w in enumerate(lower) if 0.0 < w < 1.0 and abs(i - c) <= PSD_PER_EDGE]
        out += sorted(mixed, key=lambda i: (abs(i - c), i))[:PSD_PER_EDGE]
    return sorted(out)


def weight_map(upper: str, lower: str, wl: float) -> dict:
    """Weights without zero entries; they sum to exactly 1 in decimal."""
    wu = round(1.0 - wl, DECIMALS)
    out = {}
    if wu > 0.0:
        out[upper] = _num(wu)
    if wl > 0.0:
        out[lower] = _num(wl)
    return out


# -- rigid parts -------------------------------------------------------------------


def head_outline() -> np.ndarray:
    """The head ellipse, clockwise from the top."""
    (cx, cy), (rx, ry), n = HEAD["centre"], HEAD["radii"], HEAD["count"]
    a = np.radians(90.0 - 360.0 * np.arange(n) / n)
    return np.stack([cx + rx * np.cos(a), cy + ry * np.sin(a)], axis=1)


def torso_outline() -> np.ndarray:
    """The torso with its neck, clockwise from the top left of the neck; the
    neck ends on the head's ellipse."""
    (_cx, cy), (rx, ry) = HEAD["centre"], HEAD["radii"]
    w = NECK_HALF_WIDTH
    neck_top = cy - ry * math.sqrt(1.0 - (w / rx) ** 2)
    right = [(w, neck_top), (w, 172.0), *TORSO_RIGHT]
    left = [(-x, y) for x, y in reversed(right)]
    return np.array([left[-1], *right, *left[:-1]])


# -- documents ---------------------------------------------------------------------


def _limbs():
    """Per limb: (part name, upper, lower, shape, world bind outline (rounded),
    lower weights, cluster, limb-frame matrix)."""
    world = bind_world()
    out = []
    for part, upper, lower, shape, side in LIMBS:
        local, wl, top, bottom = limb_outline(shape, side)
        frame = world[upper]
        bind = np.array([[_num(x), _num(y)] for x, y in _apply(frame, local)], dtype=float)
        out.append((part, upper, lower, shape, bind, wl, (top, bottom), frame))
    return out


def ideal_positions(bind: np.ndarray, frame: np.ndarray, shape: dict, angle: float, idx) -> dict:
    """``{"index": [x, y]}``: the ideal bend of the given (world, bind) vertices,
    computed in the limb frame and mapped back."""
    local = _unapply(frame, bind[list(idx)])
    bent = ideal_bend(local, angle, joint_x=shape["upper_length"], radius=shape["radius"])
    return {str(i): _point(p) for i, p in zip(idx, _apply(frame, bent), strict=True)}


def build_rig() -> dict:
    """The rig document (ccm-rig version 1)."""
    limbs = {p[0]: p for p in _limbs()}
    parts = {}
    for part, upper, lower, _shape, bind, wl, cluster, _frame in limbs.values():
        joint = "elbow" if "arm" in part else "knee"
        parts[part] = {
            "name": part,
            "outline": [_point(p) for p in bind],
            "weights": [weight_map(upper, lower, w) for w in wl],
            "clusters": [{"name": f"{part[:2]}{joint}", "vertices": list(cluster)}],
        }
    torso, head = torso_outline(), head_outline()
    parts["torso"] = {
        "name": "torso",
        "outline": [_point(p) for p in torso],
        "weights": [{"spine": 1} for _ in torso],
    }
    parts["head"] = {
        "name": "head",
        "outline": [_point(p) for p in head],
        "weights": [{"head": 1} for _ in head],
    }
    order = ("l_leg", "r_leg", "torso", "head", "l_arm", "r_arm")
    cluster_samples, psd_shapes = [], []
    for pose, (bone, angle) in POSES.items():
        part = next(p for p, pp in POSE_OF_PART.items() if pp == pose)
        _p, _u, lower, shape, bind, wl, cluster, frame = limbs[part]
        assert lower == bone
        cluster_samples.append(
            {
                "pose": pose,
                "part": part,
                "positions": ideal_positions(bind, frame, shape, angle, cluster),
            }
        )
        psd = psd_indices(shape, wl, cluster)
        psd_shapes.append(
            {
                "pose": pose,
                "part": part,
                "positions": ideal_positions(bind, frame, shape, angle, psd),
            }
        )
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "figure",
        "note": (
            "Generated by samples/make_figure.py (do not edit by hand). A small character: "
            "limb strips with a control cluster at each elbow and knee; sample positions from "
            "make_cylinder.py's ideal_bend in each limb's frame."
        ),
        "bones": [
            {
                "name": name,
                "parent": parent,
                "x": _num(x),
                "y": _num(y),
                "rotation": _num(rot),
                "scale": [1, 1],
                "length": _num(length),
            }
            for name, parent, x, y, rot, length in BONES
        ],
        "parts": [parts[name] for name in order],
        "poses": {pose: {bone: {"rotation": _num(a)}} for pose, (bone, a) in POSES.items()},
        "cluster_samples": cluster_samples,
        "psd_shapes": psd_shapes,
        "settings": {
            "tension": -0.5,
            "parameterization": "chord",
            "free_parameter": "bind",
            "detail": True,
            "rbf_width": None,
            "rbf_regularization": 0,
        },
    }


def _key(t: float, value, curve) -> dict:
    v = [_num(c) for c in value] if isinstance(value, tuple | list) else _num(value)
    key = {"t": _num(t), "value": v}
    if curve is not None and curve != "linear":
        key["curve"] = [_num(c) for c in curve]
    return key


def build_anim() -> dict:
    """The animation document (ccm-anim version 1)."""
    return {
        "format": "ccm-anim",
        "version": 1,
        "fps": ANIM_FPS,
        "duration": _num(ANIM_DURATION),
        "tracks": {
            bone: {ch: [_key(*k) for k in keys] for ch, keys in channels.items()}
            for bone, channels in ANIM_TRACKS.items()
        },
    }


def render() -> dict[str, str]:
    """File name -> file text of the sample."""
    return {"rig.json": dumps(build_rig()) + "\n", "anim.json": dumps(build_anim()) + "\n"}


def write_sample(out_dir: Path) -> list[Path]:
    """Write rig.json and anim.json into out_dir (created if missing)."""
    return _cyl.write_sample(out_dir, render())


def main(argv: list[str] | None = None) -> int:
    return _cyl.main(argv, script="make_figure.py", sample="figure", files=render)


if __name__ == "__main__":
    sys.exit(main())
