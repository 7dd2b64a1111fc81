"""DragonBones 5.x JSON import (``*_ske.json``): one armature's bones, its
slots' image and mesh displays as parts, and its animations' bone timelines.

The runtime's arithmetic is `dbruntime` (DragonBonesJS, read closely): each
animation is evaluated there frame by frame, and the ccm rig is built so that
ccm's LBS (docs/method.md, ``Σ w_j W_j B_j⁻¹ v0``) reproduces the runtime's vertices.

- Frames. DragonBones' y axis points down and its rotations turn clockwise on
  screen; ccm's y points up, its rotations turn counter-clockwise. Every point
  is mirrored in y (``F = diag(1, -1)``), a matrix ``M`` becomes ``F M F``:
  rotations change sign, scales stay.
- Bind pose: where the meshes give ``bonePose`` (the matrices they were
  skinned at), those; every other bone sits on its parent's bind as the
  setup pose places it. Then ccm's ``W_j B_j⁻¹`` is the runtime's
  ``W_j bonePose_j⁻¹``, and a weighted vertex binds at ``slotPose v``, one
  point for all its bones: the runtime's skinning is ccm's LBS. An image's
  corners and an unweighted mesh's vertices are placed through the slot's
  bone and the display's transform. Each animation keys the setup pose where
  it differs from the bind pose.
- Bones. A bone whose runtime world matrix is its parent's times its local
  transform (inherit flags all true, no IK acting on it, no skew) keeps the
  file's keys (shifted from the setup to the bind values): ccm computes what
  the runtime does, between frames too. Every other bone (``inheritRotation``,
  ``inheritScale`` or ``inheritTranslation`` false, a bone IK turns, a skewed
  one) is *resolved*: its matrix relative to its parent is taken from the
  runtime's world matrices at every frame and written as keys. Where that
  matrix has skew at some frame (a bone that does not inherit scale under a
  parent that scales unevenly, a skewed transform), one ccm bone cannot carry
  it; the bone gets a helper parent ``NAME.skew`` and the matrix is split as
  ``T·R(γ)·D`` (the helper) times ``R(β)`` (the bone), which is exact.
- Keys. ``tweenEasing`` absent is a step, 0 linear; the runtime's quadratic
  ease-in and ease-out are cubic Béziers exactly (x1 = 1/3, x2 = 2/3); its
  ease-in-out (a cosine) is resampled at the animation's frame rate. A
  ``curve`` is what the runtime makes of it: ``frames + 1`` samples joined by
  lines, written as linear keys at their times (exact at every time).
  ``clockwise`` and the shortest-turn rule are applied as the runtime's parser
  does; a looping animation's last key tweens back to the first. A ccm
  animation is one pass: its last frame is the end of the pass, not the wrap
  to the first frame.
- Checked: after building the rig, every frame of every animation is drawn
  with ccm's own LBS (`ccm_cli.pipeline`) and compared with the runtime's
  vertices; a difference above `tol.DB_MATCH` of the rig's size is reported
  with its worst value and where it is. The one expected difference: files
  round weights (to 1e-5), the runtime uses them as they are, ccm divides
  them by their sum (docs/method.md).

Several armatures in one file: ``--armature NAME`` picks one; without it the
import is refused, naming them (one rig per import keeps file names and
animation names unambiguous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ccm_cli import tol, transforms
from ccm_cli.errors import InputError, UsageError, json_path
from ccm_cli.importers import Importer, ImportResult, key, select_animation
from ccm_cli.importers import dbruntime as db
from ccm_cli.importers.mesh import (
    check_frames,
    clean,
    file_stem,
    mesh_parts,
    normalize_weights,
    say,
    signed_area,
    unique_names,
    unwrap_degrees,
    wrap_degrees,
)
from ccm_cli.importers.source import Source, parse_json, read_relative, short

MIRROR = np.diag([1.0, -1.0, 1.0])


def detect(source: Source) -> bool:
    doc = source.json_object()
    return (
        doc is not None
        and isinstance(doc.get("armature"), list)
        and ("frameRate" in doc or "version" in doc)
    )


# -- reading the JSON, with paths in the errors ------------------------------


class _Reader:
    """Typed reads from the file's JSON, errors naming the JSON path."""

    def __init__(self, file: str):
        self.file = file

    def error(self, path, message: str) -> InputError:
        return InputError(message, file=self.file, path=json_path(path))

    def num(self, obj: dict, name: str, default: float, path) -> float:
        """A number (``null`` reads as the default, as the runtime does)."""
        value = obj.get(name)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error([*path, name], f"expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise self.error([*path, name], f"expected a finite number, got {value}")
        return float(value)

    def opt_num(self, obj: dict, name: str, path) -> float | None:
        return None if obj.get(name) is None else self.num(obj, name, 0.0, path)

    def flag(self, obj: dict, name: str, default: bool, path) -> bool:
        value = obj.get(name)
        if value is None:
            return default
        if isinstance(value, bool):
            return value
        if isinstance(value, int | float):
            return value != 0
        raise self.error([*path, name], f"expected true or false, got {type(value).__name__}")

    def text(self, obj: dict, name: str, default: str, path) -> str:
        value = obj.get(name)
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.error([*path, name], f"expected a string, got {type(value).__name__}")
        return value

    def items(self, obj: dict, name: str, path) -> list:
        value = obj.get(name)
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error([*path, name], f"expected an array, got {type(value).__name__}")
        return value

    def obj(self, value, path) -> dict:
        if not isinstance(value, dict):
            raise self.error(path, f"expected an object, got {type(value).__name__}")
        return value

    def numbers(self, obj: dict, name: str, path, *, required=True) -> list[float]:
        value = obj.get(name)
        if value is None and not required:
            return []
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise self.error([*path, name], "expected an array of numbers")
        return [float(v) for v in value]

    def transform(self, obj: dict, path) -> db.Transform:
        raw = obj.get("transform")
        if raw is None:
            return db.Transform()
        raw = self.obj(raw, [*path, "transform"])
        p = [*path, "transform"]
        return db.parse_transform(
            self.num(raw, "x", 0.0, p),
            self.num(raw, "y", 0.0, p),
            self.num(raw, "skX", 0.0, p),
            self.num(raw, "skY", 0.0, p),
            self.num(raw, "scX", 1.0, p),
            self.num(raw, "scY", 1.0, p),
        )


# -- the armature -------------------------------------------------------------


def _choose_armature(r: _Reader, doc: dict, wanted: str | None) -> tuple[int, dict]:
    arms = r.items(doc, "armature", [])
    if not arms:
        raise r.error(["armature"], "no armature in the file")
    names = [
        r.text(r.obj(a, ["armature", i]), "name", "", ["armature", i]) for i, a in enumerate(arms)
    ]
    known = ", ".join(say(n) for n in names)
    if wanted is not None:
        if wanted not in names:
            raise UsageError(f"{r.file}: no armature named {wanted!r} (the file has: {known})")
        i = names.index(wanted)
        return i, arms[i]
    if len(arms) > 1:
        raise UsageError(
            f"{r.file}: {len(arms)} armatures ({known}); choose one with --armature NAME"
        )
    return 0, arms[0]


@dataclass
class _Armature:
    """The armature as the runtime holds it, with the names ccm gives it."""

    name: str
    frame_rate: float
    skeleton: db.Skeleton
    names: list[str]  # ccm bone names, per runtime bone
    index: dict[str, int]  # file bone name -> index
    ik_index: dict[str, int]  # constraint name -> index
    path: list  # JSON path of the armature
    bone_pose: dict[int, np.ndarray] = field(default_factory=dict)  # meshes' bind matrices
    bind_world: np.ndarray | None = None  # (B, 3, 3) ccm's bind pose, ccm axes


def _armature(r: _Reader, doc: dict, ai: int, arm: dict) -> _Armature:
    path = ["armature", ai]
    kind = arm.get("type", "Armature")
    if kind not in ("Armature", 0):
        raise r.error([*path, "type"], f"armature type {kind!r}: ccm imports skeletal armatures")
    rate = r.num(arm, "frameRate", r.num(doc, "frameRate", 24.0, []), path)
    if rate <= 0:
        rate = 24.0  # the runtime's fallback for a frame rate of 0
    bones, index = [], {}
    raw_bones = r.items(arm, "bone", path)
    if not raw_bones:
        raise r.error([*path, "bone"], "the armature has no bones")
    for b, raw in enumerate(raw_bones):
        bp = [*path, "bone", b]
        raw = r.obj(raw, bp)
        if raw.get("type", "bone") not in ("bone", 0):
            raise r.error([*bp, "type"], f"bone type {raw['type']!r}: ccm imports plain bones only")
        name = r.text(raw, "name", "", bp)
        if name in index:
            raise r.error([*bp, "name"], f"bone name {say(name)} given twice")
        index[name] = b
        bones.append(
            db.Bone(
                name,
                None,
                r.transform(raw, bp),
                r.num(raw, "length", 0.0, bp),
                r.flag(raw, "inheritTranslation", True, bp),
                r.flag(raw, "inheritRotation", True, bp),
                r.flag(raw, "inheritScale", True, bp),
                r.flag(raw, "inheritReflection", True, bp),
            )
        )
    for b, raw in enumerate(raw_bones):
        parent = r.text(raw, "parent", "", [*path, "bone", b])
        if parent:
            if parent not in index:
                raise r.error([*path, "bone", b, "parent"], f"no bone named {say(parent)}")
            bones[b].parent = index[parent]
    _check_forest(r, bones, path)
    iks, ik_index = [], {}
    for c, raw in enumerate(r.items(arm, "ik", path)):
        cp = [*path, "ik", c]
        raw = r.obj(raw, cp)
        name = r.text(raw, "name", "", cp)
        bone_name, target = r.text(raw, "bone", "", cp), r.text(raw, "target", "", cp)
        for what, ref in (("bone", bone_name), ("target", target)):
            if ref not in index:
                raise r.error([*cp, what], f"IK constraint {say(name)}: no bone named {say(ref)}")
        b = index[bone_name]
        chain = r.num(raw, "chain", 0.0, cp)
        parent = bones[b].parent
        root, child = (parent, b) if chain > 0 and parent is not None else (b, None)
        if chain > 1:
            raise r.error(
                [*cp, "chain"],
                f"IK constraint {say(name)}: chain {chain:g}; the "
                "runtime solves chains of 1 or 2 bones",
            )
        ik_index[name] = len(iks)
        iks.append(
            db.IK(
                name,
                index[target],
                root,
                child,
                r.flag(raw, "bendPositive", True, cp),
                r.num(raw, "weight", 1.0, cp),
            )
        )
    for other in ("path", "pathConstraint", "transformConstraint", "physics"):
        for c, raw in enumerate(r.items(arm, other, path)):
            nm = raw.get("name", c) if isinstance(raw, dict) else c
            raise r.error(
                [*path, other, c],
                f"{other} constraint {say(nm)}: ccm resolves IK constraints only",
            )
    order = db.sort_bones(bones, iks)
    if order is None:
        raise r.error([*path, "ik"], "IK constraints whose targets depend on their own chains")
    names = unique_names([bone.name for bone in bones], "bone")
    return _Armature(
        r.text(arm, "name", "", path),
        rate,
        db.Skeleton(bones, iks, order),
        names,
        index,
        ik_index,
        path,
    )


def _check_forest(r: _Reader, bones: list[db.Bone], path) -> None:
    for b in range(len(bones)):
        seen, k = set(), b
        while k is not None:
            if k in seen:
                raise r.error([*path, "bone", b, "parent"], "the bone hierarchy has a cycle")
            seen.add(k)
            k = bones[k].parent


# -- the parts ----------------------------------------------------------------


@dataclass
class _Part:
    """One slot's display as a ccm part.

    Attributes
    ----------
    name : the slot's name
    outline, interior : vertex indices (into ``bones``/``weights``/``local``)
    triangles : (T, 3) int over outline then interior
    bones : (n, K) int, the runtime bones each vertex follows (-1 unused)
    weights : (n, K) float, the runtime's weights (not normalized)
    local : (n, K, 2) float, the vertex in each bone's frame (runtime axes)
    """

    name: str
    outline: list[int]
    interior: list[int]
    triangles: np.ndarray
    bones: np.ndarray
    weights: np.ndarray
    local: np.ndarray
    v0: np.ndarray = field(init=False)  # (n, 2) bind positions, ccm axes

    def runtime_positions(self, world: np.ndarray) -> np.ndarray:
        """Where the runtime draws the vertices, ccm axes: world (..., B, 3, 3)
        in runtime axes -> (..., n, 2)."""
        m = world[..., np.maximum(self.bones, 0), :, :]  # (..., n, K, 3, 3)
        p = np.einsum("...ij,...j->...i", m[..., :2, :2], self.local) + m[..., :2, 2]
        w = np.where(self.bones >= 0, self.weights, 0.0)
        out = np.einsum("...nk,...nki->...ni", w, p)
        return out * np.array([1.0, -1.0])


def _quad(w: float, h: float, px: float, py: float) -> np.ndarray:
    """An image's corners in its display frame (runtime axes): the pivot at
    the origin, ``px, py`` as pixels from the image's top left."""
    return np.array([[-px, -py], [w - px, -py], [w - px, h - py], [-px, h - py]])


def _parts(r: _Reader, arm: dict, a: _Armature, setup: db.Pose, source: Source, warnings) -> list:
    path = a.path
    skins = r.items(arm, "skin", path)
    # The runtime's default skin: the one named "default", else the first.
    skin_index = None
    for s, raw in enumerate(skins):
        sp = [*path, "skin", s]
        nm = r.text(r.obj(raw, sp), "name", "default", sp) or "default"
        if skin_index is None or nm == "default":
            skin_index = s
    if skin_index is not None and len(skins) > 1:
        others = [say(skins[s].get("name", "")) for s in range(len(skins)) if s != skin_index]
        warnings.append(f"only the default skin is imported; ignored: {', '.join(others)}")
    displays: dict[str, tuple[list, list]] = {}
    if skin_index is not None:
        sp = [*path, "skin", skin_index]
        for k, raw in enumerate(r.items(skins[skin_index], "slot", sp)):
            raw = r.obj(raw, [*sp, "slot", k])
            displays[r.text(raw, "name", "", [*sp, "slot", k])] = (
                r.items(raw, "display", [*sp, "slot", k]),
                [*sp, "slot", k, "display"],
            )
    atlas = _Atlas(source, r)
    parts: list[_Part] = []
    skipped, cosmetic, alternates = [], [], []
    counts = {"image": 0, "mesh": 0, "uvs": 0, "sized": 0}
    seen = set()
    for s, raw in enumerate(r.items(arm, "slot", path)):
        sp = [*path, "slot", s]
        raw = r.obj(raw, sp)
        name = r.text(raw, "name", "", sp)
        if name in seen:
            raise r.error([*sp, "name"], f"slot name {say(name)} given twice")
        seen.add(name)
        parent = r.text(raw, "parent", "", sp)
        if parent not in a.index:
            raise r.error([*sp, "parent"], f"slot {say(name)}: no bone named {say(parent)}")
        if any(k in raw for k in ("color", "blendMode", "alpha", "zIndex")):
            cosmetic.append(name)
        disp_list, dpath = displays.get(name, ([], None))
        which = int(r.num(raw, "displayIndex", 0.0, sp))
        if len(disp_list) > 1:
            alternates.append(name)
        if not 0 <= which < len(disp_list) or disp_list[which] is None:
            if disp_list:
                skipped.append(f"{say(name)} (no display shown at setup)")
            continue
        dp = [*dpath, which]
        disp = r.obj(disp_list[which], dp)
        kind = disp.get("type", "image")
        if kind in ("image", 0):
            counts["image"] += 1
            part = _image_part(r, disp, dp, name, a, a.index[parent], setup, atlas, counts)
        elif kind in ("mesh", 2):
            counts["mesh"] += 1
            if "share" in disp:
                disp = _shared_mesh(r, disp, dp, displays)
            counts["uvs"] += "uvs" in disp
            part = _mesh_parts(r, disp, dp, name, a, a.index[parent], setup, warnings)
        else:
            skipped.append(f"{say(name)} ({kind} display)")
            continue
        parts.extend(part if isinstance(part, list) else [part])
    if skipped:
        warnings.append(f"slots not imported: {', '.join(skipped)}")
    if alternates:
        warnings.append(
            f"{len(alternates)} slots have several displays; each keeps the one shown at setup: "
            + ", ".join(say(n) for n in alternates)
        )
    if counts["image"] or counts["uvs"]:
        warnings.append(
            f"textures dropped (ccm draws flat fills): {counts['image']} image displays become "
            f"rigid quads, {counts['uvs']} meshes lose their UVs; parts keep the slots' draw order"
        )
    unsized = counts["image"] - counts["sized"]
    if unsized:
        warnings.append(
            f"{unsized} image displays have no size in the file or in a texture atlas "
            f"({atlas.describe()}): each is a small square ({DEFAULT_QUAD:g} of its bone's "
            f"length, or {DEFAULT_SIZE:g} units) centred on the image's pivot"
        )
    if cosmetic:
        warnings.append(
            "slot colours, alpha, blend modes and z-indices dropped: "
            + ", ".join(say(n) for n in cosmetic)
        )
    if not parts:
        raise r.error([*path, "slot"], "no image or mesh display to import")
    labels = unique_names([p.name for p in parts], "part")
    for p, label in zip(parts, labels, strict=True):
        p.name = label
    return parts


#: An image whose size is unknown is a square of this many bone lengths; on a
#: bone of length 0, of `DEFAULT_SIZE` units.
DEFAULT_QUAD = 0.5
DEFAULT_SIZE = 10.0


class _Atlas:
    """The texture atlas beside the file (``NAME_tex.json`` for
    ``NAME_ske.json``), read only if an image needs its size."""

    def __init__(self, source: Source, r: _Reader):
        self.source, self.r = source, r
        stem = source.path.name
        base = stem[: -len("_ske.json")] if stem.endswith("_ske.json") else source.path.stem
        self.name = f"{base}_tex.json"
        self._textures: dict | None = None

    def describe(self) -> str:
        return f"{self.name} {'not found' if not self.textures() else 'lacks them'}"

    def textures(self) -> dict:
        if self._textures is None:
            self._textures = {}
            if (self.source.path.parent / self.name).is_file():
                data = read_relative(self.source, self.name, what=self.name)
                doc = parse_json(data, file=f"{self.source.file}: {self.name}")
                for t in doc.get("SubTexture", []) if isinstance(doc, dict) else []:
                    if isinstance(t, dict) and isinstance(t.get("name"), str):
                        self._textures[t["name"]] = t
        return self._textures

    def size(self, name: str, pivot: tuple[float, float]):
        """(width, height, pivot x, pivot y) in pixels, as the runtime's slot
        places the (trimmed) region, or None."""
        t = self.textures().get(name)
        if t is None:
            return None
        r, p = self.r, [self.name, "SubTexture", name]
        w, h = r.num(t, "width", 0.0, p), r.num(t, "height", 0.0, p)
        if r.flag(t, "rotated", False, p):
            w, h = h, w
        fw, fh = r.num(t, "frameWidth", -1.0, p), r.num(t, "frameHeight", -1.0, p)
        if fw > 0 and fh > 0:
            px = pivot[0] * fw + r.num(t, "frameX", 0.0, p)
            py = pivot[1] * fh + r.num(t, "frameY", 0.0, p)
        else:
            px, py = pivot[0] * w, pivot[1] * h
        return (w, h, px, py) if w > 0 and h > 0 else None


def _image_part(r, disp, dp, slot, a: _Armature, bone: int, setup, atlas, counts) -> _Part:
    pivot_raw = disp.get("pivot")
    pivot = (0.5, 0.5)
    if pivot_raw is not None:
        pv = r.obj(pivot_raw, [*dp, "pivot"])
        pivot = (r.num(pv, "x", 0.0, [*dp, "pivot"]), r.num(pv, "y", 0.0, [*dp, "pivot"]))
    w, h = r.num(disp, "width", 0.0, dp), r.num(disp, "height", 0.0, dp)
    if w > 0 and h > 0:
        size = (w, h, pivot[0] * w, pivot[1] * h)
    else:
        size = atlas.size(r.text(disp, "path", "", dp) or r.text(disp, "name", "", dp), pivot)
    if size is not None:
        counts["sized"] += 1
        corners = _quad(*size)
    else:
        length = a.skeleton.bones[bone].length
        side = DEFAULT_QUAD * length if length > 0 else DEFAULT_SIZE
        corners = _quad(side, side, side / 2, side / 2)
    display = db.to_array(r.transform(disp, dp).matrix())
    local = corners @ display[:2, :2].T + display[:2, 2]
    # Counter-clockwise in ccm's axes (y up) is clockwise in the runtime's.
    if signed_area(local * [1.0, -1.0]) < 0:
        local = local[::-1].copy()
    return _Part(
        slot,
        [0, 1, 2, 3],
        [],
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.full((4, 1), bone),
        np.ones((4, 1)),
        local[:, None, :],
    )


def _shared_mesh(r: _Reader, disp: dict, dp, displays) -> dict:
    share = r.text(disp, "share", "", dp)
    for items, _ in displays.values():
        for other in items:
            if isinstance(other, dict) and other.get("name") == share and "vertices" in other:
                return other
    raise r.error([*dp, "share"], f"linked mesh: no mesh named {say(share)} in the skin")


def _mesh_parts(r, disp, dp, slot, a: _Armature, bone: int, setup, warnings) -> list:
    verts = r.numbers(disp, "vertices", dp)
    if len(verts) % 2 or len(verts) < 6:
        raise r.error([*dp, "vertices"], "expected x, y pairs of at least 3 vertices")
    n = len(verts) // 2
    pts = np.array(verts).reshape(n, 2)
    tris = r.numbers(disp, "triangles", dp)
    if len(tris) % 3 or not tris or any(not (0 <= t < n and t == int(t)) for t in tris):
        raise r.error([*dp, "triangles"], f"expected index triples below {n}")
    tris = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if "weights" in disp:
        bones, weights, local = _weighted(r, disp, dp, n, pts, a, setup, slot, warnings)
    else:
        m = db.to_array(r.transform(disp, dp).matrix())
        bones = np.full((n, 1), bone)
        weights = np.ones((n, 1))
        local = (pts @ m[:2, :2].T + m[:2, 2])[:, None, :]
    flat = _Part(slot, [], [], tris, bones, weights, local).runtime_positions(setup.world)
    comps = mesh_parts(tris, flat, file=r.file, what=f"mesh of slot {say(slot)}")
    hull = r.numbers(disp, "edges", dp, required=False)
    if hull and len(comps) == 1:
        loop = set(int(v) for v in hull)
        if loop != set(comps[0].outline):
            warnings.append(
                f"slot {say(slot)}: the mesh's hull edges are not its triangles' boundary; "
                "the outline follows the triangles"
            )
    used = set(np.unique(tris).tolist())
    if len(used) < n:
        warnings.append(f"slot {say(slot)}: {n - len(used)} mesh vertices in no triangle dropped")
    out = []
    for c, comp in enumerate(comps):
        label = slot if len(comps) == 1 else f"{slot}_{c + 1}"
        order = comp.outline + comp.interior
        out.append(
            _Part(
                label,
                list(range(len(comp.outline))),
                list(range(len(comp.outline), len(order))),
                comp.triangles,
                bones[order],
                weights[order],
                local[order],
            )
        )
    return out


def _weighted(r, disp, dp, n, pts, a: _Armature, setup, slot, warnings):
    """A weighted mesh: per vertex its bones, weights and its point in each
    bone's frame, ``bonePose_j⁻¹ slotPose v`` as the runtime's parser stores it."""
    raw = r.numbers(disp, "weights", dp)
    slot_pose = r.numbers(disp, "slotPose", dp, required=False) or [1, 0, 0, 1, 0, 0]
    bone_pose = r.numbers(disp, "bonePose", dp)
    if len(slot_pose) != 6 or len(bone_pose) % 7:
        raise r.error([*dp, "bonePose"], "expected slotPose of 6 numbers, bonePose in sevens")
    nbones = len(a.skeleton.bones)
    poses = {}
    for i in range(0, len(bone_pose), 7):
        b = bone_pose[i]
        if not (0 <= b < nbones and b == int(b)):
            raise r.error([*dp, "bonePose", i], f"bone index {b:g} out of range")
        m = db.to_array(bone_pose[i + 1 : i + 7])
        if (
            abs(m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0])
            <= tol.SINGULAR * np.max(np.abs(m[:2, :2])) ** 2
        ):
            raise r.error([*dp, "bonePose", i], "a singular bind matrix")
        poses[int(b)] = m
    sp = db.to_array(slot_pose)
    armature_pts = pts @ sp[:2, :2].T + sp[:2, 2]
    per_vertex = []
    i = 0
    for v in range(n):
        if i >= len(raw):
            raise r.error([*dp, "weights"], f"ends before vertex {v}")
        count = raw[i]
        if count != int(count) or count < 1 or i + 1 + 2 * count > len(raw):
            raise r.error([*dp, "weights", i], f"vertex {v}: bad bone count {count:g}")
        entries = []
        for j in range(int(count)):
            b, w = raw[i + 1 + 2 * j], raw[i + 2 + 2 * j]
            if b not in poses:
                raise r.error([*dp, "weights", i + 1 + 2 * j], f"bone {b:g} has no bonePose")
            if w < 0:
                raise r.error([*dp, "weights", i + 2 + 2 * j], f"negative weight {w:g}")
            inv = np.linalg.inv(poses[int(b)])
            p = inv[:2, :2] @ armature_pts[v] + inv[:2, 2]
            entries.append((int(b), w, p))
        if not sum(e[1] for e in entries) > 0:
            raise r.error([*dp, "weights", i], f"vertex {v}: its weights sum to 0")
        per_vertex.append(entries)
        i += 1 + 2 * int(count)
    if i != len(raw):
        raise r.error([*dp, "weights"], f"{len(raw) - i} numbers after the last vertex")
    k = max(len(e) for e in per_vertex)
    bones = np.full((n, k), -1)
    weights = np.zeros((n, k))
    local = np.zeros((n, k, 2))
    for v, entries in enumerate(per_vertex):
        for j, (b, w, p) in enumerate(entries):
            bones[v, j], weights[v, j], local[v, j] = b, w, p
    # ccm binds every bone at one matrix for all parts: the bonePose, which
    # the runtime's editor writes the same for every mesh of a skeleton.
    differ = []
    for b, m in poses.items():
        known = a.bone_pose.setdefault(b, m)
        if np.max(np.abs(known - m)) > tol.DB_MATCH * (1.0 + np.max(np.abs(m))):
            differ.append(a.names[b])
    if differ:
        warnings.append(
            f"slot {say(slot)}: the mesh was bound with bones {', '.join(map(say, differ))} "
            "where another mesh has them elsewhere; ccm binds each bone once (the check below "
            "says what this costs)"
        )
    return bones, weights, local


