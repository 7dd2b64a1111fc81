"""The shipped sample samples/cylinder/: generated, not hand edited, and its
ideal bend (the source of every sample position) behaves as documented."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "samples" / "make_cylinder.py"
SHIPPED = ROOT / "samples" / "cylinder"


def _load_script():
    spec = importlib.util.spec_from_file_location("make_cylinder", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


mc = _load_script()


@pytest.fixture(scope="module")
def rig() -> dict:
    return json.loads((SHIPPED / "rig.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def anim() -> dict:
    return json.loads((SHIPPED / "anim.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def outline(rig) -> np.ndarray:
    return np.array(rig["parts"][0]["outline"], dtype=float)


def _rigid_lower(points: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotation by angle_deg about the joint (100, 0), written out independently."""
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    joint = np.array([100.0, 0.0])
    return (points - joint) @ rot.T + joint


@pytest.mark.parametrize("how", ["subprocess", "module"])
def test_shipped_files_match_a_fresh_generation(tmp_path, how):
    if how == "subprocess":
        subprocess.run(
            [sys.executable, str(SCRIPT), str(tmp_path)], check=True, capture_output=True
        )
    else:
        mc.write_sample(tmp_path)
    for name in ("rig.json", "anim.json"):
        assert (tmp_path / name).read_bytes() == (SHIPPED / name).read_bytes(), (
            f"samples/cylinder/{name} drifted; run python samples/make_cylinder.py"
        )


def test_generation_is_deterministic():
    assert mc.render() == mc.render()


