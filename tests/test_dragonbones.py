"""`ccm import` of DragonBones 5.x JSON, checked against the runtime's math.

The reference here is written from the DragonBones runtime's semantics
(DragonBonesJS: ``Transform.toMatrix``, ``Bone._updateGlobalTransformMatrix``
with its inherit flags, ``IKConstraint._computeA/_computeB``, the tween
timelines and ``_samplingEasingCurve``, mesh skinning as
``Σ w bone · bonePose⁻¹ · slotPose · v``), independently of
`ccm_cli.importers.dbruntime`: it is evaluated in its own way (matrices,
recursion, ``atan2`` decompositions) and compared with what ``ccm deform
--method lbs`` writes in its vertex CSVs.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ccm_cli.cli import cli
from ccm_cli.errors import InputError, UsageError
from ccm_cli.importers import import_file

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "dragonbones"
REAL = ["Dragon_ske.json", "body_ske.json", "mecha_1406_ske.json"]
PI = math.pi


def real(name: str) -> Path:
    """A real sample: skipped when absent outside CI, a failure in CI."""
    path = REALDATA / name
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"real sample missing in CI: {path}")
        pytest.skip(f"real sample not present ({path})")
    return path


# ---------------------------------------------------------------------------
# The runtime, from its semantics (y down, radians, clockwise on screen).


def norm(a: float) -> float:
    """Into (-π, π], as ``Transform.normalizeRadian``."""
    a = math.fmod(a + PI, 2 * PI)
    return a - PI if a > 0 else a + PI


def xform(x, y, rot, skew, sx, sy) -> np.ndarray:
    """``Transform.toMatrix``: x axis at ``rot``, y axis at ``rot + skew`` + 90°."""
    return np.array(
        [
            [math.cos(rot) * sx, -math.sin(rot + skew) * sy, x],
            [math.sin(rot) * sx, math.cos(rot + skew) * sy, y],
            [0.0, 0.0, 1.0],
        ]
    )


def decompose(m):
    """``Transform.fromMatrix`` for positive scales (the samples have no others)."""
    rot = math.atan2(m[1, 0], m[0, 0])
    return {
        "x": m[0, 2],
        "y": m[1, 2],
        "rot": rot,
        "skew": math.atan2(-m[0, 1], m[1, 1]) - rot,
        "sx": math.hypot(m[0, 0], m[1, 0]),
        "sy": math.hypot(m[0, 1], m[1, 1]),
    }


def parse_xf(t):
    rot = norm(t.get("skY", 0.0) * PI / 180)
    return {
        "x": t.get("x", 0.0),
        "y": t.get("y", 0.0),
        "rot": rot,
        "skew": norm(t.get("skX", 0.0) * PI / 180) - rot,
        "sx": t.get("scX", 1.0),
        "sy": t.get("scY", 1.0),
    }


def curve_samples(curve, n):
    """The runtime's ``n`` samples of a ``curve`` (end points implied), rounded
    to 1/10000 as its frame array stores them."""
    out = []
    pts = [0.0, 0.0, *curve, 1.0, 1.0]
    for i in range(n):
        t = (i + 1) / (n + 1)
        seg = 0
        while seg + 1 < (len(pts) - 2) // 6 and pts[6 * seg + 6] < t:
            seg += 1
        x1, y1, x2, y2, x3, y3, x4, y4 = pts[6 * seg : 6 * seg + 8]
        lo, hi, y = 0.0, 1.0, 0.0
        while hi - lo > 0.0001:
            s = (lo + hi) / 2
            u = 1 - s
            x = u**3 * x1 + 3 * s * u * u * x2 + 3 * u * s * s * x3 + s**3 * x4
            y = u**3 * y1 + 3 * s * u * u * y2 + 3 * u * s * s * y3 + s**3 * y4
            lo, hi = (s, hi) if t - x > 0 else (lo, s)
        out.append(math.floor(y * 10000 + 0.5) / 10000)
    return out


def ease(frame, frames, p):
    """Eased progress ``p`` of a key lasting ``frames`` frames."""
    if "curve" in frame:
        s = [0.0, *curve_samples(frame["curve"], frames + 1), 1.0]
        return float(np.interp(p, np.linspace(0, 1, len(s)), s))
    e = frame["tweenEasing"]
    if e == 0:
        return p
    if e < 0:
        return p + math.floor(-e * 100 + 0.5) / 100 * (p * p - p)
    if e <= 1:
        return p + math.floor(e * 100 + 0.5) / 100 * (1 - (1 - p) ** 2 - p)
    return p + math.floor(e * 100 - 100 + 0.5) / 100 * (0.5 * (1 - math.cos(p * PI)) - p)


class Timeline:
    """One bone channel: key frames at whole frames, values per key."""

    def __init__(self, frames, kind, total, loop):
        self.frames, self.kind, self.total, self.loop = frames, kind, total, loop
        self.starts, self.values = [], []
        start, prev, turns = 0, None, 0
        for i, f in enumerate(frames):
            if start > total:
                break
            if kind == "translateFrame":
                v = (f.get("x", 0.0), f.get("y", 0.0))
            elif kind == "scaleFrame":
                v = (f.get("x", 1.0), f.get("y", 1.0))
            else:
                r = f.get("rotate", 0.0) * PI / 180
                if prev is not None:
                    if turns == 0:
                        r = prev + norm(r - prev)
                    else:  # ``clockwise``: whole turns on the way there
                        if (r >= prev) if turns > 0 else (r <= prev):
                            turns -= 1 if turns > 0 else -1
                        r += 2 * PI * turns
                turns = f.get("clockwise", 0)
                prev = r
                v = (r,)
            self.starts.append(start)
            self.values.append(np.array(v))
            # A key reached at the last frame ends the walk; a zero-length
            # key before it still takes a frame of its own.
            start += max(f.get("duration", 1), 1) if i < len(frames) - 1 else 0

    def at(self, t, fps):
        pos = t * fps
        k = max(i for i, s in enumerate(self.starts) if s <= math.floor(pos + 1e-9))
        f, v = self.frames[k], self.values[k]
        last = k == len(self.starts) - 1
        if len(self.starts) == 1 or (last and not self.loop):
            return v
        end = self.total if last else self.starts[k + 1]
        if (f.get("tweenEasing") is None and "curve" not in f) or end <= self.starts[k]:
            return v
        nxt = self.values[0] if last else self.values[k + 1]
        diff = nxt - v
        if last and self.kind == "rotateFrame":
            diff = np.array([norm(d) for d in diff])
        p = (pos - self.starts[k]) / (end - self.starts[k])
        return v + diff * ease(f, end - self.starts[k], p)


class Reference:
    """An armature evaluated from the file, per the runtime's semantics."""

    def __init__(self, doc, name=None):
        arms = doc["armature"]
        self.arm = next(a for a in arms if name is None or a["name"] == name)
        self.fps = self.arm.get("frameRate", doc.get("frameRate", 24)) or 24
        self.bones = {b["name"]: b for b in self.arm["bone"]}
        self.order = [b["name"] for b in self.arm["bone"]]
        self.iks = self.arm.get("ik", [])

    def pose(self, anim=None, t=0.0):
        """World matrices (3, 3) of every bone at time ``t`` of ``anim``."""
        offsets = {}
        if anim is not None:
            total = anim.get("duration", 0)
            loop = anim.get("playTimes", 1) != 1
            for tl in anim.get("bone", []):
                o = offsets.setdefault(tl["name"], {})
                for kind in ("translateFrame", "rotateFrame", "scaleFrame"):
                    if tl.get(kind):
                        o[kind] = Timeline(tl[kind], kind, total, loop).at(t, self.fps)
        # An IK timeline: a key that tweens sets bendPositive and weight to
        # its own values (the values the runtime's tween starts from); any
        # other key leaves the last ones set, at first (false, 0).
        ik_state = {}
        for tl in (anim or {}).get("ik", []):
            frames, start, pos = tl.get("frame", []), 0, math.floor(t * self.fps + 1e-9)
            state = (False, 0.0)
            for i, f in enumerate(frames):
                if start > pos:
                    break
                last = i == len(frames) - 1
                tweens = f.get("tweenEasing") is not None and len(frames) > 1
                if tweens and not (last and anim.get("playTimes", 1) == 1):
                    weight = math.floor(f.get("weight", 1.0) * 100 + 0.5) / 100
                    state = (f.get("bendPositive", True), weight)
                start += max(f.get("duration", 1), 1)
            ik_state[tl["name"]] = state
        world, glob = {}, {}

        def plain(name):
            b = self.bones[name]
            g = parse_xf(b.get("transform", {}))
            o = offsets.get(name, {})
            if "translateFrame" in o:
                g["x"] += o["translateFrame"][0]
                g["y"] += o["translateFrame"][1]
            if "rotateFrame" in o:
                g["rot"] += o["rotateFrame"][0]
            if "scaleFrame" in o:
                g["sx"] *= o["scaleFrame"][0]
                g["sy"] *= o["scaleFrame"][1]
            parent = b.get("parent")
            if parent is None:
                return xform(**g), g
            pm, pg = get(parent), glob[parent]
            if b.get("inheritScale", True):
                if not b.get("inheritRotation", True):
                    g["rot"] -= pg["rot"]
                m = pm @ xform(**g)
                if not b.get("inheritTranslation", True):
                    m[0, 2], m[1, 2] = g["x"], g["y"]
                return m, decompose(m)
            if b.get("inheritTranslation", True):
                g["x"], g["y"] = (pm @ [g["x"], g["y"], 1.0])[:2]
            if b.get("inheritRotation", True):
                g["rot"] += pg["rot"]
            return xform(**g), g

        def get(name):
            if name not in world:
                for ik in self.iks:  # constraints rooted here wait for their targets
                    root = ik["bone"]
                    if ik.get("chain", 0) and self.bones[root].get("parent"):
                        root = self.bones[root]["parent"]
                    if root == name:
                        get(ik["target"])
                world[name], glob[name] = plain(name)
                for ik in self.iks:
                    solve(ik, name)
            return world[name]

        def solve(ik, name):
            bone = ik["bone"]
            bend, w = ik_state.get(
                ik["name"], (ik.get("bendPositive", True), ik.get("weight", 1.0))
            )
            chain = ik.get("chain", 0) and self.bones[bone].get("parent")
            root = self.bones[bone]["parent"] if chain else bone
            if root != name:
                return
            target = glob[ik["target"]]
            if not chain:  # turn the bone towards the target
                g = glob[bone]
                aim = math.atan2(target["y"] - g["y"], target["x"] - g["x"])
                g["rot"] += norm(aim - g["rot"]) * w
                world[bone] = xform(**g)
                return
            pg = glob[root]
            world[bone], glob[bone] = plain(bone)
            g, m = glob[bone], world[bone]
            p = np.array([pg["x"], pg["y"]])
            c = np.array([g["x"], g["y"]])
            tt = np.array([target["x"], target["y"]])
            l_bone = self.bones[bone].get("length", 0.0) * math.hypot(m[0, 0], m[1, 0])
            l_parent = np.linalg.norm(c - p)
            l_target = np.linalg.norm(tt - p)
            raw_a = math.atan2(*(c - p)[::-1])
            raw_child, raw_root = g["rot"], pg["rot"]
            if (
                l_bone + l_parent <= l_target
                or l_target + l_bone <= l_parent
                or l_target + l_parent <= l_bone
            ):
                a = math.atan2(*(tt - p)[::-1])
                if not l_bone + l_parent <= l_target and l_parent < l_bone:
                    a += PI
            else:  # the elbow on the circle, on the side bendPositive says
                cos_a = (l_parent**2 + l_target**2 - l_bone**2) / (2 * l_parent * l_target)
                side = 1.0 if bend else -1.0
                grand = self.bones[root].get("parent")
                if grand is not None and np.linalg.det(world[grand][:2, :2]) < 0:
                    side = -side
                a = math.atan2(*(tt - p)[::-1]) - side * math.acos(cos_a)
            d = norm(a - raw_a)
            pg["rot"] = raw_root + d * w
            world[root] = xform(**pg)
            cur = raw_a + d * w
            g["x"], g["y"] = p + l_parent * np.array([math.cos(cur), math.sin(cur)])
            aim = math.atan2(tt[1] - g["y"], tt[0] - g["x"])
            g["rot"] = pg["rot"] + raw_child - raw_root + norm(aim - d - raw_child) * w
            world[bone] = xform(**g)

        for name in self.order:
            get(name)
        return world

    def bind(self):
        """ccm's bind pose, as the importer documents it: the meshes'
        ``bonePose`` where given, else the setup pose relative to the parent."""
        setup = self.pose()
        poses = {}
        for slot in self.arm["skin"][0]["slot"]:
            for d in slot["display"]:
                bp = d.get("bonePose", [])
                for i in range(0, len(bp), 7):
                    a, b, c, dd, tx, ty = bp[i + 1 : i + 7]
                    poses[self.order[int(bp[i])]] = np.array([[a, c, tx], [b, dd, ty], [0, 0, 1]])
        out = {}

        def get(name):
            if name not in out:
                parent = self.bones[name].get("parent")
                if name in poses:
                    out[name] = poses[name]
                elif parent is None:
                    out[name] = setup[name]
                else:
                    out[name] = get(parent) @ np.linalg.inv(setup[parent]) @ setup[name]
            return out[name]

        for name in self.order:
            get(name)
        return out