# -- the ccm skeleton ---------------------------------------------------------


def nearest_trs(m: np.ndarray) -> tuple[tuple, float]:
    """A 2D affine matrix (ccm axes) as ccm bone values ``T·R·S``: its
    translation, the rotation halfway between its axes' directions, their
    lengths (a reflection on y). Returns ((x, y, rotation_deg, sx, sy), skew),
    ``skew`` the angle in radians by which the axes miss a right angle (the
    values are exact when it is 0)."""
    col0, col1 = m[:2, 0], m[:2, 1]
    det = col0[0] * col1[1] - col0[1] * col1[0]
    sign = -1.0 if det < 0 else 1.0
    a0 = math.atan2(col0[1], col0[0])
    a1 = math.atan2(col1[1], col1[0]) - sign * math.pi / 2
    gap = math.remainder(a1 - a0, 2 * math.pi)
    values = (
        float(m[0, 2]),
        float(m[1, 2]),
        math.degrees(a0 + gap / 2),
        math.hypot(*col0),
        sign * math.hypot(*col1),
    )
    return values, abs(gap)


def shear_split(m: np.ndarray, previous=None) -> tuple[tuple, float]:
    """Any 2D affine matrix (ccm axes) as two ccm bones, ``T·R(γ)·D`` and
    ``R(β)`` (singular values between two rotations): ((x, y, γ_deg, d1, d2),
    β_deg). Of the equivalent splits (γ + 90°, the scales swapped, β − 90°) the
    one nearest to ``previous`` (the same tuple for the frame before), else
    the one with β nearest 0, so that keys from frame to frame stay close."""
    a = m[:2, :2]
    u, s, vt = np.linalg.svd(a)
    s = s.copy()
    if np.linalg.det(u) < 0:
        u[:, 1] *= -1
        s[1] *= -1
    if np.linalg.det(vt) < 0:
        vt[1, :] *= -1
        s[1] *= -1
    gamma = math.degrees(math.atan2(u[1, 0], u[0, 0]))
    beta = math.degrees(math.atan2(vt[1, 0], vt[0, 0]))
    if abs(abs(s[0]) - abs(s[1])) <= tol.SINGULAR * abs(s[0]) and previous is not None:
        # Equal singular values: any γ works; keep the last one.
        gamma = previous[0][2]
        rest = np.diag(1.0 / s) @ transforms.rotation(-math.radians(gamma)) @ a
        beta = math.degrees(math.atan2(rest[1, 0], rest[0, 0]))
    options = []
    for k in range(4):
        d = (s[0], s[1]) if k % 2 == 0 else (s[1], s[0])
        options.append((gamma + 90.0 * k, d, beta - 90.0 * k))
    if previous is None:
        cost = [abs(wrap_degrees(b)) for _, _, b in options]
    else:
        (_, _, pg, p1, p2), pb = previous
        cost = [
            abs(wrap_degrees(g - pg))
            + abs(wrap_degrees(b - pb))
            + 90.0 * (abs(d[0] - p1) + abs(d[1] - p2))
            for g, d, b in options
        ]
    g, d, b = options[int(np.argmin(cost))]
    return (float(m[0, 2]), float(m[1, 2]), g, float(d[0]), float(d[1])), b


