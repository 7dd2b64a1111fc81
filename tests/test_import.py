"""`ccm import`: glTF 2.0 and Godot 4 scenes to ccm rigs and animations.

The central property: ccm's LBS of the imported rig and animation equals the
source engine's own skinning, computed here from the source file directly
(glTF: ``inverse(meshGlobal) · jointGlobal · inverseBindMatrix``; Godot:
``pose · inverse(rest)`` in skeleton space, y mirrored), independently of the
importer's conversions.
"""

from __future__ import annotations

import base64
import json
import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA, realdata

from ccm_cli.cli import cli
from ccm_cli.errors import InputError
from ccm_cli.importers import FormatError, import_file, write_result
from ccm_cli.importers.tscn import Ctor, parse

SIMPLESKIN = REALDATA / "gltf-simpleskin" / "SimpleSkin.gltf"
GBOT = REALDATA / "godot-gbot" / "player.tscn"
DATA = Path(__file__).resolve().parent / "data" / "import"

# Missing real files skip a test only outside CI (`conftest.realdata`).
needs_simpleskin = pytest.mark.skipif(
    not SIMPLESKIN.exists() and not os.environ.get("CI"),
    reason=f"real glTF sample not present ({SIMPLESKIN})",
)
needs_gbot = pytest.mark.skipif(
    not GBOT.exists() and not os.environ.get("CI"),
    reason=f"real Godot sample not present ({GBOT})",
)


# ---------------------------------------------------------------------------
# ccm's side: LBS of a rig dict and an anim dict (SPEC §2-4), and the pipeline.


def _ease(x1, y1, x2, y2, x):
    lo, hi = 0.0, 1.0
    for _ in range(80):
        s = 0.5 * (lo + hi)
        xs = 3 * (1 - s) ** 2 * s * x1 + 3 * (1 - s) * s * s * x2 + s**3
        lo, hi = (s, hi) if xs < x else (lo, s)
    s = 0.5 * (lo + hi)
    return 3 * (1 - s) ** 2 * s * y1 + 3 * (1 - s) * s * s * y2 + s**3


def sample_keys(keys, t):
    vals = [np.atleast_1d(np.asarray(k["value"], dtype=float)) for k in keys]
    if t <= keys[0]["t"]:
        return vals[0]
    if t >= keys[-1]["t"]:
        return vals[-1]
    i = max(i for i, k in enumerate(keys) if k["t"] <= t)
    u = (t - keys[i]["t"]) / (keys[i + 1]["t"] - keys[i]["t"])
    curve = keys[i].get("curve", "linear")
    if curve == "step":
        return vals[i]
    if curve != "linear":
        u = _ease(*curve, u)
    return vals[i] + u * (vals[i + 1] - vals[i])


def trs2(x, y, rot, sx, sy):
    c, s = math.cos(math.radians(rot)), math.sin(math.radians(rot))
    return np.array([[c * sx, -s * sy, x], [s * sx, c * sy, y], [0, 0, 1.0]])


def ccm_worlds(rig, offsets):
    bones = {b["name"]: b for b in rig["bones"]}
    out = {}

    def world(name):
        if name not in out:
            b = bones[name]
            o = offsets.get(name, {})
            dx, dy = o.get("translation", (0, 0))
            sx, sy = o.get("scale", (1, 1))
            bs = b.get("scale", [1, 1])
            local = trs2(
                b.get("x", 0) + dx,
                b.get("y", 0) + dy,
                b.get("rotation", 0) + o.get("rotation", 0),
                bs[0] * sx,
                bs[1] * sy,
            )
            out[name] = local if b.get("parent") is None else world(b["parent"]) @ local
        return out[name]

    for name in bones:
        world(name)
    return out


def ccm_lbs(rig, anim, t):
    offsets = {}
    for bone, track in anim["tracks"].items():
        o = {}
        for ch, keys in track.items():
            v = sample_keys(keys, t)
            o[ch] = float(v[0]) if ch == "rotation" else tuple(v)
        offsets[bone] = o
    bind = ccm_worlds(rig, {})
    pose = ccm_worlds(rig, offsets)
    out = []
    for part in rig["parts"]:
        verts = part["outline"] + part.get("interior", [])
        weights = part["weights"] + part.get("interior_weights", [])
        for v, w in zip(verts, weights, strict=True):
            m = sum(wj * pose[j] @ np.linalg.inv(bind[j]) for j, wj in w.items())
            out.append((m @ [v[0], v[1], 1.0])[:2])
    return np.array(out)


def bind_vertices(rig):
    return np.array([v for p in rig["parts"] for v in p["outline"] + p.get("interior", [])])


def rig_size(rig):
    v = bind_vertices(rig)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def pipeline_lbs(rig, anim):
    """ccm's own engine, when it is there: all frames, (F, n, 2)."""
    try:
        from ccm_cli.formats import parse_anim, parse_rig
        from ccm_cli.pipeline import evaluate_positions
    except ImportError:
        return None
    r = parse_rig(rig)
    return evaluate_positions(r, parse_anim(anim, rig=r), spec="lbs")