def runtime_tracks(ref: Reference, rig: dict):
    """Per ccm vertex (CSV order), a function of the runtime's world matrices
    giving where the runtime draws it, ccm axes; and whether its weights sum
    to 1 in the file."""
    flip = np.array([1.0, -1.0])
    bind = ref.bind()
    displays = {s["name"]: s["display"][0] for s in ref.arm["skin"][0]["slot"] if s.get("display")}
    slot_bone = {s["name"]: s["parent"] for s in ref.arm["slot"]}
    size = rig_size(rig)
    out = []
    for part in rig["parts"]:
        verts = np.array(part["outline"] + part.get("interior", []))
        d = displays[part["name"]]
        bone = slot_bone[part["name"]]
        if d.get("type", "image") == "image":
            # Where the corners sit is not ccm's choice: the pivot (the
            # display's origin) is at (pivot x, y) of the image, its centre by
            # default (and for the default quads of images of unknown size).
            w, h = d.get("width", 0), d.get("height", 0)
            pv = d.get("pivot", {"x": 0.5, "y": 0.5})
            off = [(0.5 - pv["x"]) * w, (0.5 - pv["y"]) * h, 1.0] if w and h else [0, 0, 1.0]
            display = bind[bone] @ xform(**parse_xf(d.get("transform", {})))
            centre = (display @ off)[:2] * flip
            assert np.allclose(verts.mean(axis=0), centre, atol=1e-9 * size)
            for v in verts:
                local = np.linalg.inv(bind[bone]) @ [v[0], -v[1], 1.0]
                out.append((lambda w, b=bone, lo=local: (w[b] @ lo)[:2] * flip, True))
            continue
        n = len(d["vertices"]) // 2
        pts = np.array(d["vertices"], float).reshape(n, 2)
        if "weights" not in d:
            m = xform(**parse_xf(d.get("transform", {})))
            locals_ = [[(bone, 1.0, m @ [x, y, 1.0])] for x, y in pts]
        else:
            sp = d["slotPose"]
            slot_pose = np.array([[sp[0], sp[2], sp[4]], [sp[1], sp[3], sp[5]], [0, 0, 1]])
            bp, raw, i = d["bonePose"], d["weights"], 0
            poses = {}
            for k in range(0, len(bp), 7):
                a, b, c, dd, tx, ty = bp[k + 1 : k + 7]
                poses[int(bp[k])] = np.array([[a, c, tx], [b, dd, ty], [0, 0, 1]])
            locals_ = []
            for x, y in pts:
                count = int(raw[i])
                entry = []
                for j in range(count):
                    b, w = int(raw[i + 1 + 2 * j]), raw[i + 2 + 2 * j]
                    entry.append((ref.order[b], w, np.linalg.inv(poses[b]) @ slot_pose @ [x, y, 1]))
                locals_.append(entry)
                i += 1 + 2 * count
        bind_pts = np.array([sum(w * (bind[b] @ lo)[:2] for b, w, lo in e) for e in locals_]) * flip
        for v in verts:  # which mesh vertex is this ccm vertex: by bind position
            k = int(np.argmin(np.linalg.norm(bind_pts - v, axis=1)))
            assert np.linalg.norm(bind_pts[k] - v) < 1e-9 * size
            summed = abs(sum(w for _, w, _ in locals_[k]) - 1.0) <= 1e-6
            out.append(
                (
                    lambda wm, e=locals_[k]: sum(w * (wm[b] @ lo)[:2] for b, w, lo in e) * flip,
                    summed,
                )
            )
    return out