def _trs(v) -> np.ndarray:
    return transforms.trs(*v)


@dataclass
class _Plan:
    """How each runtime bone becomes ccm bones.

    Attributes
    ----------
    direct : per bone, whether its keys are the file's (its runtime local
        transform is ccm's: all inherit flags, no IK on it, no skew)
    split : per bone, whether it has a helper parent (its local matrix has
        skew at some frame)
    why : per resolved bone, the reason
    names, helpers : ccm names of the bones and of the helpers
    """

    direct: list[bool]
    split: list[bool]
    why: dict[int, str]
    names: list[str]
    helpers: dict[int, str]


@dataclass
class _Run:
    """One animation as the runtime plays it, at ccm's frames."""

    anim: _Anim
    times: np.ndarray  # (F,) seconds
    runtime: np.ndarray  # (F, B, 3, 3) world matrices, runtime axes
    world: np.ndarray  # (F, B, 3, 3) the same in ccm axes


def _run(anim: _Anim, a: _Armature, fps: float) -> _Run:
    duration = anim.frame_count / a.frame_rate
    times = np.arange(math.floor(duration * fps + 0.5) + 1) / fps
    nb = len(a.skeleton.bones)
    runtime = np.stack(
        [
            a.skeleton.evaluate(
                anim.pose(min(t, duration), nb), anim.ik_state(min(t, duration), a)
            ).world
            for t in times
        ]
    )
    return _Run(anim, times, runtime, MIRROR @ runtime @ MIRROR)