def match(ccm_bind, ref_bind, size):
    """Index into ``ref_bind`` of each ccm vertex, by bind position."""
    d = np.linalg.norm(ccm_bind[:, None, :] - ref_bind[None, :, :], axis=2)
    idx = d.argmin(axis=1)
    assert d[np.arange(len(idx)), idx].max() < 1e-9 * size
    return idx


def frame_times(anim):
    n = math.floor(anim["duration"] * anim["fps"] + 0.5) + 1
    return np.arange(n) / anim["fps"]


def check_against(rig, anim, ref_at, ref_bind, *, times=None):
    """Max distance between ccm's LBS and the reference at ``times`` (default:
    every frame), relative to the rig's size; checks the pipeline too."""
    size = rig_size(rig)
    idx = match(bind_vertices(rig), ref_bind, size)
    times = frame_times(anim) if times is None else times
    worst = 0.0
    for t in times:
        ref = ref_at(t)[idx]
        assert np.all(np.isfinite(ref))
        worst = max(worst, float(np.abs(ccm_lbs(rig, anim, t) - ref).max()) / size)
    engine = pipeline_lbs(rig, anim)
    if engine is not None:
        for f, t in enumerate(frame_times(anim)):
            ref = ref_at(t)[idx]
            worst = max(worst, float(np.abs(engine[f] - ref).max()) / size)
    return worst


# ---------------------------------------------------------------------------
# glTF's side, from the file: accessors, node TRS, samplers, skinning.


def gltf_load(path):
    raw = Path(path).read_bytes()
    bin_chunk = None
    if raw[:4] == b"glTF":
        n = struct.unpack_from("<I", raw, 12)[0]
        doc = json.loads(raw[20 : 20 + n])
        bin_chunk = raw[28 + n : 28 + n + struct.unpack_from("<I", raw, 20 + n)[0]]
    else:
        doc = json.loads(raw)
    bufs = []
    for b in doc["buffers"]:
        uri = b.get("uri")
        bufs.append(bin_chunk if uri is None else base64.b64decode(uri.split(",", 1)[1]))
    return doc, bufs


def gltf_accessor(doc, bufs, i):
    a = doc["accessors"][i]
    v = doc["bufferViews"][a["bufferView"]]
    dt = {5126: "<f4", 5123: "<u2", 5121: "u1", 5125: "<u4"}[a["componentType"]]
    nc = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a["type"]]
    size = np.dtype(dt).itemsize
    stride = v.get("byteStride", size * nc)
    base = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    data = bufs[v["buffer"]]
    out = np.array(
        [np.frombuffer(data, dt, nc, base + k * stride).astype(float) for k in range(a["count"])]
    )
    return out