def test_rig_shape(rig, outline):
    assert rig["format"] == "ccm-rig" and rig["version"] == 1
    bones = {b["name"]: b for b in rig["bones"]}
    assert bones["upper"]["parent"] is None and bones["upper"]["length"] == 100
    assert bones["lower"]["parent"] == "upper" and bones["lower"]["x"] == 100
    assert bones["lower"]["length"] == 100
    (part,) = rig["parts"]
    n = len(outline)
    assert n % 2 == 0 and len(part["weights"]) == n
    top, bottom = outline[: n // 2], outline[n // 2 :]
    h = mc.HALF_WIDTH
    assert np.all(top[:, 1] == h) and np.all(bottom[:, 1] == -h)
    assert np.all(np.diff(top[:, 0]) > 0) and np.all(np.diff(bottom[:, 0]) < 0)
    assert top[0, 0] == 0 and top[-1, 0] == 200 and bottom[0, 0] == 200
    # Closed outline is clockwise (y up): negative shoelace area.
    x, y = outline[:, 0], outline[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area == pytest.approx(-200 * 2 * h)
    assert rig["settings"] == {
        "tension": -0.5,
        "parameterization": "chord",
        "free_parameter": "bind",
        "detail": True,
        "rbf_width": None,
        "rbf_regularization": 0,
    }


def test_weights_non_negative_and_sum_to_one(rig, outline):
    weights = rig["parts"][0]["weights"]
    for i, w in enumerate(weights):
        assert set(w) <= {"upper", "lower"}
        assert all(v >= 0 for v in w.values()), i
        assert abs(sum(w.values()) - 1.0) <= 1e-9, (i, w)
    # Smooth from upper to lower along x; symmetric top/bottom.
    lower = np.array([w.get("lower", 0.0) for w in weights])
    n = len(outline)
    assert np.all(np.diff(lower[: n // 2]) >= 0)
    assert np.array_equal(lower[: n // 2], lower[n // 2 :][::-1])
    rigid = [i for i, w in enumerate(weights) if max(w.values()) >= 1 - 1e-9]
    assert {float(outline[i, 0]) for i in rigid} == {0, 25, 50, 150, 175, 200}


def test_cluster_is_the_half_half_pair(rig, outline):
    part = rig["parts"][0]
    (cluster,) = part["clusters"]
    assert cluster["name"] == "elbow"
    half = [i for i, w in enumerate(part["weights"]) if w == {"upper": 0.5, "lower": 0.5}]
    assert sorted(cluster["vertices"]) == half
    assert [outline[i].tolist() for i in cluster["vertices"]] == [[100, 10], [100, -10]]


def test_samples_come_from_the_ideal_bend(rig, outline):
    poses = rig["poses"]
    assert poses == {"bend45": {"lower": {"rotation": 45}}, "bend90": {"lower": {"rotation": 90}}}
    cluster = rig["parts"][0]["clusters"][0]["vertices"]
    (cs,) = rig["cluster_samples"]
    assert cs["pose"] == "bend90" and cs["part"] == "arm"
    assert sorted(int(k) for k in cs["positions"]) == sorted(cluster)
    assert sorted(s["pose"] for s in rig["psd_shapes"]) == ["bend45", "bend90"]
    for sample in [cs, *rig["psd_shapes"]]:
        angle = poses[sample["pose"]]["lower"]["rotation"]
        idx = [int(k) for k in sample["positions"]]
        got = np.array(list(sample["positions"].values()), dtype=float)
        assert np.allclose(got, mc.ideal_bend(outline[idx], angle), atol=1e-6, rtol=0)


def test_psd_uses_six_times_more_samples_than_ccm(rig, outline):
    weights = rig["parts"][0]["weights"]
    ccm = sum(len(s["positions"]) for s in rig["cluster_samples"])
    psd = sum(len(s["positions"]) for s in rig["psd_shapes"])
    assert (ccm, psd) == (2, 12)
    for shape in rig["psd_shapes"]:
        idx = [int(k) for k in shape["positions"]]
        assert all(len(weights[i]) == 2 for i in idx)  # mixed-weight vertices only
        # Three on each edge, nearest the joint.
        assert sorted(outline[idx, 1].tolist()) == [-10, -10, -10, 10, 10, 10]
        assert sorted(set(outline[idx, 0].tolist())) == [95, 100, 105]


@pytest.mark.parametrize("angle", [15.0, 45.0, 90.0, 120.0, 135.0, -90.0])
def test_ideal_bend_keeps_rigid_vertices_on_their_bones(rig, outline, angle):
    weights = rig["parts"][0]["weights"]
    ideal = mc.ideal_bend(outline, angle)
    for i, w in enumerate(weights):
        if w.get("upper", 0) >= 1 - 1e-9:
            np.testing.assert_allclose(ideal[i], outline[i], atol=1e-9)
        elif w.get("lower", 0) >= 1 - 1e-9:
            np.testing.assert_allclose(
                ideal[i], _rigid_lower(outline[i : i + 1], angle)[0], atol=1e-9
            )


def test_ideal_bend_at_zero_is_the_bind_outline(outline):
    assert np.array_equal(mc.ideal_bend(outline, 0.0), outline)


def test_ideal_bend_is_continuous_and_does_not_collapse(rig, outline):
    h = mc.HALF_WIDTH
    top, bottom = rig["parts"][0]["clusters"][0]["vertices"]
    for angle in (45.0, 90.0, 135.0):
        ideal = mc.ideal_bend(outline, angle)
        # Cross-sections keep their width: the inner side does not collapse.
        assert np.linalg.norm(ideal[top] - ideal[bottom]) >= 0.9 * 2 * h
        # The bent outline stays simple enough: consecutive vertices never coincide.
        edges = np.linalg.norm(np.diff(ideal, axis=0), axis=1)
        assert edges.min() > 0.1
    # Continuity across the fillet's tangent points, dense along both edges.
    xs = np.linspace(0, 200, 4001)
    for y in (h, -h):
        pts = np.stack([xs, np.full_like(xs, y)], axis=1)
        steps = np.linalg.norm(np.diff(mc.ideal_bend(pts, 90.0), axis=0), axis=1)
        assert steps.max() < 2 * (xs[1] - xs[0]) * (1 + h / mc.FILLET_RADIUS)


def test_ideal_bend_cluster_geometry_at_90():
    """At 90 deg with r = 2h = 20 the centreline midpoint of the fillet is at
    (80 + 20 cos 45, 20 - 20 sin 45) and the section is along the bisector."""
    got = mc.ideal_bend([[100, 10], [100, -10]], 90.0)
    c = 20 / math.sqrt(2)
    mid = np.array([80 + c, 20 - c])
    n = np.array([-1, 1]) / math.sqrt(2)
    np.testing.assert_allclose(got, [mid + 10 * n, mid - 10 * n], atol=1e-12)


def test_ideal_bend_mirror_symmetry(outline):
    flip = np.array([1.0, -1.0])
    np.testing.assert_allclose(
        mc.ideal_bend(outline, -60.0), mc.ideal_bend(outline * flip, 60.0) * flip, atol=1e-12
    )


def test_ideal_bend_rejects_straight_back():
    with pytest.raises(ValueError):
        mc.ideal_bend([[0, 0]], 180.0)


def _eval_rotation(keys: list[dict], t: float) -> float:
    """Minimal evaluator of the SPEC's keyed channel (linear and cubic-bezier)."""
    if t <= keys[0]["t"]:
        return keys[0]["value"]
    for k0, k1 in zip(keys, keys[1:], strict=False):
        if k0["t"] <= t <= k1["t"]:
            u = (t - k0["t"]) / (k1["t"] - k0["t"])
            curve = k0.get("curve", "linear")
            if curve != "linear":
                x1, y1, x2, y2 = curve
                lo, hi = 0.0, 1.0  # bisection for s with bx(s) = u
                for _ in range(200):
                    s = (lo + hi) / 2
                    bx = 3 * (1 - s) ** 2 * s * x1 + 3 * (1 - s) * s * s * x2 + s**3
                    lo, hi = (s, hi) if bx < u else (lo, s)
                s = (lo + hi) / 2
                u = 3 * (1 - s) ** 2 * s * y1 + 3 * (1 - s) * s * s * y2 + s**3
            return k0["value"] + u * (k1["value"] - k0["value"])
    return keys[-1]["value"]


def test_animation_hits_the_sample_poses_on_frames(anim):
    assert anim["format"] == "ccm-anim" and anim["version"] == 1 and anim["fps"] == 24
    keys = anim["tracks"]["lower"]["rotation"]
    assert [k["value"] for k in keys] == [0, 90, 135, 0]
    assert sum(1 for k in keys if "curve" in k) == 1
    frames = math.floor(anim["duration"] * anim["fps"] + 0.5) + 1
    values = [_eval_rotation(keys, n / anim["fps"]) for n in range(frames)]
    assert max(values) == 135 and values[0] == 0 and values[-1] == 0
    hits90 = [n for n, v in enumerate(values) if abs(v - 90) <= 1e-9]
    hits45 = [n for n, v in enumerate(values) if abs(v - 45) <= 1e-9]
    assert hits90 == [36, 64]
    assert hits45 == [18, 74]