def _locals(world: np.ndarray, a: _Armature, k: int) -> np.ndarray:
    """Bone k's matrix relative to its parent, (..., 3, 3), from world matrices
    (..., B, 3, 3) in ccm axes."""
    parent = a.skeleton.bones[k].parent
    if parent is None:
        return world[..., k, :, :]
    return np.linalg.inv(world[..., parent, :, :]) @ world[..., k, :, :]


def _plan(a: _Armature, bind_world: np.ndarray, runs: list[_Run], skewed_keys: set[int]) -> _Plan:
    skel = a.skeleton
    driven = {ik.root for ik in skel.iks} | {ik.bone for ik in skel.iks if ik.bone is not None}
    n = len(skel.bones)
    why: dict[int, str] = {}
    split = [False] * n
    for k, bone in enumerate(skel.bones):
        if not bone.inherits_all:
            flags = [
                f
                for f in ("Translation", "Rotation", "Scale")
                if not getattr(bone, f"inherit_{f.lower()}")
            ]
            why[k] = "inherit" + "/".join(flags) + " false"
        elif k in driven:
            why[k] = "turned by IK"
        elif abs(math.remainder(bone.origin.skew, 2 * math.pi)) > tol.SKEW:
            why[k] = "skewed"
        elif k in skewed_keys:
            why[k] = "skew keys"
        elif nearest_trs(_locals(bind_world, a, k))[1] > tol.SKEW:
            why[k] = "skewed in the bind pose"
        if k in why:
            mats = [_locals(bind_world, a, k)] + [_locals(run.world, a, k) for run in runs]
            split[k] = any(
                nearest_trs(m)[1] > tol.SKEW
                for m in np.concatenate([x.reshape(-1, 3, 3) for x in mats])
            )
    names = list(a.names)
    helper_names = unique_names(names + [f"{names[k]}.skew" for k in range(n) if split[k]], "bone")
    helpers = dict(zip([k for k in range(n) if split[k]], helper_names[n:], strict=True))
    return _Plan([k not in why for k in range(n)], split, why, names, helpers)


