"""The shipped sample samples/figure/: generated, not hand edited, a valid rig of
several parts whose samples come from the ideal bend, bend the way the
animation bends, and are reproduced by CCM at their poses; the animation lands
on every sample pose on a frame."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from ccm_cli import formats, pipeline
from ccm_cli.model import RigData

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "samples" / "make_figure.py"
SHIPPED = ROOT / "samples" / "figure"

LIMBS = {  # part -> (upper bone, lower bone, joint x in the limb frame, pose)
    "l_arm": ("l_upper_arm", "l_forearm", 40.0, "l_elbow90"),
    "r_arm": ("r_upper_arm", "r_forearm", 40.0, "r_elbow90"),
    "l_leg": ("l_thigh", "l_shin", 50.0, "l_knee60"),
    "r_leg": ("r_thigh", "r_shin", 50.0, "r_knee60"),
}
SAMPLE_FRAMES = {12: "r_elbow90", 60: "r_elbow90", 72: "l_elbow90", 84: "l_knee60", 90: "r_knee60"}


def _load_script():
    spec = importlib.util.spec_from_file_location("make_figure", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


mf = _load_script()


@pytest.fixture(scope="module")
def doc() -> dict:
    return json.loads((SHIPPED / "rig.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def rig():
    return formats.load_rig(SHIPPED / "rig.json")


@pytest.fixture(scope="module")
def anim(rig):
    return formats.load_anim(SHIPPED / "anim.json", rig=rig)


@pytest.fixture(scope="module")
def parts(doc) -> dict:
    """part name -> (flat offset of its first vertex, part dict)."""
    out, offset = {}, 0
    for part in doc["parts"]:
        out[part["name"]] = (offset, part)
        offset += len(part["outline"])
    return out


def _bind_world(doc: dict) -> dict[str, np.ndarray]:
    """Bind world matrices, computed here from the rig's local values."""
    bones = {b["name"]: b for b in doc["bones"]}
    world: dict[str, np.ndarray] = {}

    def get(name):
        if name not in world:
            b = bones[name]
            t = math.radians(b["rotation"])
            local = np.array(
                [[math.cos(t), -math.sin(t), b["x"]], [math.sin(t), math.cos(t), b["y"]], [0, 0, 1]]
            )
            world[name] = local if b["parent"] is None else get(b["parent"]) @ local
        return world[name]

    for name in bones:
        get(name)
    return world


def _apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ m[:2, :2].T + m[:2, 2]


def _one_frame(rig, pose_name: str, doc: dict):
    """A one-frame animation at a named pose."""
    tracks = {
        bone: {ch: [{"t": 0, "value": v}] for ch, v in channels.items()}
        for bone, channels in doc["poses"][pose_name].items()
    }
    data = {"format": "ccm-anim", "version": 1, "fps": 24, "duration": 0, "tracks": tracks}
    return formats.parse_anim(data, rig=rig)


# -- generated files -----------------------------------------------------------


@pytest.mark.parametrize("how", ["subprocess", "module"])
def test_shipped_files_match_a_fresh_generation(tmp_path, how):
    if how == "subprocess":
        subprocess.run(
            [sys.executable, str(SCRIPT), str(tmp_path)], check=True, capture_output=True
        )
    else:
        mf.write_sample(tmp_path)
    for name in ("rig.json", "anim.json"):
        assert (tmp_path / name).read_bytes() == (SHIPPED / name).read_bytes(), (
            f"samples/figure/{name} drifted; run python samples/make_figure.py"
        )


def test_generation_is_deterministic():
    assert mf.render() == mf.render()


# -- the rig ---------------------------------------------------------------------


def test_files_validate(rig, anim):
    assert rig.name == "figure"
    assert pipeline.frame_count(anim) == 97


def test_skeleton(doc):
    bones = {b["name"]: b for b in doc["bones"]}
    parents = {name: b["parent"] for name, b in bones.items()}
    assert parents == {
        "pelvis": None,
        "spine": "pelvis",
        "neck": "spine",
        "head": "neck",
        "l_upper_arm": "spine",
        "l_forearm": "l_upper_arm",
        "r_upper_arm": "spine",
        "r_forearm": "r_upper_arm",
        "l_thigh": "pelvis",
        "l_shin": "l_thigh",
        "r_thigh": "pelvis",
        "r_shin": "r_thigh",
    }
    assert all(b["length"] > 0 for b in bones.values())
    assert any(b["rotation"] != 0 for b in bones.values())
    world = _bind_world(doc)
    # Arms and legs hang straight down; the spine points up; l_ is on +x.
    for part, (upper, lower, joint, _pose) in LIMBS.items():
        for bone in (upper, lower):
            np.testing.assert_allclose(world[bone][:2, 0], [0, -1], atol=1e-12)
        side = 1 if part.startswith("l_") else -1
        assert np.sign(world[upper][0, 2]) == side
        np.testing.assert_allclose(
            world[lower][:2, 2], world[upper][:2, 2] + [0, -joint], atol=1e-12
        )
    np.testing.assert_allclose(world["spine"][:2, 0], [0, 1], atol=1e-12)
    # Shoulders above the hips, the head on top.
    assert world["l_upper_arm"][1, 2] > world["l_thigh"][1, 2]
    assert world["head"][1, 2] > world["l_upper_arm"][1, 2]