def quat(q):
    x, y, z, w = np.asarray(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def gltf_sample(interp, times, out, t, path):
    vals = out[1::3] if interp == "CUBICSPLINE" else out
    if t <= times[0]:
        return vals[0]
    if t >= times[-1]:
        return vals[-1]
    i = int(np.searchsorted(times, t, side="right") - 1)
    td = times[i + 1] - times[i]
    u = (t - times[i]) / td
    if interp == "STEP":
        return vals[i]
    if interp == "CUBICSPLINE":
        p = (
            (2 * u**3 - 3 * u**2 + 1) * vals[i]
            + td * (u**3 - 2 * u**2 + u) * out[3 * i + 2]
            + (-2 * u**3 + 3 * u**2) * vals[i + 1]
            + td * (u**3 - u**2) * out[3 * i + 3]
        )
        return p / np.linalg.norm(p) if path == "rotation" else p
    if path == "rotation":
        # The spec's keys are unit quaternions; SimpleSkin's are 2e-4 off, so
        # normalize them first, as engines do.
        a, b = vals[i] / np.linalg.norm(vals[i]), vals[i + 1] / np.linalg.norm(vals[i + 1])
        if np.dot(a, b) < 0:
            b = -b
        th = math.acos(min(1.0, float(np.dot(a, b))))
        if th < 1e-12:
            return a
        return (math.sin((1 - u) * th) * a + math.sin(u * th) * b) / math.sin(th)
    return vals[i] + u * (vals[i + 1] - vals[i])


def gltf_skinning(path, anim_index=0):
    """(bind positions (n, 3), function t -> skinned positions (n, 3)), mesh space."""
    doc, bufs = gltf_load(path)
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    mesh_node = next(i for i, n in enumerate(nodes) if "skin" in n)
    skin = doc["skins"][nodes[mesh_node]["skin"]]
    ibm = gltf_accessor(doc, bufs, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    prim = doc["meshes"][nodes[mesh_node]["mesh"]]["primitives"][0]
    pos = gltf_accessor(doc, bufs, prim["attributes"]["POSITION"])
    joints = gltf_accessor(doc, bufs, prim["attributes"]["JOINTS_0"]).astype(int)
    weights = gltf_accessor(doc, bufs, prim["attributes"]["WEIGHTS_0"])
    weights = weights / weights.sum(axis=1, keepdims=True)
    anim = doc.get("animations", [{}])[anim_index] if doc.get("animations") else {}

    def local(i, t):
        n = nodes[i]
        tr = np.array(n.get("translation", [0, 0, 0]), float)
        rq = np.array(n.get("rotation", [0, 0, 0, 1]), float)
        sc = np.array(n.get("scale", [1, 1, 1]), float)
        for ch in anim.get("channels", []):
            if ch["target"]["node"] == i:
                s = anim["samplers"][ch["sampler"]]
                times = gltf_accessor(doc, bufs, s["input"])[:, 0]
                out = gltf_accessor(doc, bufs, s["output"])
                v = gltf_sample(
                    s.get("interpolation", "LINEAR"), times, out, t, ch["target"]["path"]
                )
                if ch["target"]["path"] == "translation":
                    tr = v
                elif ch["target"]["path"] == "rotation":
                    rq = v
                else:
                    sc = v
        m = np.eye(4)
        m[:3, :3] = quat(rq) * sc
        m[:3, 3] = tr
        return m

    def glob(i, t):
        m = local(i, t)
        while i in parent:
            i = parent[i]
            m = local(i, t) @ m
        return m

    def at(t):
        mesh_inv = np.linalg.inv(glob(mesh_node, t))
        jm = [mesh_inv @ glob(j, t) @ ibm[k] for k, j in enumerate(skin["joints"])]
        hom = np.column_stack([pos, np.ones(len(pos))])
        out = np.zeros((len(pos), 4))
        for c in range(4):
            out += weights[:, c : c + 1] * np.einsum(
                "nij,nj->ni", np.array([jm[j] for j in joints[:, c]]), hom
            )
        return out[:, :3]

    return pos, at


# ---------------------------------------------------------------------------
# A tiny glTF the tests write: 2 joints, a planar 3x5 grid (so it has interior
# vertices), a moved mesh node, LINEAR + STEP + CUBICSPLINE samplers.


def _zquat(deg):
    h = math.radians(deg) / 2
    return [0.0, 0.0, math.sin(h), math.cos(h)]


def tiny_gltf(*, nonplanar=False) -> tuple[dict, bytes]:
    xs, ys = [-0.5, 0.0, 0.5], [0.0, 0.5, 1.0, 1.5, 2.0]
    pos = [[x, y, 0.0] for y in ys for x in xs]
    if nonplanar:
        pos[7][2] = 0.3
    tris = []
    for r in range(4):
        for c in range(2):
            a, b, d, e = 3 * r + c, 3 * r + c + 1, 3 * (r + 1) + c, 3 * (r + 1) + c + 1
            tris += [a, b, e, a, e, d]
    joints, weights = [], []
    for _, y, _ in pos:
        w1 = min(max((y - 0.5) / 1.0, 0.0), 1.0)
        joints.append([0, 1, 0, 0])
        weights.append([1 - w1, w1, 0, 0])
    # Joint rest: joint0 rotated 30 deg at (0, 0); joint1 at (0, 1) in joint0,
    # scaled 1.25. Mesh node translated by (3, 0, 0): IBMs as an exporter writes
    # them, inverse(inverse(meshGlobal) · jointGlobal).
    mesh_g = np.eye(4)
    mesh_g[0, 3] = 3.0
    j0 = np.eye(4)
    j0[:3, :3] = quat(_zquat(30))
    j1 = np.eye(4)
    j1[:3, :3] = np.eye(3) * 1.25
    j1[1, 3] = 1.0
    # Joints are children of the scene root here, the mesh node separate.
    ibm0 = np.linalg.inv(np.linalg.inv(mesh_g) @ j0)
    ibm1 = np.linalg.inv(np.linalg.inv(mesh_g) @ j0 @ j1)
    t_lin = [0.0, 0.5, 1.0]
    r_lin = [_zquat(0), _zquat(170), _zquat(-170)]  # short way: +20 deg, not -340
    t_step = [0.0, 0.5]
    tr_step = [[0, 0, 0], [0.2, 0.1, 0]]
    t_cub = [0.0, 1.0]
    # scale: tangents proportional to the change (exact Bezier); translation not.
    sc_cub = [
        [0, 0, 0],
        [1.25, 1.25, 1.25],
        [1.0, 1.0, 1.0],
        [0.5, 0.5, 0.5],
        [1.5, 1.5, 1.25],
        [0, 0, 0],
    ]
    tr_cub = [[0, 0, 0], [0, 1, 0], [1.0, 0, 0], [0.0, 2.0, 0], [0, 1, 0], [0, 0, 0]]
    r_cub = [[0, 0, 0, 0], _zquat(30), [0, 0, 0.2, 0], [0, 0, 0.3, 0], _zquat(75), [0, 0, 0, 0]]
    chunks = [
        ("<u2", tris, "SCALAR", 5123),
        ("<f4", pos, "VEC3", 5126),
        ("<u2", joints, "VEC4", 5123),
        ("<f4", weights, "VEC4", 5126),
        ("<f4", [ibm0.T.ravel(), ibm1.T.ravel()], "MAT4", 5126),
        ("<f4", t_lin, "SCALAR", 5126),
        ("<f4", r_lin, "VEC4", 5126),
        ("<f4", t_step, "SCALAR", 5126),
        ("<f4", tr_step, "VEC3", 5126),
        ("<f4", t_cub, "SCALAR", 5126),
        ("<f4", sc_cub, "VEC3", 5126),
        ("<f4", tr_cub, "VEC3", 5126),
        ("<f4", r_cub, "VEC4", 5126),
    ]
    blob, views, accessors = b"", [], []
    for dt, data, typ, ctype in chunks:
        arr = np.asarray(data, dtype=dt)
        raw = arr.tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw)})
        count = arr.shape[0] if arr.ndim > 1 or typ == "SCALAR" else 1
        accessors.append(
            {"bufferView": len(views) - 1, "componentType": ctype, "count": count, "type": typ}
        )
        blob += raw + b"\0" * (-len(raw) % 4)
    accessors[5]["max"], accessors[5]["min"] = [1.0], [0.0]
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": [
            {"name": "root", "rotation": _zquat(30), "children": [1]},
            {"name": "tip", "translation": [0, 1, 0], "scale": [1.25, 1.25, 1.25]},
            {"name": "body", "mesh": 0, "skin": 0, "translation": [3, 0, 0]},
        ],
        "meshes": [
            {
                "name": "grid",
                "primitives": [
                    {"attributes": {"POSITION": 1, "JOINTS_0": 2, "WEIGHTS_0": 3}, "indices": 0}
                ],
            }
        ],
        "skins": [{"joints": [0, 1], "inverseBindMatrices": 4}],
        "animations": [
            {
                "name": "bend",
                "samplers": [
                    {"input": 5, "output": 6, "interpolation": "LINEAR"},
                    {"input": 7, "output": 8, "interpolation": "STEP"},
                    {"input": 9, "output": 10, "interpolation": "CUBICSPLINE"},
                    {"input": 9, "output": 11, "interpolation": "CUBICSPLINE"},
                    {"input": 9, "output": 12, "interpolation": "CUBICSPLINE"},
                ],
                "channels": [
                    {"sampler": 0, "target": {"node": 1, "path": "rotation"}},
                    {"sampler": 1, "target": {"node": 0, "path": "translation"}},
                    {"sampler": 2, "target": {"node": 1, "path": "scale"}},
                    {"sampler": 3, "target": {"node": 1, "path": "translation"}},
                    {"sampler": 4, "target": {"node": 0, "path": "rotation"}},
                ],
            },
            {
                "name": "still",
                "samplers": [{"input": 7, "output": 8, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 2, "path": "translation"}}],
            },
        ],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    return doc, blob