@dataclass
class _Values:
    """Per bone, ccm values relative to the ccm parent: the bone's
    (x, y, rotation, sx, sy) and, for a split bone, the helper's, over the
    setup pose (row 0) and the frames that follow."""

    bone: np.ndarray  # (F, 5)
    helper: np.ndarray | None = None  # (F, 5)


def _resolved_values(mats: np.ndarray, split: bool) -> _Values:
    """ccm values of a resolved bone at the matrices (F, 3, 3): rotations
    unwrapped from row to row."""
    rows, helper = [], []
    previous = None
    for m in mats:
        if split:
            h, beta = shear_split(m, previous)
            previous = (h, beta)
            helper.append(h)
            rows.append((0.0, 0.0, beta, 1.0, 1.0))
        else:
            rows.append(nearest_trs(m)[0])
    bone = np.array(rows)
    bone[:, 2] = unwrap_degrees(bone[:, 2])
    if not split:
        return _Values(bone)
    helper = np.array(helper)
    helper[:, 2] = unwrap_degrees(helper[:, 2])
    return _Values(bone, helper)


def _bind_world(a: _Armature, setup: db.Pose) -> np.ndarray:
    """ccm's bind pose, (B, 3, 3) in ccm axes: the meshes' ``bonePose`` where
    they give one (the pose the meshes were skinned in, so that ccm's
    ``W_j B_j⁻¹`` is the runtime's ``W_j bonePose_j⁻¹``), else each bone placed
    on its parent's bind as the setup pose places it."""
    skel = a.skeleton
    out = np.zeros((len(skel.bones), 3, 3))
    for k in skel.order:
        if k in a.bone_pose:
            out[k] = a.bone_pose[k]
        else:
            parent = skel.bones[k].parent
            if parent is None:
                out[k] = setup.world[k]
            else:
                out[k] = out[parent] @ np.linalg.inv(setup.world[parent]) @ setup.world[k]
    return MIRROR @ out @ MIRROR


def _origin_values(bone: db.Bone) -> np.ndarray:
    """A bone's setup values (its file transform) as ccm values."""
    o = bone.origin
    return np.array([o.x, -o.y, -math.degrees(o.rotation), o.scale_x, o.scale_y])


def _direct_bind(bone: db.Bone, bind_local: np.ndarray) -> np.ndarray:
    """A direct bone's bind values: its setup values when the bind pose puts
    it there (the usual case, exact numbers), else those of the bind pose."""
    origin = _origin_values(bone)
    if np.allclose(
        _trs(origin), bind_local, rtol=0.0, atol=tol.DB_MATCH * (1.0 + np.max(np.abs(bind_local)))
    ):
        return origin[None]
    return np.array([nearest_trs(bind_local)[0]])


def _bone_docs(a: _Armature, plan: _Plan, bind: list[_Values]) -> list[dict]:
    out = []

    def doc(name, parent, v, length):
        x, y, rot, sx, sy = v
        return {
            "name": name,
            "parent": parent,
            "x": clean(x),
            "y": clean(y),
            "rotation": clean(rot),
            "scale": [clean(sx), clean(sy)],
            "length": clean(abs(length)),
        }

    for k, bone in enumerate(a.skeleton.bones):
        parent = None if bone.parent is None else plan.names[bone.parent]
        if plan.split[k]:
            out.append(doc(plan.helpers[k], parent, bind[k].helper[0], 0.0))
            parent = plan.helpers[k]
        out.append(doc(plan.names[k], parent, bind[k].bone[0], bone.length))
    return out


def _offset_keys(times, values: np.ndarray, bind: np.ndarray, size: float) -> dict:
    """Per-frame keys of a resolved bone (or helper), the channels that move."""
    out = {}
    rot = values[:, 2] - bind[2]
    move = values[:, :2] - bind[:2]
    scale = values[:, 3:] / bind[3:]
    for name, vals, rest, limit in (
        ("rotation", rot[:, None], 0.0, tol.REST_OFFSET),
        ("translation", move, 0.0, tol.REST_OFFSET * size),
        ("scale", scale, 1.0, tol.REST_OFFSET),
    ):
        if np.max(np.abs(vals - rest)) <= limit:
            continue
        if np.max(np.abs(vals - vals[0])) <= limit:  # held: one key
            vals, ts = vals[:1], times[:1]
        else:
            ts = times
        out[name] = [key(t, list(v) if len(v) > 1 else v[0]) for t, v in zip(ts, vals, strict=True)]
    return out