def test_parts_weights_and_clusters(doc, parts):
    assert [p["name"] for p in doc["parts"]] == [
        "l_leg",
        "r_leg",
        "torso",
        "head",
        "l_arm",
        "r_arm",
    ]
    sizes = {name: len(p["outline"]) for name, (_o, p) in parts.items()}
    assert all(20 <= sizes[name] <= 60 for name in LIMBS)
    assert 150 <= sum(sizes.values()) <= 400
    for name, (_o, part) in parts.items():
        ring = shapely.LinearRing(part["outline"])
        assert ring.is_simple, name
        assert not ring.is_ccw, name  # clockwise with y up, like the cylinder
        for w in part["weights"]:
            assert all(v > 0 for v in w.values())
            assert sum(w.values()) == 1.0  # exactly, in floating point
    assert {next(iter(w)) for w in parts["torso"][1]["weights"]} == {"spine"}
    assert {next(iter(w)) for w in parts["head"][1]["weights"]} == {"head"}
    for name, (upper, lower, _joint, _pose) in LIMBS.items():
        part = parts[name][1]
        weights = part["weights"]
        (cluster,) = part["clusters"]
        half = [i for i, w in enumerate(weights) if w == {upper: 0.5, lower: 0.5}]
        assert sorted(cluster["vertices"]) == half and len(half) == 2
        rigid_upper = sum(1 for w in weights if w == {upper: 1})
        rigid_lower = sum(1 for w in weights if w == {lower: 1})
        mixed = sum(1 for w in weights if len(w) == 2)
        assert rigid_upper >= 6 and rigid_lower >= 6 and mixed >= 18


def test_poses_name_one_joint_each(doc):
    assert doc["poses"] == {
        "r_elbow90": {"r_forearm": {"rotation": -90}},
        "l_elbow90": {"l_forearm": {"rotation": 90}},
        "l_knee60": {"l_shin": {"rotation": 60}},
        "r_knee60": {"r_shin": {"rotation": -60}},
    }
    for field, count in (("cluster_samples", 2), ("psd_shapes", 6)):
        samples = doc[field]
        assert sorted((s["part"], s["pose"]) for s in samples) == sorted(
            (part, pose) for part, (*_, pose) in LIMBS.items()
        )
        assert all(len(s["positions"]) == count for s in samples)


def test_psd_shapes_are_the_mixed_vertices_nearest_the_joint(doc, parts):
    clusters = {s["part"]: s["positions"] for s in doc["cluster_samples"]}
    for shape in doc["psd_shapes"]:
        part = parts[shape["part"]][1]
        idx = sorted(int(k) for k in shape["positions"])
        a, b = part["clusters"][0]["vertices"]
        assert idx == sorted([a - 1, a, a + 1, b - 1, b, b + 1])
        assert all(len(part["weights"][i]) == 2 for i in idx)
        for k, pos in clusters[shape["part"]].items():
            assert shape["positions"][k] == pos  # the same targets for both methods


# -- the samples -------------------------------------------------------------------


@pytest.mark.parametrize("field", ["cluster_samples", "psd_shapes"])
def test_samples_come_from_the_ideal_bend(doc, parts, field):
    world = _bind_world(doc)
    for sample in doc[field]:
        upper, lower, joint, pose = LIMBS[sample["part"]]
        assert sample["pose"] == pose
        angle = doc["poses"][pose][lower]["rotation"]
        outline = np.array(parts[sample["part"]][1]["outline"], dtype=float)
        idx = [int(k) for k in sample["positions"]]
        frame = world[upper]
        local = _apply(np.linalg.inv(frame), outline[idx])
        radius = 10.0 if "arm" in sample["part"] else 12.0
        ideal = _apply(frame, mf.ideal_bend(local, angle, joint_x=joint, radius=radius))
        got = np.array(list(sample["positions"].values()), dtype=float)
        np.testing.assert_allclose(got, ideal, atol=1e-6, rtol=0)