def rig_size(rig):
    v = np.array([p for part in rig["parts"] for p in part["outline"] + part.get("interior", [])])
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def read_csv(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        return np.array([[float(r["x"]), float(r["y"])] for r in csv.DictReader(f)])


def deform_lbs(rig_path: Path, anim_path: Path, out: Path) -> list[np.ndarray]:
    """``ccm deform --method lbs --format csv``: the frames' vertex arrays."""
    result = CliRunner().invoke(
        cli,
        ["deform", str(rig_path), str(anim_path), "-o", str(out), "--method", "lbs"]
        + ["--format", "csv"],
    )
    assert result.exit_code == 0, result.output
    return [read_csv(p) for p in sorted((out / "lbs").glob("frame_*.csv"))]


def compare_with_runtime(src: Path, tmp_path: Path, *, armature=None, animations=None):
    """Import ``src`` with the CLI, deform every (or the named) animation with
    LBS, and return the worst distances to the reference, relative to the rig's
    size: (at vertices whose file weights sum to 1, at the others)."""
    doc = json.loads(src.read_text())
    out = tmp_path / "imported"
    args = ["import", str(src), "-o", str(out)] + (["--armature", armature] if armature else [])
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    (rig_path,) = out.glob("*.rig.json")
    rig = json.loads(rig_path.read_text())
    ref = Reference(doc, armature)
    tracks = runtime_tracks(ref, rig)
    summed = np.array([s for _, s in tracks])
    size = rig_size(rig)
    worst = [0.0, 0.0]
    for anim in ref.arm.get("animation", []):
        if animations is not None and anim["name"] not in animations:
            continue
        anim_path = rig_path.with_name(
            f"{rig_path.name[: -len('.rig.json')]}.{anim['name']}.anim.json"
        )
        frames = deform_lbs(rig_path, anim_path, tmp_path / f"deform-{anim['name']}")
        assert len(frames) == anim.get("duration", 0) + 1
        for n, got in enumerate(frames):
            world = ref.pose(anim, min(n / ref.fps, anim["duration"] / ref.fps))
            want = np.array([f(world) for f, _ in tracks])
            err = np.linalg.norm(got - want, axis=1) / size
            worst[0] = max(worst[0], float(err[summed].max()))
            if (~summed).any():
                worst[1] = max(worst[1], float(err[~summed].max()))
    return worst


# ---------------------------------------------------------------------------
# The real files.


@pytest.mark.parametrize("name", REAL)
def test_real_file_lbs_equals_the_runtime(tmp_path, name):
    exact, rounded = compare_with_runtime(real(name), tmp_path)
    assert exact < 1e-6, exact
    # body_ske.json's mesh weights are written to 5 decimals and sum to
    # 0.99997..1; the runtime uses them as they are, ccm divides by the sum.
    assert rounded < 1e-5, rounded


def test_dragon_import_keeps_the_files_keys():
    result = import_file(real("Dragon_ske.json"))
    assert sorted(result.animations) == ["fall", "jump", "stand", "walk"]
    walk = result.animations["walk"]
    assert walk["fps"] == 24 and walk["duration"] == pytest.approx(20 / 24)
    rig = result.rig
    assert len(rig["bones"]) == 19 and len(rig["parts"]) == 18
    # No bone needs resolving: every track is the file's keys (linear, or
    # steps), not one key per frame.
    assert "Keyed per frame" not in walk["note"]
    doc = json.loads(real("Dragon_ske.json").read_text())
    (file_walk,) = [x for x in doc["armature"][0]["animation"] if x["name"] == "walk"]
    channel = {"translateFrame": "translation", "rotateFrame": "rotation"}
    for tl in file_walk["bone"]:
        for kind, ch in channel.items():
            keys = walk["tracks"].get(tl["name"], {}).get(ch, [])
            assert len(keys) <= len(tl.get(kind, [])), (tl["name"], ch)
    assert any("no size" in w and "Dragon_tex.json not found" in w for w in result.warnings)


def test_body_import_resolves_ik_and_inherit_flags_and_says_so():
    result = import_file(real("body_ske.json"))
    w = "\n".join(result.warnings)
    assert "IK constraints 'ik_foot_l', 'ik_foot_r', 'bone_ik', 'bone_ik1' resolved" in w
    assert "'foot_r', 'foot_l' (inheritRotation false)" in w
    assert "'hair0603' (inheritScale false)" in w
    assert "mesh deformation (ffd) timelines dropped" in w and "'happy'" in w
    assert "7 meshes lose their UVs" in w
    assert all("\n" not in line for line in result.warnings)
    meshes = [p for p in result.rig["parts"] if p.get("interior")]
    assert len(meshes) == 7
    assert sum(len(p["outline"]) + len(p.get("interior", [])) for p in meshes) == 330
    idle = result.animations["idle"]
    assert "calf_l" in idle["tracks"] and "Keyed per frame" in idle["note"]


def test_mecha_skew_is_exact_with_helper_bones():
    result = import_file(real("mecha_1406_ske.json"))
    names = [b["name"] for b in result.rig["bones"]]
    assert "chest.skew" in names
    helper = next(b for b in result.rig["bones"] if b["name"] == "chest.skew")
    assert helper["scale"][0] != pytest.approx(helper["scale"][1], abs=1e-6)
    assert next(b for b in result.rig["bones"] if b["name"] == "chest")["parent"] == "chest.skew"
    assert not any("differs from the DragonBones runtime" in w for w in result.warnings)


def test_png_frames_are_drawn(tmp_path):
    src = real("body_ske.json")
    runner = CliRunner()
    assert runner.invoke(cli, ["import", str(src), "-o", str(tmp_path / "i")]).exit_code == 0
    args = [
        "deform",
        str(tmp_path / "i" / "body.rig.json"),
        str(tmp_path / "i" / "body.idle.anim.json"),
    ]
    args += ["-o", str(tmp_path / "o"), "--method", "lbs", "--format", "png", "--frames", "0:2"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "o" / "lbs").glob("frame_*.png"))) == 2