# -- animations -----------------------------------------------------------------


@dataclass
class _Anim:
    """One animation's bone timelines and IK keys, as the runtime reads them."""

    name: str
    frame_count: int
    loop: bool
    timelines: dict[tuple[int, str], db.Timeline]  # (bone, channel) -> timeline
    ik_keys: dict[int, list[tuple[int, bool, float]]]  # constraint -> (start, bend, weight)
    dropped: list[str]  # what the animation has and ccm drops
    quirks: list[str]  # the runtime's ways that ccm follows, said once

    def pose(self, time: float, nbones: int) -> list[db.Transform]:
        out = [db.Transform() for _ in range(nbones)]
        for (b, channel), tl in self.timelines.items():
            v = tl.value(time)
            t = out[b]
            if channel == "translate":
                t.x, t.y = v
            elif channel == "rotate":
                t.rotation, t.skew = v
            else:
                t.scale_x, t.scale_y = v
        return out

    def ik_state(self, time: float, a: _Armature) -> list | None:
        if not self.ik_keys:
            return None
        frame = math.floor(time * a.frame_rate + 1e-9)
        state = [(ik.bend_positive, ik.weight) for ik in a.skeleton.iks]
        for c, keys in self.ik_keys.items():
            current = keys[0]
            for k in keys:
                if k[0] <= frame:
                    current = k
            state[c] = current[1:]
        return state


_CHANNELS = {"translateFrame": "translate", "rotateFrame": "rotate", "scaleFrame": "scale"}
_DROPPED = {
    "slot": "slot display/colour timelines",
    "ffd": "mesh deformation (ffd) timelines",
    "zOrder": "draw order timelines",
    "frame": "events",
}


def _read_animation(r: _Reader, raw: dict, ap, a: _Armature) -> _Anim:
    name = r.text(raw, "name", "default", ap) or "default"
    frames = r.num(raw, "duration", 0.0, ap)
    if frames < 0 or frames != int(frames):
        raise r.error([*ap, "duration"], f"expected a whole number of frames, got {frames:g}")
    frame_count = int(frames)
    loop = r.num(raw, "playTimes", 1.0, ap) != 1
    timelines: dict = {}
    for t, tl in enumerate(r.items(raw, "bone", ap)):
        tp = [*ap, "bone", t]
        tl = r.obj(tl, tp)
        bone_name = r.text(tl, "name", "", tp)
        if bone_name not in a.index:
            continue  # the runtime skips timelines of unknown bones
        b = a.index[bone_name]
        if "frame" in tl and not any(k in tl for k in _CHANNELS):
            raise r.error(
                [*tp, "frame"],
                "bone timeline with whole-transform frames (DragonBones before 5.5); "
                "re-export as 5.5 (translateFrame, rotateFrame, scaleFrame)",
            )
        for key_name, channel in _CHANNELS.items():
            raw_frames = r.items(tl, key_name, tp)
            if raw_frames:
                timelines[(b, channel)] = _timeline(
                    r, raw_frames, [*tp, key_name], channel, frame_count, a.frame_rate, loop
                )
    ik_keys: dict = {}
    stale = False
    for t, tl in enumerate(r.items(raw, "ik", ap)):
        tp = [*ap, "ik", t]
        tl = r.obj(tl, tp)
        c = a.ik_index.get(r.text(tl, "name", "", tp))
        if c is None:
            continue
        raw_frames = r.items(tl, "frame", tp)
        durations = [
            int(r.num(f, "duration", 1.0, [*tp, "frame", i])) for i, f in enumerate(raw_frames)
        ]
        # ``IKConstraintTimelineState`` sets bendPositive and weight from the
        # values a tween starts from, which only a tweening key stores: a key
        # that does not tween (no tweenEasing, a timeline of one key, the last
        # key of a pass that does not repeat) keeps the last tween's values,
        # and before any, bendPositive false and weight 0.
        keys, held = [], (False, 0.0)
        starts = db.frame_starts(durations, frame_count)
        for n, ((start, count), f) in enumerate(zip(starts, raw_frames, strict=False)):
            fp = [*tp, "frame", n]
            weight = db.round_half_up(r.num(f, "weight", 1.0, fp) * 100.0) * 0.01
            tween, _, _ = db.tween_of(r.opt_num(f, "tweenEasing", fp), None, count)
            last = n == len(starts) - 1
            if len(starts) > 1 and tween != db.NONE and not (last and not loop):
                held = (r.flag(f, "bendPositive", True, fp), weight)
            else:
                stale = True
            keys.append((start, *held))
        if keys:
            ik_keys[c] = keys
    dropped = [what for k, what in _DROPPED.items() if r.items(raw, k, ap)]
    for t, tl in enumerate(r.items(raw, "timeline", ap)):
        kind = r.num(r.obj(tl, [*ap, "timeline", t]), "type", 0.0, [*ap, "timeline", t])
        if kind in (10, 11, 12, 13, 30, 50):
            raise r.error(
                [*ap, "timeline", t],
                f"generic timeline of type {kind:g} (DragonBones 5.6+): ccm reads bone "
                "transforms from translateFrame, rotateFrame and scaleFrame",
            )
        dropped.append("slot and animation timelines")
    quirks = []
    if stale:
        quirks.append(
            "IK timeline keys that do not tween: the runtime applies the last tween's "
            "bendPositive and weight (before any, weight 0), and so does ccm"
        )
    return _Anim(name, frame_count, loop, timelines, ik_keys, sorted(set(dropped)), quirks)


def _timeline(r, raw_frames, tp, channel, frame_count, rate, loop) -> db.Timeline:
    durations = []
    for i, f in enumerate(raw_frames):
        d = r.num(r.obj(f, [*tp, i]), "duration", 1.0, [*tp, i])
        if d < 0 or d != int(d):
            raise r.error([*tp, i, "duration"], f"expected a whole number of frames, got {d:g}")
        durations.append(int(d))
    keys = []
    prev_rotation, prev_clockwise = 0.0, 0.0
    for i, (start, count) in enumerate(db.frame_starts(durations, frame_count)):
        f, fp = raw_frames[i], [*tp, i]
        if channel == "translate":
            values = (r.num(f, "x", 0.0, fp), r.num(f, "y", 0.0, fp))
        elif channel == "scale":
            values = (r.num(f, "x", 1.0, fp), r.num(f, "y", 1.0, fp))
        else:  # ``_parseBoneRotateFrame``: the turn between keys, as the parser fixes it
            rotation = r.num(f, "rotate", 0.0, fp) * db.DEG_RAD
            if start != 0:
                if prev_clockwise == 0:
                    rotation = prev_rotation + db.normalize_radian(rotation - prev_rotation)
                else:
                    if (
                        (rotation >= prev_rotation)
                        if prev_clockwise > 0
                        else (rotation <= prev_rotation)
                    ):
                        prev_clockwise += -1 if prev_clockwise > 0 else 1
                    rotation = rotation + db.PI_D * prev_clockwise
            prev_clockwise = r.num(f, "clockwise", 0.0, fp)
            prev_rotation = rotation
            values = (rotation, r.num(f, "skew", 0.0, fp) * db.DEG_RAD)
        curve = None
        if f.get("curve") is not None:
            curve = r.numbers(f, "curve", fp)
            if not db.curve_shape(curve):
                raise r.error(
                    [*fp, "curve"],
                    f"a curve of {len(curve)} numbers; the runtime reads 4 + 6k (end points "
                    "implied)",
                )
        tween, easing, samples = db.tween_of(r.opt_num(f, "tweenEasing", fp), curve, count)
        keys.append(db.Key(start, tween, values, easing, samples))
    return db.Timeline(keys, frame_count, rate, loop, rotation=channel == "rotate")