@pytest.mark.parametrize("part_name", sorted(LIMBS))
def test_ideal_bend_bends_the_way_the_pose_bends(rig, doc, parts, part_name):
    """At the limb's pose, the ideal bend of the whole outline puts every rigid
    vertex where its bone (LBS) puts it: the bend's sign matches the bone's."""
    upper, lower, joint, pose = LIMBS[part_name]
    offset, part = parts[part_name]
    outline = np.array(part["outline"], dtype=float)
    frame = _bind_world(doc)[upper]
    angle = doc["poses"][pose][lower]["rotation"]
    radius = 10.0 if "arm" in part_name else 12.0
    local = _apply(np.linalg.inv(frame), outline)
    ideal = _apply(frame, mf.ideal_bend(local, angle, joint_x=joint, radius=radius))
    (lbs,) = pipeline.evaluate_positions(rig, _one_frame(rig, pose, doc), "lbs", frames=[0])
    lbs = lbs[offset : offset + len(outline)]
    rigid = [i for i, w in enumerate(part["weights"]) if len(w) == 1]
    np.testing.assert_allclose(ideal[rigid], lbs[rigid], atol=1e-6)
    assert shapely.LinearRing(ideal).is_simple
    # The ideal keeps the joint's width; LBS shrinks it (by cos(angle/2)).
    a, b = part["clusters"][0]["vertices"]
    width = np.linalg.norm(outline[a] - outline[b])
    assert np.linalg.norm(ideal[a] - ideal[b]) == pytest.approx(width, abs=1e-9)
    assert np.linalg.norm(lbs[a] - lbs[b]) < width * math.cos(math.radians(angle / 2)) + 1e-9


# -- ccm on the sample -----------------------------------------------------------


def test_ccm_rest_pose_is_the_bind_outline(rig, anim):
    data = RigData.from_rig(rig)
    got = pipeline.evaluate_positions(data, anim, "ccm", frames=[0, 96])
    for frame in got:
        np.testing.assert_allclose(frame, data.rest, atol=1e-9, rtol=0)


@pytest.mark.parametrize("pose", ["r_elbow90", "l_elbow90", "l_knee60", "r_knee60"])
def test_ccm_reproduces_each_cluster_sample_at_its_pose(rig, doc, parts, pose):
    one = _one_frame(rig, pose, doc)
    (ccm,) = pipeline.evaluate_positions(rig, one, "ccm", frames=[0])
    (psd,) = pipeline.evaluate_positions(rig, one, "psd", frames=[0])
    for field, got in (("cluster_samples", ccm), ("psd_shapes", psd)):
        (sample,) = [s for s in doc[field] if s["pose"] == pose]
        offset, part = parts[sample["part"]]
        for k, target in sample["positions"].items():
            np.testing.assert_allclose(got[offset + int(k)], target, atol=1e-9, rtol=0)
    for name, (offset, part) in parts.items():
        ring = ccm[offset : offset + len(part["outline"])]
        assert shapely.LinearRing(ring).is_simple, name


def test_ccm_keeps_every_outline_simple_through_the_animation(rig, anim, parts):
    positions = pipeline.evaluate_positions(rig, anim, "ccm")
    assert positions.shape == (97, sum(len(p["outline"]) for _o, p in parts.values()), 2)
    for name, (offset, part) in parts.items():
        rings = shapely.linearrings(positions[:, offset : offset + len(part["outline"])])
        assert shapely.is_simple(rings).all(), name


# -- the animation ------------------------------------------------------------------


def test_animation_lands_on_the_sample_poses(rig, anim):
    data = RigData.from_rig(rig)
    animator = pipeline.Animator(data, anim)
    frames = np.arange(animator.count)
    poses = animator.poses(frames)

    def at(k: int, target) -> bool:
        return bool(
            np.all(np.abs(poses.rotation[k] - target.rotation[0]) <= 1e-9)
            and np.all(np.abs(poses.translation[k] - target.translation[0]) <= 1e-9)
            and np.all(np.abs(poses.scale[k] - target.scale[0]) <= 1e-9)
        )

    hits = {int(k): name for k in frames for name, p in data.poses.items() if at(k, p)}
    assert hits == SAMPLE_FRAMES == mf.SAMPLE_FRAMES
    rest = [
        int(k) for k in frames if not poses.rotation[k].any() and not poses.translation[k].any()
    ]
    assert rest[0] == 0 and rest[-1] == 96
    # The waving elbow bends past its sample angle; the knees bend on both sides.
    b = data.bone_index
    assert poses.rotation[:, b["r_forearm"]].min() == pytest.approx(-130)
    assert poses.rotation[:, b["r_upper_arm"]].min() == pytest.approx(-100)
    assert poses.rotation[:, b["l_shin"]].max() == pytest.approx(60)
    assert poses.rotation[:, b["r_shin"]].min() == pytest.approx(-60)
    doc = json.loads((SHIPPED / "anim.json").read_text(encoding="utf-8"))
    curves = [k for tr in doc["tracks"].values() for keys in tr.values() for k in keys]
    assert any(isinstance(k.get("curve"), list) for k in curves)
    assert any("curve" not in k for k in curves)