# ---------------------------------------------------------------------------
# A small file of our own: what the real ones do not exercise.


def tiny_doc():
    """Three bones, an IK chain, every tween, a loop whose last key is early."""
    bones = [
        {"name": "root"},
        {
            "name": "upper",
            "parent": "root",
            "length": 100,
            "transform": {"x": 10, "y": -5, "skX": 30, "skY": 30},
        },
        {
            "name": "lower",
            "parent": "upper",
            "length": 80,
            "transform": {"x": 100, "skX": -40, "skY": -40, "scX": 1.2},
        },
        {
            "name": "hand",
            "parent": "lower",
            "inheritRotation": False,
            "inheritScale": False,
            "transform": {"x": 80, "skX": 10, "skY": 10},
        },
        {
            "name": "free",
            "parent": "upper",
            "inheritTranslation": False,
            "transform": {"x": 40, "y": 40, "skX": 5, "skY": -5},
        },
        {"name": "target", "parent": "root", "transform": {"x": 120, "y": 90}},
        {"name": "aim", "parent": "root", "length": 50, "transform": {"x": -60, "y": 20}},
    ]
    displays = [
        {
            "name": "u",
            "display": [{"name": "u", "width": 100, "height": 30, "transform": {"x": 50}}],
        },
        {"name": "l", "display": [{"name": "l", "transform": {"x": 40, "skX": 3, "skY": 3}}]},
        {
            "name": "h",
            "display": [{"name": "h", "width": 20, "height": 20, "pivot": {"x": 0.2, "y": 0.7}}],
        },
        {"name": "f", "display": [{"name": "f", "width": 10, "height": 16}]},
        {
            "name": "a",
            "display": [
                {
                    "name": "a",
                    "type": "mesh",
                    "vertices": [0, -5, 50, -5, 50, 5, 0, 5],
                    "triangles": [0, 1, 2, 0, 2, 3],
                }
            ],
        },
    ]
    slots = [
        {"name": s["name"], "parent": p}
        for s, p in zip(displays, ["upper", "lower", "hand", "free", "aim"], strict=True)
    ]
    anim = {
        "name": "move",
        "duration": 20,
        "playTimes": 0,
        "bone": [
            {
                "name": "target",
                "translateFrame": [
                    {"duration": 8, "tweenEasing": -0.5, "x": 0, "y": 0},
                    {"duration": 8, "tweenEasing": 0.7, "x": -60, "y": 20},
                    {"duration": 0, "tweenEasing": 0, "x": -20, "y": -30},
                ],
            },
            {
                "name": "root",
                "rotateFrame": [
                    {"duration": 10, "tweenEasing": 1.5, "rotate": 0, "clockwise": 1},
                    {"duration": 6, "curve": [0.3, 0, 0.6, 1], "rotate": 20},
                    {"duration": 4, "tweenEasing": 0, "rotate": 350},
                ],
            },
            {
                "name": "aim",
                "scaleFrame": [
                    {"duration": 5, "tweenEasing": 0, "x": 1, "y": 1},
                    {"duration": 15, "x": 1.5, "y": 0.8},
                ],
                "rotateFrame": [{"duration": 12, "tweenEasing": 0}, {"duration": 8, "rotate": -30}],
            },
            {
                "name": "free",
                "rotateFrame": [
                    {"duration": 20, "tweenEasing": 0, "rotate": 0},
                    {"duration": 0, "rotate": 90},
                ],
            },
        ],
        "ik": [
            {
                "name": "reach",
                "frame": [
                    {"duration": 8, "tweenEasing": 0},
                    {"duration": 6, "tweenEasing": 0, "weight": 0.5, "bendPositive": False},
                    {"duration": 6},
                ],
            }
        ],
        "slot": [{"name": "u", "displayFrame": [{"duration": 5}]}],
    }
    return {
        "frameRate": 24,
        "name": "tiny",
        "version": "5.5",
        "armature": [
            {
                "type": "Armature",
                "frameRate": 24,
                "name": "tiny",
                "bone": bones,
                "slot": slots,
                "ik": [
                    {
                        "name": "reach",
                        "bone": "lower",
                        "target": "target",
                        "chain": 1,
                        "bendPositive": False,
                    },
                    {"name": "look", "bone": "aim", "target": "target", "weight": 0.75},
                ],
                "skin": [{"slot": displays}],
                "animation": [anim],
            }
        ],
    }


