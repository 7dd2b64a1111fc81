"""DQS in 2D (SPEC §3): dual complex numbers blended in the pivot's hemisphere.
Properties from the math: rigid single-bone vertices, no collapse at a ½/½
joint where LBS shrinks by cos(θ/2), the rest pose reproduced, agreement with
full dual quaternions, and bones with scale or shear refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ccm_cli import formats, pipeline
from ccm_cli.cli import main
from ccm_cli.errors import InputError
from ccm_cli.methods import Chunk
from ccm_cli.methods.dqs import DQS
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

JOINT = np.array([100.0, 0.0])


def _rig(**bones_extra) -> dict:
    outline = [[0, 10], [50, 10], [100, 10], [150, 10], [200, 10],
               [200, -10], [150, -10], [100, -10], [50, -10], [0, -10]]  # fmt: skip
    weights = [{"upper": 1}, {"upper": 0.75, "lower": 0.25}, {"upper": 0.5, "lower": 0.5},
               {"upper": 0.25, "lower": 0.75}, {"lower": 1}, {"lower": 1},
               {"upper": 0.25, "lower": 0.75}, {"upper": 0.5, "lower": 0.5},
               {"upper": 0.75, "lower": 0.25}, {"upper": 1}]  # fmt: skip
    lower = {"name": "lower", "parent": "upper", "x": 100, "length": 100}
    lower.update(bones_extra)
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "strip",
        "bones": [{"name": "upper", "parent": None, "length": 100}, lower],
        "parts": [{"name": "arm", "outline": outline, "weights": weights}],
    }


def _data(rig: dict) -> RigData:
    return RigData.from_rig(formats.parse_rig(rig))


def _chunk(data: RigData, rotation=(), translation=(), scale=()) -> Chunk:
    """One frame per entry of the given per-frame (bone -> value) dicts."""
    frames = max(len(rotation), len(translation), len(scale), 1)
    poses = Poses.rest(frames, data.skeleton.n)
    for name, values in (("rotation", rotation), ("translation", translation), ("scale", scale)):
        for f, entry in enumerate(values):
            for bone, value in entry.items():
                getattr(poses, name)[f, data.bone_index[bone]] = value
    return Chunk(data, poses, np.arange(frames))


def _rotate(points, degrees, about=JOINT):
    t = math.radians(degrees)
    r = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return (np.asarray(points) - about) @ r.T + about


def test_rest_pose_reproduced():
    data = _data(_rig(rotation=30, y=5))
    chunk = _chunk(data)
    out = DQS(data, {}).evaluate(chunk)
    assert out.shape == (1, data.n, 2)
    np.testing.assert_allclose(out[0], data.rest, atol=1e-9)


def test_single_bone_vertices_move_rigidly():
    data = _data(_rig())
    angles = [0.0, 37.0, 90.0, 179.0, -120.0]
    chunk = _chunk(
        data,
        rotation=[{"upper": a / 3, "lower": a} for a in angles],
        translation=[{"upper": [a / 10, -a / 7]} for a in angles],
    )
    out = DQS(data, {}).evaluate(chunk)
    skin = chunk.skin
    for bone, vertices in (("upper", [0, 9]), ("lower", [4, 5])):
        j = data.bone_index[bone]
        v0 = data.rest[vertices]
        expected = np.einsum("fij,vj->fvi", skin[:, j, :2, :2], v0) + skin[:, j, None, :2, 2]
        np.testing.assert_allclose(out[:, vertices], expected, atol=1e-9)


@pytest.mark.parametrize("theta", [10.0, 45.0, 90.0, 135.0, 170.0, -100.0])
def test_half_half_keeps_distance_to_joint_where_lbs_collapses(theta):
    data = _data(_rig())
    chunk = _chunk(data, rotation=[{"lower": theta}])
    dqs = DQS(data, {}).evaluate(chunk)[0]
    lbs = chunk.lbs[0]
    for v in (2, 7):  # the (0.5, 0.5) vertices at the joint, 10 from it
        assert np.linalg.norm(dqs[v] - JOINT) == pytest.approx(10.0, abs=1e-9)
        assert np.linalg.norm(lbs[v] - JOINT) == pytest.approx(
            10.0 * math.cos(math.radians(theta) / 2), abs=1e-9
        )
        # Halfway: the rotation by θ/2 about the joint.
        np.testing.assert_allclose(dqs[v], _rotate(data.rest[v], theta / 2), atol=1e-9)


def test_hemisphere_takes_the_short_way():
    # Lower turned by 270 degrees is -90: blends turn the short way, by -45.
    data = _data(_rig())
    out = DQS(data, {}).evaluate(_chunk(data, rotation=[{"lower": 270.0}, {"lower": -90.0}]))
    np.testing.assert_allclose(out[0], out[1], atol=1e-9)
    np.testing.assert_allclose(out[0, 2], _rotate(data.rest[2], -45.0), atol=1e-9)


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])  # fmt: skip


def _reference_dqs(data: RigData, skin: np.ndarray) -> np.ndarray:
    """Full 3D dual quaternions (Kavan 2008), one vertex at a time."""
    out = np.zeros((data.n, 2))
    dq = []
    for m in skin:
        theta = math.atan2(m[1, 0], m[0, 0])
        real = np.array([math.cos(theta / 2), 0, 0, math.sin(theta / 2)])
        dual = 0.5 * _qmul(np.array([0, m[0, 2], m[1, 2], 0]), real)
        dq.append((real, dual))
    for v in range(data.n):
        w = data.weights[v]
        pivot = dq[int(np.argmax(w))][0]
        real, dual = np.zeros(4), np.zeros(4)
        for j, (r, d) in enumerate(dq):
            sign = 1.0 if np.dot(r, pivot) >= 0 else -1.0
            real += sign * w[j] * r
            dual += sign * w[j] * d
        norm = np.linalg.norm(real)
        real, dual = real / norm, dual / norm
        conj = real * np.array([1, -1, -1, -1])
        p = np.array([0, *data.rest[v], 0])
        moved = _qmul(_qmul(real, p), conj) + 2 * _qmul(dual, conj)
        out[v] = moved[1:3]
    return out


def test_matches_full_dual_quaternions():
    data = _data(_rig(rotation=20, y=3))
    rng = np.random.default_rng(7)
    rot = rng.uniform(-200, 200, size=(4, 2))
    trans = rng.uniform(-50, 50, size=(4, 2, 2))
    chunk = _chunk(
        data,
        rotation=[{"upper": r[0], "lower": r[1]} for r in rot],
        translation=[{"upper": t[0], "lower": t[1]} for t in trans],
    )
    out = DQS(data, {}).evaluate(chunk)
    for f in range(len(chunk)):
        np.testing.assert_allclose(out[f], _reference_dqs(data, chunk.skin[f]), atol=1e-9)


def test_scale_is_refused_naming_bone_and_frame():
    data = _data(_rig())
    chunk = _chunk(data, scale=[{}, {}, {"lower": [1.5, 1.0]}])
    with pytest.raises(InputError, match=r"frame 2: bone 'lower' has scale or shear"):
        DQS(data, {}).check(chunk)


def test_shear_from_a_non_uniformly_scaled_parent_is_refused():
    rig = _rig()
    rig["bones"][0]["scale"] = [2, 1]
    data = _data(rig)
    DQS(data, {}).check(_chunk(data))  # the bind pose itself is rigid
    with pytest.raises(InputError, match=r"frame 0: bone 'lower'"):
        DQS(data, {}).check(_chunk(data, rotation=[{"lower": 30.0}]))


def test_scale_on_a_bone_without_weight_is_fine():
    rig = _rig()
    rig["bones"].append({"name": "tip", "parent": "lower", "x": 100})
    data = _data(rig)
    DQS(data, {}).check(_chunk(data, scale=[{"tip": [3.0, 0.5]}]))


def test_uniform_bind_scale_with_rotation_is_rigid():
    rig = _rig()
    rig["bones"][0]["scale"] = [2, 2]
    data = _data(rig)
    DQS(data, {}).check(_chunk(data, rotation=[{"upper": 33.0, "lower": -71.0}]))


def test_evaluate_positions_through_the_registry():
    rig = formats.parse_rig(_rig())
    anim = formats.parse_anim(
        {"format": "ccm-anim", "version": 1, "fps": 2, "duration": 1.0,
         "tracks": {"lower": {"rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 90}]}}},
        rig=rig,
    )  # fmt: skip
    out = pipeline.evaluate_positions(rig, anim, "dqs")
    assert out.shape == (3, 10, 2)
    np.testing.assert_allclose(out[2, 2], _rotate([100, 10], 45.0), atol=1e-9)


def test_scale_refused_through_the_cli(tmp_path, capsys):
    rig_path, anim_path = tmp_path / "rig.json", tmp_path / "anim.json"
    rig_path.write_text(json.dumps(_rig()))
    anim = {"format": "ccm-anim", "version": 1, "fps": 4, "duration": 1.0,
            "tracks": {"lower": {"scale": [{"t": 0, "value": [1, 1]},
                                           {"t": 1, "value": [2, 1]}]}}}  # fmt: skip
    anim_path.write_text(json.dumps(anim))
    out = tmp_path / "out"
    for argv in (
        ["deform", str(rig_path), str(anim_path), "--method", "dqs", "-o", str(out)],
        ["compare", str(rig_path), str(anim_path), "--methods", "lbs,dqs", "-o", str(out)],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert "frame 1: bone 'lower' has scale or shear" in err
        assert "anim.json" in err
        assert not out.exists()