# -- keys -------------------------------------------------------------------------


def _to_ccm(channel: str, values, shift) -> list[float]:
    """A runtime offset as a ccm one (y and rotations change sign), shifted
    from the setup values to the bind values."""
    if channel == "translate":
        return [values[0] + shift[0], -values[1] + shift[1]]
    if channel == "rotate":
        return [-math.degrees(values[0]) + shift[0]]
    return [values[0] * shift[0], values[1] * shift[1]]


def _ccm_keys(tl: db.Timeline, channel: str, fps: float, shift) -> tuple[list[dict], bool]:
    """ccm keys that give the runtime's values at every time (ease-in-out: at
    every frame of ``fps``); whether anything was resampled."""
    rate = tl.frame_rate
    out: list[tuple[float, list[float], object]] = []
    resampled = False
    keys = tl.keys
    for k, key_ in enumerate(keys):
        t0 = key_.start / rate
        last = k == len(keys) - 1
        if last and not tl.loop or key_.tween == db.NONE:
            out.append((t0, _to_ccm(channel, key_.values, shift), "step" if not last else "linear"))
            continue
        t1 = (tl.frame_count if last else keys[k + 1].start) / rate
        if t1 <= t0:
            out.append((t0, _to_ccm(channel, key_.values, shift), "linear"))
            continue
        nxt = keys[0].values if last else keys[k + 1].values
        diff = [b - a for a, b in zip(key_.values, nxt, strict=True)]
        if last and tl.rotation:
            diff = [db.normalize_radian(d) for d in diff]

        def at(p, key_=key_, diff=diff):
            vals = [a + d * p for a, d in zip(key_.values, diff, strict=True)]
            return _to_ccm(channel, vals, shift)

        if key_.tween == db.LINE:
            out.append((t0, at(0.0), "linear"))
        elif key_.tween in (db.QUAD_IN, db.QUAD_OUT):
            # y = p + e (p² - p) (in) or p + e (p - p²) (out): a quadratic
            # Bézier with control c, raised to a cubic with x(t) = t.
            e = key_.easing
            c = (1.0 - e) / 2.0 if key_.tween == db.QUAD_IN else (1.0 + e) / 2.0
            out.append((t0, at(0.0), [1 / 3, 2 * c / 3, 2 / 3, 2 * c / 3 + 1 / 3]))
        elif key_.tween == db.CURVE:
            segments = len(key_.samples) + 1
            out.append((t0, at(0.0), "linear"))
            for i, s in enumerate(key_.samples):
                out.append((t0 + (t1 - t0) * (i + 1) / segments, at(s * 0.0001), "linear"))
        else:  # ease-in-out: a cosine, resampled
            resampled = True
            out.append((t0, at(0.0), "linear"))
            first = math.floor(t0 * fps + 1e-9) + 1
            for n in range(first, math.ceil(t1 * fps - 1e-9)):
                p = (n / fps - t0) / (t1 - t0)
                out.append((n / fps, at(db.eased(key_, p)), "linear"))
        if last:
            out.append((t1, at(1.0), "linear"))
    return [key(t, v if len(v) > 1 else v[0], c) for t, v, c in out], resampled


def _rest_keys(keys: list[dict], channel: str) -> bool:
    """Whether every key is the rest value (the channel need not be written)."""
    rest = 1.0 if channel == "scale" else 0.0
    for k in keys:
        vals = k["value"] if isinstance(k["value"], list) else [k["value"]]
        if any(abs(v - rest) > tol.REST_OFFSET for v in vals):
            return False
    return True


_CCM_CHANNEL = {"translate": "translation", "rotate": "rotation", "scale": "scale"}


def _animation_doc(run: _Run, a: _Armature, plan: _Plan, bind: list[_Values], fps, size):
    """The ccm document of one animation; whether keys were resampled."""
    anim = run.anim
    tracks: dict[str, dict] = {}
    resampled = False
    for b, bone in enumerate(a.skeleton.bones):
        if not plan.direct[b]:
            continue
        origin, values = _origin_values(bone), bind[b].bone[0]
        for channel in ("translate", "rotate", "scale"):
            # The file's keys are offsets from the setup values; ccm's are
            # from the bind values: the same keys, shifted by the difference.
            if channel == "translate":
                shift = list(origin[:2] - values[:2])
            elif channel == "rotate":
                shift = [wrap_degrees(origin[2] - values[2])]
            else:
                shift = list(origin[3:] / values[3:])
            tl = anim.timelines.get((b, channel))
            if tl is not None:
                keys, res = _ccm_keys(tl, channel, fps, shift)
                resampled |= res
            else:
                keys = [key(0.0, shift if len(shift) > 1 else shift[0])]
            if not _rest_keys(keys, channel):
                tracks.setdefault(plan.names[b], {})[_CCM_CHANNEL[channel]] = keys
    resolved = []
    for k in range(len(a.skeleton.bones)):
        if plan.direct[k]:
            continue
        values = _resolved_values(
            np.concatenate([_locals(a.bind_world, a, k)[None], _locals(run.world, a, k)]),
            plan.split[k],
        )
        moved = _offset_keys(run.times, values.bone[1:], values.bone[0], size)
        if moved:
            tracks[plan.names[k]] = moved
        if plan.split[k]:
            moved_h = _offset_keys(run.times, values.helper[1:], values.helper[0], size)
            if moved_h:
                tracks[plan.helpers[k]] = moved_h
            moved = moved or moved_h
        if moved:
            resolved.append(plan.names[k])
    duration = anim.frame_count / a.frame_rate
    doc = {
        "format": "ccm-anim",
        "version": 1,
        "note": (
            f"Imported from DragonBones animation {anim.name!r}: offsets from the bind pose, y "
            "mirrored (rotations change sign)."
            + (f" Keyed per frame from the runtime: {', '.join(resolved)}." if resolved else "")
        ),
        "fps": clean(fps),
        "duration": clean(duration),
        "tracks": tracks,
    }
    return doc, resampled


def _check(rig: dict, docs: dict, runs: dict, parts: list[_Part], file: str):
    """The worst distance between ccm's LBS and the runtime over every frame,
    (distance, animation, frame, part), and the worst over the vertices whose
    weights sum to 1 (ccm and the runtime differ on the others, ccm dividing
    the weights by their sum, the runtime not)."""
    from ccm_cli import formats
    from ccm_cli.pipeline import evaluate_positions

    model = formats.parse_rig(rig, file=file)
    bounds = np.cumsum([0] + [len(p.v0) for p in parts])
    summed = np.concatenate(
        [
            np.abs(np.where(p.bones >= 0, p.weights, 0.0).sum(axis=1) - 1.0) <= tol.WEIGHT_SUM
            for p in parts
        ]
    )
    worst, elsewhere = (0.0, None, 0, None), 0.0
    for stem, doc in docs.items():
        run = runs[stem]
        mine = evaluate_positions(model, formats.parse_anim(doc, file=file, rig=model), "lbs")
        truth = np.concatenate([p.runtime_positions(run.runtime) for p in parts], axis=1)
        err = np.linalg.norm(mine - truth, axis=-1)
        if summed.any():
            elsewhere = max(elsewhere, float(err[:, summed].max()))
        f, v = np.unravel_index(int(np.argmax(err)), err.shape)
        if err[f, v] > worst[0]:
            part = parts[int(np.searchsorted(bounds, v, side="right")) - 1].name
            worst = (float(err[f, v]), run.anim.name, int(f), part)
    return worst, elsewhere