def write_gltf(path: Path, **kw) -> Path:
    doc, blob = tiny_gltf(**kw)
    doc["buffers"][0]["uri"] = (
        "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    )
    path.write_text(json.dumps(doc))
    return path


def write_glb(path: Path) -> Path:
    doc, blob = tiny_gltf()
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text
    body += struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path


def _plane(pos3):
    return pos3[:, :2]  # the tiny meshes and SimpleSkin lie in z = 0, facing +z


# ---------------------------------------------------------------------------
# glTF tests.


@needs_simpleskin
def test_simpleskin_lbs_equals_gltf_skinning():
    result = import_file(SIMPLESKIN)
    ((stem, anim),) = result.animations.items()
    pos, at = gltf_skinning(SIMPLESKIN)
    keys = np.arange(12) * 0.5
    err = check_against(result.rig, anim, lambda t: _plane(at(t)), _plane(pos), times=keys)
    assert err < 1e-6, err
    assert check_against(result.rig, anim, lambda t: _plane(at(t)), _plane(pos)) < 1e-6
    assert abs(np.abs(at(1.0)[:, 2]).max()) < 1e-12  # stays in its plane
    assert result.warnings == []


@pytest.mark.parametrize("kind", ["gltf", "glb"])
def test_tiny_gltf_lbs_equals_gltf_skinning(tmp_path, kind):
    path = write_gltf(tmp_path / "tiny.gltf") if kind == "gltf" else write_glb(tmp_path / "t.glb")
    result = import_file(path)
    anim = result.animations["bend"]
    pos, at = gltf_skinning(path)
    err = check_against(result.rig, anim, lambda t: _plane(at(t)), _plane(pos))
    assert err < 1e-6, err
    part = result.rig["parts"][0]
    assert len(part["outline"]) == 12 and len(part["interior"]) == 3
    assert len(part["triangles"]) == 16
    tip = anim["tracks"]["tip"]
    rot = [k["value"] for k in tip["rotation"]]
    assert rot == pytest.approx([0, 170, 190], abs=1e-5)  # unwrapped the short way, as slerp
    assert tip["scale"][0]["curve"][0] == pytest.approx(1 / 3)  # exact Bezier
    assert anim["tracks"]["root"]["translation"][0]["curve"] == "step"
    assert any("resampled" in w for w in result.warnings)
    assert any("not joints of the skin ignored: body" in w for w in result.warnings)


def test_tiny_gltf_bind_reproduces_inverse_bind_matrices(tmp_path):
    path = write_gltf(tmp_path / "tiny.gltf")
    rig = import_file(path).rig
    doc, bufs = gltf_load(path)
    ibm = gltf_accessor(doc, bufs, 4).reshape(-1, 4, 4).transpose(0, 2, 1)
    worlds = ccm_worlds(rig, {})
    for k, name in enumerate(["root", "tip"]):
        bind = np.linalg.inv(ibm[k])
        expect = np.array([[*bind[0, [0, 1, 3]]], [*bind[1, [0, 1, 3]]], [0, 0, 1]])
        assert np.abs(worlds[name] - expect).max() < 1e-6


def test_import_command_writes_valid_files(tmp_path):
    src = write_gltf(tmp_path / "tiny.gltf")
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["import", str(src), "-o", str(out)])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["tiny.bend.anim.json", "tiny.rig.json", "tiny.still.anim.json"]
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    res = CliRunner().invoke(cli, ["import", str(src), "-o", str(out), "--animation", "bend"])
    assert res.exit_code == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first  # deterministic
    from ccm_cli.formats import load_anim, load_rig

    rig = load_rig(out / "tiny.rig.json")
    load_anim(out / "tiny.bend.anim.json", rig=rig)