def write(tmp_path, doc, name="tiny_ske.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_tiny_lbs_equals_the_runtime(tmp_path):
    exact, rounded = compare_with_runtime(write(tmp_path, tiny_doc()), tmp_path)
    assert exact < 1e-9, exact
    assert rounded == 0.0


def test_tiny_warnings_name_what_was_resolved_and_dropped(tmp_path):
    result = import_file(write(tmp_path, tiny_doc()))
    w = "\n".join(result.warnings)
    assert "IK constraints 'reach', 'look' resolved at import" in w
    assert "'hand' (inheritRotation/Scale false)" in w
    assert "'free' (inheritTranslation false)" in w
    assert (
        "slot display/colour timelines dropped (ccm animates bones only), in animations 'move'" in w
    )
    assert "1 image displays have no size" in w
    assert "ease-in-out keys resampled at 24 fps in animations 'move'" in w
    assert "IK timeline keys that do not tween" in w
    assert not any("differs from the DragonBones runtime" in x for x in result.warnings)
    # Keys the file's own: ease-in and ease-out as cubic Béziers, the curve as lines.
    target = result.animations["move"]["tracks"]["target"]["translation"]
    assert target[0]["curve"] == pytest.approx([1 / 3, (1 - 0.5) / 3, 2 / 3, (2 - 0.5) / 3])
    assert target[1]["curve"] == pytest.approx([1 / 3, (1 + 0.7) / 3, 2 / 3, (2 + 0.7) / 3])


def test_tiny_at_another_frame_rate(tmp_path):
    src = write(tmp_path, tiny_doc())
    result = import_file(src, fps=60)
    assert result.animations["move"]["fps"] == 60
    assert not any("differs from the DragonBones runtime" in w for w in result.warnings)


def test_atlas_beside_the_file_sizes_the_images(tmp_path):
    doc = tiny_doc()
    write(tmp_path, doc)
    atlas = {
        "SubTexture": [
            {
                "name": "l",
                "x": 0,
                "y": 0,
                "width": 30,
                "height": 12,
                "frameX": -2,
                "frameY": -1,
                "frameWidth": 34,
                "frameHeight": 14,
            }
        ]
    }
    (tmp_path / "tiny_tex.json").write_text(json.dumps(atlas))
    result = import_file(tmp_path / "tiny_ske.json")
    assert not any("no size" in w for w in result.warnings)
    part = next(p for p in result.rig["parts"] if p["name"] == "l")
    pts = np.array(part["outline"])
    sides = sorted(np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1))
    assert sides == pytest.approx([12 * 1.2 * 0 + 12, 12, 30, 30], rel=0.25)