# -- the import ---------------------------------------------------------------------


def import_dragonbones(source: Source, *, animation=None, fps=None, armature=None):
    """Import one armature of a DragonBones 5.x JSON file (see the module docstring)."""
    doc = source.json("DragonBones JSON")
    r = _Reader(source.file)
    version = doc.get("version", doc.get("compatibleVersion"))
    major = str(version).split(".")[0] if version is not None else "5"
    if major != "5":
        raise r.error(
            ["version"], f"DragonBones data version {short(str(version))!r}: ccm reads 5.x"
        )
    ai, raw_arm = _choose_armature(r, doc, armature)
    raw_arm = r.obj(raw_arm, ["armature", ai])
    a = _armature(r, doc, ai, raw_arm)
    warnings: list[str] = []
    setup = a.skeleton.evaluate()
    parts = _parts(r, raw_arm, a, setup, source, warnings)
    a.bind_world = _bind_world(a, setup)
    for p in parts:
        p.v0 = p.runtime_positions(MIRROR @ a.bind_world @ MIRROR)
    pts = np.concatenate([p.v0 for p in parts])
    size = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    if not size > 0:
        raise r.error(a.path, "every part vertex is at one point")

    anims = [
        _read_animation(r, r.obj(x, [*a.path, "animation", i]), [*a.path, "animation", i], a)
        for i, x in enumerate(r.items(raw_arm, "animation", a.path))
    ]
    names = [an.name for an in anims]
    chosen = select_animation(names, animation, file=source.file)
    rate = float(fps) if fps is not None else a.frame_rate
    for an in anims:
        check_frames(
            [an.frame_count / a.frame_rate], rate, file=source.file, what=f"animation {an.name!r}"
        )
    # Every animation is played, chosen or not, so that the rig (which bones
    # need a helper) is the same whichever animations are imported.
    runs = [_run(an, a, rate) for an in anims]
    skewed_keys = {
        b
        for an in anims
        for (b, ch), tl in an.timelines.items()
        if ch == "rotate" and any(k.values[1] != 0.0 for k in tl.keys)
    }
    plan = _plan(a, a.bind_world, runs, skewed_keys)
    bind = []
    for k, bone in enumerate(a.skeleton.bones):
        local = _locals(a.bind_world, a, k)
        if plan.direct[k]:
            bind.append(_Values(_direct_bind(bone, local)))
        else:
            bind.append(_resolved_values(local[None], plan.split[k]))
    stem = file_stem(a.name or source.path.stem.removesuffix("_ske"))
    rig = {
        "format": "ccm-rig",
        "version": 1,
        "name": stem,
        "note": (
            f"Imported from DragonBones {source.path.name}, armature {a.name!r}: y mirrored "
            "(DragonBones' y points down, ccm's up), so rotations change sign. Bind pose: the "
            "meshes' bonePose (the pose they were skinned in) where they give one, else the "
            "setup pose; every animation keys the setup pose where it differs. Parts are the "
            "slots' displays in draw order."
        ),
        "bones": _bone_docs(a, plan, bind),
        "parts": [_part_doc(p, a, warnings) for p in parts],
    }
    _weight_warning(parts, warnings)
    out: dict[str, dict] = {}
    out_runs: dict[str, _Run] = {}
    resampled_in = []
    stems = unique_names([file_stem(nm) for nm in names], "animation")
    for an, run, st in zip(anims, runs, stems, strict=True):
        if an.name in chosen:
            out[st], resampled = _animation_doc(run, a, plan, bind, rate, size)
            out_runs[st] = run
            if resampled:
                resampled_in.append(an.name)
    _animation_warnings(anims, chosen, a, plan, resampled_in, rate, warnings)
    (worst, where, frame, part), elsewhere = _check(rig, out, out_runs, parts, f"{stem}.rig.json")
    if worst > tol.DB_MATCH * size:
        cause = (
            f"; all of it at vertices whose weights the file rounds (elsewhere within "
            f"{elsewhere:.2g})"
            if elsewhere <= tol.DB_MATCH * size
            else ""
        )
        warnings.append(
            f"ccm's LBS differs from the DragonBones runtime by up to {worst:.3g} "
            f"({worst / size:.2g} of the rig's size), in animation {where!r} frame "
            f"{frame}, part {part!r}{cause}"
        )
    rig["note"] += (
        f" Checked against the runtime at every frame: ccm's LBS is within {worst:.2g} "
        f"({worst / size:.1g} of the rig's size)."
        if out
        else ""
    )
    return ImportResult(stem, rig, out, warnings)


def _animation_warnings(anims, chosen, a, plan: _Plan, resampled_in, rate, warnings):
    skel = a.skeleton
    groups: dict[str, list[str]] = {}
    for b, why in plan.why.items():
        groups.setdefault(why, []).append(a.names[b])
    for why, bones in groups.items():
        if why == "turned by IK":
            iks = ", ".join(say(ik.name) for ik in skel.iks)
            warnings.append(
                f"IK constraints {iks} resolved at import: the bones they turn "
                f"({', '.join(map(say, bones))}) are keyed per frame at {rate:g} fps"
            )
        else:
            warnings.append(
                f"bones {', '.join(map(say, bones))} ({why}): ccm's W_parent · L cannot say "
                f"what the runtime does with them, so their transforms are keyed per frame at "
                f"{rate:g} fps"
            )
    if plan.helpers:
        warnings.append(
            "skew (which one ccm bone cannot carry) made exact by a helper parent with a "
            "non-uniform scale: " + ", ".join(say(h) for h in plan.helpers.values())
        )
    drops: dict[str, list[str]] = {}
    for an in anims:
        if an.name in chosen:
            for what in an.dropped:
                drops.setdefault(what, []).append(an.name)
    for what, names in drops.items():
        warnings.append(
            f"{what} dropped (ccm animates bones only), in animations " + ", ".join(map(say, names))
        )
    quirks: dict[str, list[str]] = {}
    for an in anims:
        if an.name in chosen:
            for what in an.quirks:
                quirks.setdefault(what, []).append(an.name)
    for what, names in quirks.items():
        warnings.append(f"{what}; in animations " + ", ".join(map(say, names)))
    if resampled_in:
        warnings.append(
            f"ease-in-out keys resampled at {rate:g} fps in animations "
            + ", ".join(map(say, resampled_in))
        )


def _weight_warning(parts: list[_Part], warnings) -> None:
    sums = np.concatenate([np.where(p.bones >= 0, p.weights, 0.0).sum(axis=1) for p in parts])
    off = np.abs(sums - 1.0) > tol.WEIGHT_SUM
    if off.any():
        warnings.append(
            f"{int(off.sum())} mesh vertices have weights summing to {sums[off].min():.6g} .. "
            f"{sums[off].max():.6g} (rounded in the file); normalized, as ccm requires"
        )


def _part_doc(p: _Part, a: _Armature, warnings) -> dict:
    def weights(v):
        pairs = [(a.names[b], w) for b, w in zip(p.bones[v], p.weights[v], strict=True) if b >= 0]
        return normalize_weights(pairs, file=a.name, what=f"part {p.name!r} vertex {v}")

    doc = {
        "name": p.name,
        "outline": [[clean(x), clean(y)] for x, y in p.v0[p.outline]],
        "weights": [weights(v) for v in p.outline],
    }
    if p.interior:
        doc["interior"] = [[clean(x), clean(y)] for x, y in p.v0[p.interior]]
        doc["interior_weights"] = [weights(v) for v in p.interior]
    doc["triangles"] = np.asarray(p.triangles).tolist()
    return doc


IMPORTER = Importer(
    "DragonBones JSON", ("_ske.json",), detect, import_dragonbones, takes_armature=True
)