def test_fps_option_and_one_animation(tmp_path):
    result = import_file(write_gltf(tmp_path / "tiny.gltf"), animation="bend", fps=30)
    assert list(result.animations) == ["bend"] and result.animations["bend"]["fps"] == 30
    with pytest.raises(Exception, match="no animation named 'nope'"):
        import_file(tmp_path / "tiny.gltf", animation="nope")


def test_non_planar_gltf_is_refused(tmp_path):
    path = write_gltf(tmp_path / "bent.gltf", nonplanar=True)
    with pytest.raises(InputError, match=r"bent\.gltf.*mesh 'grid' is not planar"):
        import_file(path)


def test_missing_skin_and_bad_json(tmp_path):
    doc, blob = tiny_gltf()
    del doc["nodes"][2]["skin"]
    doc["buffers"][0]["uri"] = (
        "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    )
    p = tmp_path / "noskin.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="no skin"):
        import_file(p)
    bad = tmp_path / "bad.gltf"
    bad.write_text("{ not json")
    with pytest.raises(InputError, match=r"bad\.gltf: not valid glTF JSON"):
        import_file(bad)


def test_not_a_known_file_exits_2_with_one_line(tmp_path):
    src = tmp_path / "notes.txt"
    src.write_text("hello")
    from ccm_cli.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["import", str(src), "-o", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert not (tmp_path / "o").exists()


def test_not_a_known_file_stderr_is_one_line(tmp_path, capsys):
    src = tmp_path / "x.tscn"
    src.write_text('[gd_resource type="Animation"]\n')
    from ccm_cli.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["import", str(src)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "x.tscn" in err[0]


def _import_cli(src, out, capsys):
    """Exit status and stderr lines of ``ccm import SRC -o OUT``."""
    from ccm_cli.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["import", str(src), "-o", str(out)])
    return exc.value.code, capsys.readouterr().err.splitlines()


SUPPORTED = (
    "glTF 2.0 JSON (.gltf), glTF 2.0 binary (.glb), Godot text scene (.tscn), "
    "DragonBones JSON (_ske.json)"
)


@pytest.mark.parametrize("content", ['{"name": "not a rig"}', "[1, 2]", "hello", ""])
def test_unknown_file_lists_the_formats(tmp_path, capsys, content):
    src = tmp_path / "notes.json"
    src.write_text(content)
    with pytest.raises(FormatError, match=r"notes\.json: unknown file format; ccm imports "):
        import_file(src)
    status, err = _import_cli(src, tmp_path / "o", capsys)
    assert status == 2 and err == [f"ccm: {src}: unknown file format; ccm imports {SUPPORTED}"]
    assert not (tmp_path / "o").exists()


def _spine():
    return {"skeleton": {"spine": "4.1.17"}, "bones": [{"name": "root"}], "slots": []}


@pytest.mark.parametrize("filename", ["hero.json", "hero.gltf"])
def test_recognised_but_unsupported_formats_are_refused_by_name(tmp_path, capsys, filename):
    src = tmp_path / filename
    src.write_text(json.dumps(_spine()))
    status, err = _import_cli(src, tmp_path / "o", capsys)
    assert status == 2
    assert err == [f"ccm: {src}: Spine JSON is not supported yet; ccm imports {SUPPORTED}"]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("filename", ["hero.json", "hero.gltf"])
def test_dragonbones_is_told_by_its_content(tmp_path, filename):
    src = tmp_path / filename
    src.write_text(json.dumps({"frameRate": 24, "version": "5.5", "armature": [{"name": "a"}]}))
    with pytest.raises(InputError, match=r"armature\[0\]\.bone: the armature has no bones"):
        import_file(src)


def test_detection_is_by_content_not_extension(tmp_path):
    gltf = write_gltf(tmp_path / "tiny.gltf")
    glb = write_glb(tmp_path / "tiny.glb")
    for src, renamed in ((gltf, "scene.json"), (glb, "scene.bin"), (TINY_TSCN, "scene.txt")):
        expect = import_file(src)
        target = tmp_path / renamed
        target.write_bytes(src.read_bytes())
        got = import_file(target)
        assert got.rig["parts"] == expect.rig["parts"]
        assert got.animations == expect.animations


def test_unrecognised_content_goes_to_the_importer_its_extension_names(tmp_path):
    for name, message in [
        ("a.gltf", r"a\.gltf: not valid glTF JSON"),
        ("b.glb", r"b\.glb: not a \.glb file"),
        ("c.tscn", r"c\.tscn: not a Godot text scene"),
    ]:
        (tmp_path / name).write_text("[nonsense")
        with pytest.raises(InputError, match=message):
            import_file(tmp_path / name)


def test_every_registered_importer_has_a_name_extensions_and_a_detector():
    from ccm_cli.importers import IMPORTERS, Importer, importers

    assert len(importers()) == len(IMPORTERS)
    for imp in importers():
        assert isinstance(imp, Importer) and imp.name and callable(imp.detect)
        assert imp.extensions and all(
            e.endswith((".gltf", ".glb", ".tscn", ".json")) and e == e.lower()
            for e in imp.extensions
        )
    assert [imp.name for imp in importers() if imp.load is None] == ["Spine JSON"]


def test_write_refuses_to_overwrite_source(tmp_path):
    src = write_gltf(tmp_path / "tiny.gltf")
    result = import_file(src)
    result.name = "tiny"
    target = tmp_path / "tiny.rig.json"
    target.write_text("x")
    with pytest.raises(Exception, match="overwrite"):
        write_result(result, tmp_path, source=target)
    assert target.read_text() == "x"


# ---------------------------------------------------------------------------
# Godot's side, from the parsed scene: Skeleton2D skinning and value tracks.


def _v2(c, default=(0.0, 0.0)):
    return default if c is None else (float(c.args[0]), float(c.args[1]))


def godot_xform(props):
    px, py = _v2(props.get("position"))
    r = float(props.get("rotation", 0.0))
    sx, sy = _v2(props.get("scale"), (1.0, 1.0))
    return np.array(
        [
            [math.cos(r) * sx, -math.sin(r) * sy, px],
            [math.sin(r) * sx, math.cos(r) * sy, py],
            [0, 0, 1],
        ]
    )


def godot_skinning(path, anim_name):
    """(bind positions (n, 2) mirrored, t -> skinned positions (n, 2) mirrored)
    over all skinned Polygon2D vertices, in scene order."""
    secs = parse(Path(path).read_text(), file=str(path))
    nodes, order = {}, []
    for s in secs:
        if s.tag == "node":
            p = s.attrs.get("parent")
            key = s.attrs["name"] if p == "." else (None if p is None else f"{p}/{s.attrs['name']}")
            nodes[key] = s
            order.append(key)
    sub = {s.attrs.get("id"): s for s in secs if s.tag == "sub_resource"}
    skel = next(k for k in order if nodes[k].attrs["type"] == "Skeleton2D")
    bones = [k for k in order if nodes[k].attrs["type"] == "Bone2D"]
    lib = next(s for s in secs if s.attrs.get("type") == "AnimationLibrary")
    anim = sub[lib.props["_data"][anim_name].args[0]].props
    length = float(anim.get("length", 1.0))
    tracks = {}
    i = 0
    while f"tracks/{i}/path" in anim:
        tp = anim[f"tracks/{i}/path"].args[0]
        if ":" not in tp:
            i += 1
            continue
        node, prop = tp.split(":")
        keys = anim[f"tracks/{i}/keys"]
        tracks[(node, prop)] = ([float(x) for x in keys["times"].args], keys["values"])
        i += 1

    def track_value(times, values, t):
        vals = [np.array(_v2(v)) if isinstance(v, Ctor) else float(v) for v in values]
        tt = list(times)
        # loop wrap: interpolate across the seam
        if t < tt[0]:
            gap = length - tt[-1] + tt[0]
            return vals[-1] + (t + length - tt[-1]) / gap * (vals[0] - vals[-1])
        if t > tt[-1]:
            gap = length - tt[-1] + tt[0]
            return vals[-1] + (t - tt[-1]) / gap * (vals[0] - vals[-1])
        return (
            np.interp(t, tt, vals)
            if not isinstance(vals[0], np.ndarray)
            else np.array([np.interp(t, tt, [v[c] for v in vals]) for c in range(2)])
        )

    def pose_local(b, t):
        props = dict(nodes[b].props)
        for (node, prop), (times, values) in tracks.items():
            if node == b:
                v = track_value(times, values, t)
                if prop == "rotation_degrees":
                    props["rotation"] = math.radians(v)
                elif prop == "rotation":
                    props["rotation"] = v
                else:
                    props[prop] = Ctor("Vector2", tuple(v))
        return godot_xform(props)

    def rest_local(b):
        a = [float(x) for x in nodes[b].props["rest"].args]
        return np.array([[a[0], a[2], a[4]], [a[1], a[3], a[5]], [0, 0, 1]])

    def accum(b, fn):
        m = fn(b)
        p = b.rsplit("/", 1)[0]
        return m if p == skel else accum(p, fn) @ m

    polys = [k for k in order if nodes[k].attrs["type"] == "Polygon2D"]
    verts, weights = [], []
    for k in polys:
        props = nodes[k].props
        pts = np.array(props["polygon"].args, float).reshape(-1, 2) + _v2(props.get("offset"))
        # polygon and skeleton are both children of Sprite2D (no transform between).
        m = godot_xform(props)
        pts = (m @ np.column_stack([pts, np.ones(len(pts))]).T).T[:, :2]
        bw = props["bones"]
        wmat = np.zeros((len(pts), len(bones)))
        for e in range(0, len(bw), 2):
            full = f"{skel}/{bw[e]}"
            if full in bones:
                wmat[:, bones.index(full)] = np.array(bw[e + 1].args, float)
        for j in range(len(pts)):
            top = np.argsort(-wmat[j], kind="stable")[:4]
            w = np.zeros(len(bones))
            w[top] = wmat[j, top]
            weights.append(w / w.sum())
        verts.append(pts)
    verts = np.concatenate(verts)
    weights = np.array(weights)
    rest_inv = [np.linalg.inv(accum(b, rest_local)) for b in bones]
    mirror = np.array([1.0, -1.0])

    def at(t):
        mats = [accum(b, lambda x: pose_local(x, t)) @ rest_inv[i] for i, b in enumerate(bones)]
        hom = np.column_stack([verts, np.ones(len(verts))])
        out = sum(weights[:, i : i + 1] * (mats[i] @ hom.T).T for i in range(len(bones)))
        return out[:, :2] * mirror

    return verts * mirror, at


@needs_gbot
def test_gbot_walk_lbs_equals_godot_skinning():
    result = import_file(GBOT, animation="walk")
    anim = result.animations["walk"]
    assert anim["fps"] == 30 and anim["duration"] == 2.4
    bind, at = godot_skinning(GBOT, "walk")
    times = np.linspace(0, 2.4, 37)
    err = check_against(result.rig, anim, at, bind, times=times)
    assert err < 1e-6, err
    assert "mirrored" in result.rig["note"]


@needs_gbot
def test_gbot_every_animation_is_valid(tmp_path):
    result = import_file(GBOT)
    assert sorted(result.animations) == sorted(
        ["fall", "fly", "idle", "jump", "land", "land_hard", "run", "walk"]
    )
    assert result.animations["land_hard"]["fps"] == 20  # its step of 0.05 s
    written = write_result(result, tmp_path, source=GBOT)
    assert len(written) == 9
    for name, anim in result.animations.items():  # loops whose keys start late wrap
        bind, at = godot_skinning(GBOT, name)
        times = np.linspace(0, anim["duration"], 13)
        assert check_against(result.rig, anim, at, bind, times=times) < 1e-6, name


TINY_TSCN = DATA / "tiny.tscn"


def test_tiny_tscn_lbs_equals_godot_skinning():
    result = import_file(TINY_TSCN)
    anim = result.animations["wave"]
    bind, at = godot_skinning(TINY_TSCN, "wave")
    err = check_against(result.rig, anim, at, bind, times=np.linspace(0, 1, 11))
    assert err < 1e-6, err
    part = result.rig["parts"][0]
    assert len(part["outline"]) == 6 and len(part["interior"]) == 2
    # Untracked channel: the saved pose of "lower" (rotation 0.2 rad) vs its rest 0.
    lower = anim["tracks"]["lower"]
    assert lower["rotation"] == [{"t": 0.0, "value": pytest.approx(-math.degrees(0.2))}]
    assert any("method track" in w for w in result.warnings)
    assert any("modifications" in w for w in result.warnings)


def test_tscn_without_skeleton_is_refused(tmp_path):
    p = tmp_path / "empty.tscn"
    p.write_text('[gd_scene format=3]\n\n[node name="Root" type="Node2D"]\n')
    with pytest.raises(InputError, match=r"empty\.tscn: no Skeleton2D"):
        import_file(p)


@pytest.mark.parametrize(
    "source, animation",
    [
        ("gltf-simpleskin/SimpleSkin.gltf", "SimpleSkin.animation0.anim.json"),
        ("godot-gbot/player.tscn", "player.walk.anim.json"),
    ],
)
def test_compare_runs_on_the_real_imports(tmp_path, source, animation):
    path = realdata(source)
    imported = tmp_path / "imported"
    runner = CliRunner()
    result = runner.invoke(cli, ["import", str(path), "-o", str(imported)])
    assert result.exit_code == 0, result.output
    (rig,) = imported.glob("*.rig.json")
    out = tmp_path / "cmp"
    args = ["compare", str(rig), str(imported / animation), "-o", str(out)]
    args += ["--methods", "lbs,psd,ccm,dqs", "--format", "csv", "--size", "64", "--frames", ":12"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    (metrics,) = out.glob("metrics_*-00012.csv")  # a shard's metrics
    rows = metrics.read_text().splitlines()
    assert len(rows) == 1 + 12 * 4
    for method in ("lbs", "psd", "ccm", "dqs"):
        assert len(list((out / method).glob("frame_*.csv"))) == 12
    assert len(list((out / "compare").glob("frame_*.png"))) == 12


# ---------------------------------------------------------------------------
# The same gBot in other save versions: Godot 4.0 (NodePath bone paths,
# ``anims/NAME``, ``loop = true``) and Godot 3 (Pool*Array values).

GBOT_40 = REALDATA / "godot-gbot-4.0" / "player.tscn"
GBOT_3 = REALDATA / "godot-gbot-3.x" / "player.tscn"
GBOT_ANIMATIONS = ["fall", "fly", "idle", "jump", "land", "land_hard", "run", "walk"]


def real_sample(path: Path) -> Path:
    """A real sample: skipped when absent outside CI, a failure in CI."""
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"real sample missing in CI: {path}")
        pytest.skip(f"real sample not present ({path})")
    return path


def _frames(result, name):
    return pipeline_lbs(result.rig, result.animations[name])


@pytest.mark.parametrize("other", [GBOT_40, GBOT_3], ids=["godot-4.0", "godot-3"])
def test_gbot_saved_by_other_versions_gives_the_same_frames(other):
    base = import_file(real_sample(GBOT))
    got = import_file(real_sample(other))
    assert sorted(got.animations) == GBOT_ANIMATIONS
    assert [p["name"] for p in got.rig["parts"]] == [p["name"] for p in base.rig["parts"]]
    # Every vertex is skinned: the NodePath("Hip") paths name the bones.
    assert all("static" not in w for p in got.rig["parts"] for w in p["weights"])
    for b, o in zip(base.rig["bones"], got.rig["bones"], strict=True):
        assert {k: v for k, v in b.items() if k != "length"} == {
            k: v for k, v in o.items() if k != "length"
        }
    for name in GBOT_ANIMATIONS:
        anim = got.animations[name]
        if name == "fall":
            # These saves keep Hip at y = -18.5221 (its rest: -11), and "fall"
            # leaves Hip's position alone (its track has no keys), so ccm keys
            # the saved position, 7.5221 up; the newer save has Hip at rest.
            hip = anim["tracks"]["Hip"]
            assert hip.pop("translation") == [{"t": 0.0, "value": [0.0, 7.5221]}]
            assert "translation" not in base.animations[name]["tracks"]["Hip"]
        assert anim == {**base.animations[name], "note": anim["note"]}, name
        assert np.max(np.abs(_frames(got, name) - _frames(base, name))) < 1e-9, name


def test_gbot_4_0_warns_of_what_it_drops():
    result = import_file(real_sample(GBOT_40))
    assert result.warnings == [
        "textures and UVs dropped (ccm fills parts with flat colours): 'RightArm', 'RightLeg', "
        "'Body', 'LeftLeg', 'Head', 'Chin', 'LeftArm'"
    ]
    assert "Godot 4 scene" in result.rig["note"] and "scene order" in result.rig["note"]
    assert "Godot 3 scene" in import_file(real_sample(GBOT_3)).rig["note"]


def _tiny_variant(tmp_path, old, new, name="variant.tscn"):
    text = TINY_TSCN.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def test_nodepath_bone_paths_are_read(tmp_path):
    src = _tiny_variant(tmp_path, 'bones = ["upper", ', 'bones = [NodePath("upper"), ')
    src.write_text(src.read_text().replace('"upper/lower", ', 'NodePath("upper/lower"), '))
    assert import_file(src).rig["parts"] == import_file(TINY_TSCN).rig["parts"]


def test_polygon_bound_to_no_bone_is_an_error(tmp_path):
    src = _tiny_variant(tmp_path, 'bones = ["upper", ', 'bones = ["Upper", ')
    src.write_text(src.read_text().replace('"upper/lower", ', '"Upper/lower", '))
    with pytest.raises(
        InputError,
        match=r"Polygon2D 'Strip' is skinned to the skeleton but none "
        r"of its 8 vertices has a bone weight \(its bone paths: 'Upper', "
        r"'Upper/lower'\)",
    ):
        import_file(src)


def test_draw_order_settings_and_names_with_newlines_are_warned_on_one_line(tmp_path):
    src = _tiny_variant(
        tmp_path,
        "internal_vertex_count = 2",
        "internal_vertex_count = 2\nz_index = 3\n\n"
        '[node name="a\\nb" type="Polygon2D" parent="Rig"]',
    )
    result = import_file(src)
    assert all("\n" not in w for w in result.warnings)
    assert "Polygon2D 'a\\nb' is not skinned to the skeleton; skipped" in result.warnings
    assert any(
        w.startswith("draw order settings (z_index") and "'Rig/Strip'" in w for w in result.warnings
    )


def test_godot3_cubic_tracks_are_refused(tmp_path):
    src = _tiny_variant(
        tmp_path, "[gd_scene load_steps=4 format=3", "[gd_scene load_steps=4 format=2"
    )
    text = src.read_text().replace("PackedFloat32Array", "PoolRealArray")
    src.write_text(text.replace("tracks/0/interp = 1", "tracks/0/interp = 2"))
    with pytest.raises(
        InputError,
        match=r"track 0 \('Rig/Skeleton2D/upper:rotation_degrees'\): "
        "Godot 3 cubic interpolation is not imported",
    ):
        import_file(src)