def test_several_armatures_need_one_chosen(tmp_path, capsys):
    doc = tiny_doc()
    second = copy.deepcopy(doc["armature"][0])
    second["name"] = "other\nline"
    doc["armature"].append(second)
    src = write(tmp_path, doc)
    with pytest.raises(UsageError, match=r"2 armatures \('tiny', 'other\\nline'\); choose one"):
        import_file(src)
    assert import_file(src, armature="tiny").name == "tiny"
    with pytest.raises(UsageError, match="no armature named 'x'"):
        import_file(src, armature="x")
    from ccm_cli.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["import", str(src), "-o", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.splitlines()) == 1
    assert not (tmp_path / "o").exists()
    exact, _ = compare_with_runtime(src, tmp_path, armature="tiny")
    assert exact < 1e-9


def test_armature_option_is_refused_for_other_formats(tmp_path):
    tscn = Path(__file__).resolve().parent / "data" / "import" / "tiny.tscn"
    with pytest.raises(UsageError, match="--armature"):
        import_file(tscn, armature="a")


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: a.update(path=[{"name": "p"}]), r"path constraint 'p': ccm resolves IK"),
        (lambda a: a["bone"][1].update(type="surface"), r"bone\[1\]\.type: bone type 'surface'"),
        (lambda a: a["bone"][2].update(parent="nobody"), r"bone\[2\]\.parent: no bone named"),
        (lambda a: a["bone"][1]["transform"].update(skX="3"), r"transform\.skX: expected a number"),
        (
            lambda a: (
                a["bone"][0].update(parent="target", transform={})
                or a["bone"][5].update(parent="hand")
            ),
            "cycle",
        ),
        (
            lambda a: a["animation"][0]["bone"][0]["translateFrame"][0].update(
                curve=[0, 0, 0.5, 0.5, 1, 1, 1, 1]
            ),
            r"a curve of 8 numbers",
        ),
        (
            lambda a: a["animation"][0]["bone"].append({"name": "aim", "frame": [{"duration": 1}]}),
            r"whole-transform frames",
        ),
        (lambda a: a["ik"][0].update(chain=2), r"chain 2"),
    ],
)
def test_what_ccm_cannot_import_is_refused_with_its_place(tmp_path, change, message):
    doc = tiny_doc()
    change(doc["armature"][0])
    with pytest.raises(InputError, match=message):
        import_file(write(tmp_path, doc))


def test_old_versions_are_refused(tmp_path):
    doc = tiny_doc()
    doc["version"] = "4.5"
    with pytest.raises(InputError, match=r"version '4\.5': ccm reads 5\.x"):
        import_file(write(tmp_path, doc))
