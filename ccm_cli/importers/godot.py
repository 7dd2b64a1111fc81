"""Godot import: a Skeleton2D with its Bone2D children, the Polygon2D nodes
skinned to it and the AnimationPlayer's animations of the bones, from Godot 4
scenes and from Godot 3 ones (``format=2``, ``Pool*Array`` values, the player's
``anims/NAME``), which differ in the ways listed at `Dialect`.

Godot skins a Polygon2D vertex in the skeleton's space: each bone contributes
``pose_j · inv(rest_j)`` (both accumulated down the bone tree, ``rest`` the
Bone2D's rest transform), weighted by the vertex's four largest bone weights
normalized to sum 1 (Polygon2D's own rule; a vertex with no weight is not
skinned). That is ccm's LBS (docs/method.md) with the rest transforms as the bind
pose, so the ccm rig lives in skeleton space with the polygon's vertices
(``polygon`` + ``offset``) brought there. Godot's y axis points down, ccm's up:
every point and translation is mirrored in y, which negates rotations and
keeps scales. An animation holds, for each bone channel it does not track, the
pose the scene was saved in, so ccm gets a constant track for those (saved
pose minus rest) wherever they differ.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ccm_cli import tol
from ccm_cli.errors import InputError
from ccm_cli.importers import Importer, ImportResult, key, select_animation
from ccm_cli.importers.mesh import (
    check_frames,
    clean,
    decompose2,
    detect_fps,
    ear_clip,
    file_stem,
    mesh_parts,
    normalize_weights,
    say,
    unique_names,
    unwrap_degrees,
    wrap_degrees,
)
from ccm_cli.importers.source import Source
from ccm_cli.importers.tscn import Ctor, parse

MIRROR = np.diag([1.0, -1.0, 1.0])


def node_path(value, what: str) -> str:
    """A node path as text: a ``NodePath("...")`` value (Godot 4.0 writes the
    Polygon2D's bone paths so, Godot 4.1+ and 3 as plain strings) or a string."""
    if isinstance(value, Ctor) and value.name == "NodePath" and len(value.args) == 1:
        value = value.args[0]
    if isinstance(value, str):
        return value
    raise ValueError(f"{what}: expected a node path, got {type(value).__name__}")


@dataclass(frozen=True)
class Dialect:
    """What differs between the scene formats that ccm reads.

    Godot 3 (``Pool*Array`` values): an Animation's ``loop = true`` (Godot 4:
    ``loop_mode``), value-track update modes 0 continuous, 1 discrete, 2
    trigger, 3 capture (Godot 4: 0, 1, 2 capture), interpolation 2 a uniform
    Catmull-Rom (Godot 4's cubic is in time; ccm reads only Godot 4's), no
    angle interpolations, and a Bone2D's drawn length ``default_length``.
    Godot 4.0 may keep ``anims/NAME`` and ``loop`` from a converted scene;
    those are read in both.
    """

    godot3: bool

    @classmethod
    def of(cls, source: Source) -> Dialect:
        return cls(
            re.search(rb"\bPool(Real|Int|Byte|String|Vector[23]|Color)Array\s*\(", source.data)
            is not None
        )

    @property
    def name(self) -> str:
        return "Godot 3" if self.godot3 else "Godot 4"


def _vec2(value, default=(0.0, 0.0)) -> tuple[float, float]:
    if value is None:
        return default
    if isinstance(value, Ctor) and value.name in ("Vector2", "Vector2i") and len(value.args) == 2:
        return float(value.args[0]), float(value.args[1])
    raise ValueError(f"expected a Vector2, got {value!r}")


def _floats(value) -> list[float]:
    if isinstance(value, Ctor):
        return [float(a) for a in value.args]
    if isinstance(value, list):
        return [float(a) for a in value]
    raise ValueError(f"expected an array of numbers, got {value!r}")


def _points(value) -> np.ndarray:
    flat = _floats(value)
    return np.array(flat, dtype=np.float64).reshape(-1, 2)


def transform2d(value) -> np.ndarray:
    """A ``Transform2D(xx, xy, yx, yy, ox, oy)`` as a (3, 3) matrix (Godot axes)."""
    if value is None:
        return np.eye(3)
    a = _floats(value)
    if len(a) != 6:
        raise ValueError(f"expected Transform2D with 6 numbers, got {value!r}")
    return np.array([[a[0], a[2], a[4]], [a[1], a[3], a[5]], [0.0, 0.0, 1.0]])


def node_matrix(props: dict) -> np.ndarray:
    """A Node2D's local transform from position, rotation, scale and skew
    (Godot's ``Transform2D(rotation, scale, skew, position)``)."""
    px, py = _vec2(props.get("position"))
    if "rotation" not in props and "rotation_degrees" in props:  # Godot 3.0 and 3.1
        rot = math.radians(float(props["rotation_degrees"]))
    else:
        rot = float(props.get("rotation", 0.0))
    sx, sy = _vec2(props.get("scale"), (1.0, 1.0))
    skew = float(props.get("skew", 0.0))
    return np.array(
        [
            [math.cos(rot) * sx, -math.sin(rot + skew) * sy, px],
            [math.sin(rot) * sx, math.cos(rot + skew) * sy, py],
            [0.0, 0.0, 1.0],
        ]
    )


class Scene:
    """The nodes of a scene by path (a tuple of names; the root is ``()``)
    and its sub-resources by id."""

    def __init__(self, source: Source):
        self.file = source.file
        self.dialect = Dialect.of(source)
        self.sections = parse(source.text("a text scene"), file=self.file)
        self.sub = {s.attrs.get("id"): s for s in self.sections if s.tag == "sub_resource"}
        self.nodes: dict[tuple, dict] = {}
        self.order: list[tuple] = []
        for s in self.sections:
            if s.tag != "node":
                continue
            parent = s.attrs.get("parent")
            if parent is None:
                p = ()
            elif parent == ".":
                p = ()
            else:
                p = tuple(str(parent).split("/"))
            path_ = () if parent is None else p + (str(s.attrs.get("name")),)
            self.nodes[path_] = {
                "type": s.attrs.get("type"),
                "name": s.attrs.get("name"),
                "props": s.props,
                "instance": s.attrs.get("instance"),
                "line": s.line,
            }
            self.order.append(path_)

    @staticmethod
    def resolve(base: tuple, rel: str) -> tuple:
        out = list(base)
        for part in str(rel).split("/"):
            if part in ("", "."):
                continue
            if part == "..":
                if out:
                    out.pop()
            else:
                out.append(part)
        return tuple(out)

    def global_matrix(self, path: tuple) -> np.ndarray:
        m = np.eye(3)
        for k in range(1, len(path) + 1):
            node = self.nodes.get(path[:k])
            if node is not None:
                m = m @ node_matrix(node["props"])
        return m

    def subresource(self, value, what: str):
        if isinstance(value, Ctor) and value.name == "SubResource" and value.args:
            sec = self.sub.get(value.args[0])
            if sec is not None:
                return sec
        raise InputError(f"{what}: not a SubResource of this file ({value!r})", file=self.file)


def _ease(x: float, c: float) -> float:
    """Godot's ``ease(x, c)`` (the key transition curve)."""
    x = min(max(x, 0.0), 1.0)
    if c > 0:
        return 1.0 - (1.0 - x) ** (1.0 / c) if c < 1.0 else x**c
    if c < 0:
        if x < 0.5:
            return (x * 2.0) ** (-c) * 0.5
        return (1.0 - (1.0 - (x - 0.5) * 2.0) ** (-c)) * 0.5 + 0.5
    return 0.0


class _Track:
    """A value track's keys in ccm's pose values (mirrored), with Godot's
    interpolation."""

    def __init__(self, times, values, transitions, interp, step, angle):
        self.t = np.asarray(times, dtype=np.float64)
        self.v = np.asarray(values, dtype=np.float64).reshape(len(self.t), -1)
        self.tr = np.asarray(transitions, dtype=np.float64)
        self.interp, self.step, self.angle = interp, step, angle

    def lerp(self, a, b, c):
        if self.angle:
            return a + c * np.array([wrap_degrees(float(d)) for d in (b - a)])
        return a + c * (b - a)

    def value(self, t: float) -> np.ndarray:
        t0, v = self.t, self.v
        if len(t0) == 1 or t <= t0[0]:
            return v[0]
        if t >= t0[-1]:
            return v[-1]
        i = int(np.searchsorted(t0, t, side="right") - 1)
        c = (t - t0[i]) / (t0[i + 1] - t0[i])
        if self.step:
            return v[i]
        if self.tr[i] != 1.0:
            c = _ease(c, float(self.tr[i]))
        if self.interp in (2, 4):  # cubic: Godot's Barry-Goldman in time
            pre = v[i - 1] if i > 0 else v[i]
            post = v[i + 2] if i + 2 < len(t0) else v[i + 1]
            to_t = t0[i + 1] - t0[i]
            pre_t = (t0[i - 1] - t0[i]) if i > 0 else 0.0
            post_t = (t0[i + 2] - t0[i]) if i + 2 < len(t0) else to_t
            return _cubic_in_time(v[i], v[i + 1], pre, post, c, to_t, pre_t, post_t)
        return self.lerp(v[i], v[i + 1], c)


def _cubic_in_time(a, b, pre, post, w, to_t, pre_t, post_t):
    def lerp(x, y, u):
        return x + (y - x) * u

    t = lerp(0.0, to_t, w)
    a1 = lerp(pre, a, 0.0 if pre_t == 0 else (t - pre_t) / -pre_t)
    a2 = lerp(a, b, 0.5 if to_t == 0 else t / to_t)
    a3 = lerp(b, post, 1.0 if post_t - to_t == 0 else (t - to_t) / (post_t - to_t))
    b1 = lerp(a1, a2, 0.0 if to_t - pre_t == 0 else (t - pre_t) / (to_t - pre_t))
    b2 = lerp(a2, a3, 1.0 if post_t == 0 else t / post_t)
    return lerp(b1, b2, 0.5 if to_t == 0 else t / to_t)


def detect(source: Source) -> bool:
    return source.starts_with(b"[gd_scene")


def import_tscn(source: Source, *, animation=None, fps=None) -> ImportResult:
    """Import a Godot ``.tscn`` scene (see the module docstring)."""
    path = source.path
    scene = Scene(source)
    warnings: list[str] = []
    skeleton = _skeleton(scene, warnings)
    bones = _bone_docs(scene, skeleton)
    parts, static_bone = _parts(scene, skeleton, warnings)
    _dropped_looks(scene, warnings)
    if static_bone is not None:
        bones.append({"name": static_bone, "parent": None, "length": 0.0})
    stem = file_stem(path.stem)
    rig = {
        "format": "ccm-rig",
        "version": 1,
        "name": stem,
        "note": (
            f"Imported from {scene.dialect.name} scene {path.name}: Skeleton2D "
            f"{'/'.join(skeleton.path)!r}, in skeleton space with y mirrored (Godot's y points "
            "down, ccm's up), so rotations change sign. Bind pose from the bones' rest "
            "transforms; parts in scene order (Godot's drawing order)."
        ),
        "bones": bones,
        "parts": parts,
    }
    anims = _convert_animations(scene, skeleton, animation, fps, warnings)
    return ImportResult(stem, rig, anims, warnings)


@dataclass
class _Skeleton:
    """The Skeleton2D being imported and its Bone2D tree, in file order.

    Attributes
    ----------
    path : the Skeleton2D's node path
    bone_paths : the Bone2D node paths below it
    names : the ccm bone names (unique), one per bone
    index : bone node path -> its index
    parent : index of each bone's parent bone (None for a root)
    bind_values, pose_values : (x, y, rotation_deg, sx, sy) per bone in ccm's
        axes, of the rest transform and of the pose the scene was saved in
    """

    path: tuple
    bone_paths: list[tuple]
    names: list[str]
    index: dict[tuple, int]
    parent: list[int | None]
    bind_values: list[tuple]
    pose_values: list[tuple]


def _skeleton(scene: Scene, warnings: list) -> _Skeleton:
    """The scene's first Skeleton2D and its bones' rest and saved values."""
    file = scene.file
    skeletons = [p for p in scene.order if scene.nodes[p]["type"] == "Skeleton2D"]
    if not skeletons:
        raise InputError("no Skeleton2D node: not a Godot 2D skeletal scene", file=file)
    skel = skeletons[0]
    if len(skeletons) > 1:
        warnings.append(
            "only the first Skeleton2D is imported; ignored: "
            + ", ".join(say("/".join(p)) for p in skeletons[1:])
        )
    skel_props = scene.nodes[skel]["props"]
    if skel_props.get("modification_stack") is not None or any(
        s.attrs.get("type", "").startswith("SkeletonModification") for s in scene.sub.values()
    ):
        warnings.append(
            "the Skeleton2D has modifications (IK, look-at, physics); ccm cannot represent "
            "them, they are ignored"
        )
    bone_paths = [
        p
        for p in scene.order
        if scene.nodes[p]["type"] == "Bone2D" and len(p) > len(skel) and p[: len(skel)] == skel
    ]
    if not bone_paths:
        raise InputError(f"Skeleton2D {'/'.join(skel)!r} has no Bone2D", file=file)
    names = unique_names([str(scene.nodes[p]["name"]) for p in bone_paths], "bone")
    index = {p: k for k, p in enumerate(bone_paths)}
    parent = []
    for p in bone_paths:
        q = p[:-1]
        while len(q) > len(skel) and q not in index:
            q = q[:-1]
        parent.append(index.get(q))
    rest = [MIRROR @ transform2d(scene.nodes[p]["props"].get("rest")) @ MIRROR for p in bone_paths]
    saved = [MIRROR @ node_matrix(scene.nodes[p]["props"]) @ MIRROR for p in bone_paths]
    bind_values, pose_values = [], []
    for k, name in enumerate(names):
        x, y, rot, sx, sy, skew = decompose2(rest[k])
        if skew > tol.SKEW:
            warnings.append(
                f"bone {say(name)}: its rest transform has skew; ccm cannot represent it"
            )
        bind_values.append((x, y, rot, sx, sy))
        x, y, rot, sx, sy, skew = decompose2(saved[k])
        if skew > tol.SKEW:
            warnings.append(f"bone {say(name)}: its saved pose has skew; ccm cannot represent it")
        pose_values.append((x, y, rot, sx, sy))
    return _Skeleton(skel, bone_paths, names, index, parent, bind_values, pose_values)


def _bone_docs(scene: Scene, skeleton: _Skeleton) -> list[dict]:
    """The rig's ``bones``: rest values, and lengths as Godot shows them."""
    names, parent = skeleton.names, skeleton.parent
    bones = []
    for k, name in enumerate(names):
        props = scene.nodes[skeleton.bone_paths[k]]["props"]
        kids = [c for c in range(len(names)) if parent[c] == k]
        if scene.dialect.godot3:
            length = float(props.get("default_length", 16.0))
        elif props.get("auto_calculate_length_and_angle", True) is False or not kids:
            length = float(props.get("length", 16.0))
        else:
            length = math.hypot(*skeleton.bind_values[kids[0]][:2])
        x, y, rot, sx, sy = skeleton.bind_values[k]
        bones.append(
            {
                "name": name,
                "parent": None if parent[k] is None else names[parent[k]],
                "x": clean(x),
                "y": clean(y),
                "rotation": clean(rot),
                "scale": [clean(sx), clean(sy)],
                "length": clean(abs(length)),
            }
        )
    return bones


def _parts(scene: Scene, skeleton: _Skeleton, warnings: list) -> tuple[list[dict], str | None]:
    """The rig's ``parts`` from the Polygon2D nodes skinned to the skeleton, and
    the name of the static bone that their unweighted vertices need (or None)."""
    skel_inv = np.linalg.inv(scene.global_matrix(skeleton.path))
    parts, labels = [], []
    static_bone = None
    for p in scene.order:
        node = scene.nodes[p]
        if node["type"] != "Polygon2D":
            continue
        polygon = _skinned_polygon(scene, p, skeleton, skel_inv, warnings)
        if polygon is None:
            continue
        pts2, weights, unbound, paths = polygon
        label = str(node["name"])
        if len(unbound) == len(pts2):
            # Godot draws such a polygon still, whatever the bones do: an import
            # that keeps it would look right at rest and be wrong in every frame.
            raise InputError(
                f"Polygon2D {say(label)} is skinned to the skeleton but none of its "
                f"{len(pts2)} vertices has a bone weight (its bone paths: "
                f"{', '.join(map(say, paths)) or 'none'})",
                file=scene.file,
            )
        if unbound:
            if static_bone is None:
                static_bone = unique_names(skeleton.names + ["static"], "bone")[-1]
            warnings.append(
                f"Polygon2D {say(label)}: {len(unbound)} of its {len(pts2)} vertices have no bone "
                f"weight (Godot leaves them unskinned); bound to a static bone {say(static_bone)}"
            )
            for i in unbound:
                weights[i] = {static_bone: 1.0}
        for part_label, part in _polygon_parts(scene, node, pts2, weights, warnings):
            labels.append(part_label)
            parts.append(part)
    if not parts:
        raise InputError("no Polygon2D skinned to the Skeleton2D", file=scene.file)
    for part, name in zip(parts, unique_names(labels, "part"), strict=True):
        part["name"] = name
    return parts, static_bone


def _skinned_polygon(scene: Scene, p: tuple, skeleton: _Skeleton, skel_inv, warnings):
    """A Polygon2D's vertices in ccm's skeleton space (n, 2), their weight maps
    (None where a vertex has no weight), the indices of those unweighted
    vertices and the bone paths it names; None (with a warning) for a polygon
    that is not imported."""
    node = scene.nodes[p]
    props = node["props"]
    label = str(node["name"])
    ref = props.get("skeleton")
    target = None if ref is None else scene.resolve(p, node_path(ref, f"Polygon2D {label!r}"))
    if target != skeleton.path or not props.get("bones"):
        warnings.append(f"Polygon2D {say(label)} is not skinned to the skeleton; skipped")
        return None
    pts = _points(props.get("polygon", Ctor("PackedVector2Array", ())))
    n = len(pts)
    if n < 3:
        warnings.append(f"Polygon2D {say(label)} has fewer than 3 vertices; skipped")
        return None
    ox, oy = _vec2(props.get("offset"))
    to_skel = skel_inv @ scene.global_matrix(p)
    local = np.column_stack([pts + [ox, oy], np.ones(n)])
    pts2 = (MIRROR @ to_skel @ local.T).T[:, :2]
    weights, unbound, missing, paths = _godot_weights(props["bones"], n, scene, skeleton)
    if missing:
        warnings.append(
            f"Polygon2D {say(label)}: weights for bone paths not in the skeleton ignored (as "
            f"Godot does): {', '.join(map(say, missing))}"
        )
    return pts2, weights, unbound, paths


def _polygon_parts(scene: Scene, node: dict, pts2, weights, warnings) -> list[tuple[str, dict]]:
    """(label, part) for each part a skinned Polygon2D gives: one per connected
    component of its ``polygons``, else its outline with the internal vertices."""
    props = node["props"]
    label = str(node["name"])
    n = len(pts2)
    polys = props.get("polygons") or []
    if not polys:
        internal = int(props.get("internal_vertex_count", 0))
        outline = list(range(n - internal))
        if len(outline) < 3:
            warnings.append(f"Polygon2D {label!r}: fewer than 3 outline vertices; skipped")
            return []
        tris = np.array(ear_clip(pts2[outline]), dtype=np.int64).reshape(-1, 3)
        return [(label, _part(pts2, weights, outline, list(range(n - internal, n)), tris))]
    tris = []
    for face in polys:
        idx = [int(i) for i in _floats(face)]
        if any(not 0 <= i < n for i in idx):
            raise InputError(f"Polygon2D {label!r}: polygons index out of range", file=scene.file)
        tris += [(idx[a], idx[b], idx[c]) for a, b, c in ear_clip(pts2[idx])]
    tris = np.array(tris, dtype=np.int64)
    used = np.unique(tris)
    if len(used) < n:
        warnings.append(f"Polygon2D {label!r}: {n - len(used)} vertices in no polygon dropped")
    comps = mesh_parts(tris, pts2, file=scene.file, what=f"Polygon2D {label!r}")
    out = []
    for c, comp in enumerate(comps):
        part_label = label if len(comps) == 1 else f"{label}_{c + 1}"
        if comp.holes:
            warnings.append(
                f"{part_label}: the mesh has {comp.holes + 1} boundary loops; the outline "
                "is the outer one, the holes' vertices are interior"
            )
        out.append((part_label, _part(pts2, weights, comp.outline, comp.interior, comp.triangles)))
    return out


#: Polygon2D properties that shape how it looks, not where its vertices go.
_TEXTURE = ("texture", "uv")
#: CanvasItem properties that change the drawing order, with their defaults.
_ORDER = {
    "z_index": 0,
    "z_as_relative": True,
    "show_behind_parent": False,
    "y_sort_enabled": False,
    "sort_enabled": False,
}


def _dropped_looks(scene: Scene, warnings) -> None:
    """One warning each for textures/UVs and for draw-order settings that the
    polygons have and ccm drops (it fills parts with flat colours, in order)."""
    polys = [p for p in scene.order if scene.nodes[p]["type"] == "Polygon2D"]
    textured = [
        scene.nodes[p]["name"]
        for p in polys
        if any(scene.nodes[p]["props"].get(k) for k in _TEXTURE)
    ]
    if textured:
        warnings.append(
            f"textures and UVs dropped (ccm fills parts with flat colours): "
            f"{', '.join(map(say, textured))}"
        )
    # The polygons and the nodes above them: any of them can reorder a subtree.
    above = {p[:k] for p in polys for k in range(1, len(p) + 1)}
    ordered = [
        "/".join(p)
        for p in scene.order
        if p in above
        and any(
            k in scene.nodes[p]["props"] and scene.nodes[p]["props"][k] != d
            for k, d in _ORDER.items()
        )
    ]
    if ordered:
        warnings.append(
            "draw order settings (z_index, show_behind_parent, y-sort) dropped: ccm draws parts "
            f"in scene order; they are set on {', '.join(map(say, ordered))}"
        )


def _convert_animations(scene: Scene, skeleton: _Skeleton, animation, fps, warnings) -> dict:
    """ccm-anim documents by file stem: every animation, or the one asked for."""
    anims = _animations(scene, warnings)
    chosen = select_animation(list(anims), animation, file=scene.file)
    stems = unique_names([file_stem(nm) for nm in anims], "animation")
    out: dict[str, dict] = {}
    for (nm, (sec, root)), st in zip(anims.items(), stems, strict=True):
        if nm in chosen:
            out[st] = _animation(scene, skeleton, nm, sec, root, fps, warnings)
    return out


def _part(pts2, weights, outline, interior, triangles) -> dict:
    part = {
        "name": None,
        "outline": [[clean(a), clean(b)] for a, b in pts2[outline]],
        "weights": [weights[i] for i in outline],
    }
    if interior:
        part["interior"] = [[clean(a), clean(b)] for a, b in pts2[interior]]
        part["interior_weights"] = [weights[i] for i in interior]
    part["triangles"] = np.asarray(triangles).tolist()
    return part


def _godot_weights(bones_prop, n, scene: Scene, skeleton: _Skeleton):
    """Per-vertex weights as Godot's Polygon2D computes them: bones in array
    order, each vertex keeping its four largest weights (ties to the earlier
    bone), normalized."""
    top = [[] for _ in range(n)]  # (weight, bone index), largest first
    missing, paths = [], []
    items = list(bones_prop)
    for e in range(0, len(items) - 1, 2):
        bone_path = node_path(items[e], f"bones[{e}]")
        w = _floats(items[e + 1])
        paths.append(bone_path)
        if len(w) != n:
            continue  # Godot skips arrays of the wrong length
        target = Scene.resolve(skeleton.path, bone_path)
        if target not in skeleton.index:
            if any(x != 0 for x in w):
                missing.append(bone_path)
            continue
        b = skeleton.index[target]
        for j in range(n):
            if w[j] == 0.0:
                continue
            lst = top[j]
            pos = next((k for k, (wk, _) in enumerate(lst) if wk < w[j]), len(lst))
            if pos < 4:
                lst.insert(pos, (w[j], b))
                del lst[4:]
    weights, unbound = [], []
    for j in range(n):
        if not top[j]:
            weights.append(None)
            unbound.append(j)
            continue
        pairs = [(skeleton.names[b], wk) for wk, b in top[j]]
        weights.append(normalize_weights(pairs, file=scene.file, what=f"vertex {j}"))
    return weights, unbound, missing, paths


def _animations(scene: Scene, warnings) -> dict:
    """Animation name -> (its section, the node path its tracks are relative to)."""
    out: dict = {}
    for p in scene.order:
        node = scene.nodes[p]
        if node["type"] != "AnimationPlayer":
            continue
        root_ref = node["props"].get("root_node")
        root = scene.resolve(p, ".." if root_ref is None else node_path(root_ref, "root_node"))
        libs = []
        for k, v in node["props"].items():
            if k == "libraries" and isinstance(v, dict):
                libs += list(v.items())
            elif k.startswith("libraries/"):
                libs.append((k[len("libraries/") :], v))
            elif k.startswith("anims/"):  # Godot 3, and 4.0 scenes converted from it
                full = k[len("anims/") :]
                out[full] = (scene.subresource(v, f"animation {full!r}"), root)
        for lib_name, ref in libs:
            lib = scene.subresource(ref, f"AnimationPlayer {node['name']!r} library")
            data = lib.props.get("_data", {})
            for anim_name, anim_ref in data.items():
                full = f"{lib_name}/{anim_name}" if lib_name else str(anim_name)
                out[full] = (scene.subresource(anim_ref, f"animation {full!r}"), root)
    if not out:  # animations that no player references: relative to the scene root
        for s in scene.sections:
            if s.tag == "sub_resource" and s.attrs.get("type") == "Animation":
                out[str(s.props.get("resource_name") or f"animation_{s.attrs.get('id')}")] = (s, ())
    return out


_CHANNEL = {
    "rotation": "rotation",
    "rotation_degrees": "rotation",
    "position": "translation",
    "scale": "scale",
}


def _animation(scene: Scene, skeleton: _Skeleton, name, sec, root, fps, warnings) -> dict:
    index, names = skeleton.index, skeleton.names
    bind_values, pose_values = skeleton.bind_values, skeleton.pose_values
    props = sec.props
    length = float(props.get("length", 1.0))
    loop = int(props.get("loop_mode", 0)) != 0 or props.get("loop") is True
    groups: dict[int, dict] = {}  # track index -> its properties
    for k, v in props.items():
        head, _, rest = k.partition("/")
        number, _, prop = rest.partition("/")
        if head == "tracks" and prop and number.isascii() and number.isdigit():
            groups.setdefault(int(number), {})[prop] = v
    ignored, channels = [], {}
    all_times = [length]
    for i in sorted(groups):
        g = groups[i]
        kind = g.get("type", "value")
        tpath = node_path(g.get("path"), f"animation {name!r}: track {i}")
        if not g.get("enabled", True):
            continue
        if kind != "value":
            ignored.append(f"{tpath} ({kind} track)")
            continue
        node_part, _, prop = tpath.partition(":")
        target = scene.resolve(root, node_part)
        if target not in index or prop not in _CHANNEL:
            ignored.append(tpath)
            continue
        keys = g.get("keys", {})
        times = _floats(keys.get("times", []))
        if not times:
            continue
        raw = keys.get("values", [])
        if prop in ("position", "scale"):
            vals = [list(_vec2(v)) for v in raw]
            if prop == "position":
                vals = [[vx, -vy] for vx, vy in vals]
        else:
            deg = [float(v) for v in raw]
            vals = [[-(math.degrees(v) if prop == "rotation" else v)] for v in deg]
        if len(vals) != len(times):
            raise InputError(
                f"animation {name!r}: track {i} has {len(times)} times and {len(vals)} values",
                file=scene.file,
            )
        trans = _floats(keys.get("transitions", [1.0] * len(times)))
        if len(trans) != len(times):  # Godot 3 and 4.0 may write none: linear
            trans = [1.0] * len(times)
        interp = int(g.get("interp", 1))
        update = int(keys.get("update", 0))
        if scene.dialect.godot3:
            if interp == 2:
                raise InputError(
                    f"animation {name!r}: track {i} ({say(tpath)}): Godot 3 cubic interpolation "
                    "is not imported (ccm reads Godot 4's); set the track to linear",
                    file=scene.file,
                )
            update = {2: 1, 3: 2}.get(update, update)  # trigger is discrete; capture
        step = update == 1 or interp == 0
        if update == 2:
            warnings.append(f"animation {name!r}: {say(tpath)}: capture mode treated as continuous")
        track = _Track(
            times, vals, trans, interp, step, angle=prop.startswith("rotation") and interp in (3, 4)
        )
        ch = (index[target], _CHANNEL[prop])
        if ch in channels:
            warnings.append(
                f"animation {name!r}: {say(tpath)}: a second track of one channel; the last wins"
            )
        channels[ch] = (track, loop and bool(g.get("loop_wrap", True)))
        all_times += times
    if ignored:
        warnings.append(
            f"animation {name!r}: {len(ignored)} tracks ignored (not a bone's rotation, position "
            f"or scale): {', '.join(map(say, ignored))}"
        )
    step_prop = props.get("step")
    if fps is not None:
        rate = float(fps)
    elif step_prop and abs(1 / float(step_prop) - round(1 / float(step_prop))) < tol.FPS_GRID:
        rate = float(round(1 / float(step_prop)))
    else:
        rate = detect_fps(all_times)
    check_frames(all_times, rate, file=scene.file, what=f"animation {name!r}")
    tracks: dict[str, dict] = {}
    resampled = False
    for k, bone in enumerate(names):
        out = {}
        for channel in ("rotation", "translation", "scale"):
            if (k, channel) in channels:
                track, wrap = channels[(k, channel)]
                keys, res = _keys(track, wrap, length, rate, channel, bind_values[k])
                resampled |= res
            else:
                keys = _constant(channel, bind_values[k], pose_values[k])
            if keys:
                out[channel] = keys
        if out:
            tracks[bone] = out
    if resampled:
        warnings.append(
            f"animation {name!r}: eased or cubic keys resampled at {rate:g} fps (ccm's curves "
            "cannot say them exactly)"
        )
    return {
        "format": "ccm-anim",
        "version": 1,
        "note": f"Imported from Godot animation {name!r}; offsets from the rest pose, y mirrored.",
        "fps": clean(rate),
        "duration": clean(length),
        "tracks": tracks,
    }


def _offset(channel, value, bind) -> list[float]:
    bx, by, brot, bsx, bsy = bind
    if channel == "rotation":
        return [float(value[0]) - brot]
    if channel == "translation":
        return [float(value[0]) - bx, float(value[1]) - by]
    return [float(value[0]) / bsx, float(value[1]) / bsy]


def _constant(channel, bind, pose):
    x, y, rot, sx, sy = pose
    off = _offset(
        channel, {"rotation": [rot], "translation": [x, y], "scale": [sx, sy]}[channel], bind
    )
    if channel == "rotation":
        off = [wrap_degrees(off[0])]
        if abs(off[0]) > tol.REST_OFFSET:
            return [key(0.0, off[0])]
        return None
    ref = 0.0 if channel == "translation" else 1.0
    if max(abs(off[0] - ref), abs(off[1] - ref)) > tol.REST_OFFSET:
        return [key(0.0, off)]
    return None


def _keys(track: _Track, wrap: bool, length: float, fps: float, channel, bind):
    """ccm keys for one Godot track; (keys, whether anything was resampled)."""
    t, v = list(track.t), [row for row in track.v]
    curve = "step" if track.step else "linear"
    # A looping track with wrap interpolates across the loop seam before its
    # first key and after its last; ccm holds there, so add the seam's values.
    if wrap and len(t) > 1:
        gap = (length - t[-1]) + t[0]
        if t[0] > tol.KEY_TIME:
            v0 = (
                v[-1] if track.step or gap <= 0 else track.lerp(v[-1], v[0], (length - t[-1]) / gap)
            )
            t, v = [0.0] + t, [v0] + v
        if t[-1] < length - tol.KEY_TIME:
            # continues from the last key towards the next cycle's first key
            v1 = (
                v[-1]
                if track.step or gap <= 0
                else track.lerp(v[-1], track.v[0], (length - t[-1]) / gap)
            )
            t, v = t + [length], v + [v1]
    resampled = False
    exact = track.step or (track.interp in (1, 3) and all(x == 1.0 for x in track.tr))
    if not exact:
        resampled = True
        grid = sorted(
            set(t) | {m / fps for m in range(math.ceil(t[0] * fps), math.floor(t[-1] * fps) + 1)}
        )
        full = track
        v = [full.value(x) if track.t[0] <= x <= track.t[-1] else _edge(x, t, v) for x in grid]
        t = grid
        curve = "linear"
    offs = [_offset(channel, row, bind) for row in v]
    if channel == "rotation":
        vals = [o[0] for o in offs]
        if track.angle:
            vals = unwrap_degrees(vals)
        return [key(tt, a, curve) for tt, a in zip(t, vals, strict=True)], resampled
    return [key(tt, o, curve) for tt, o in zip(t, offs, strict=True)], resampled


def _edge(x, t, v):
    """Value outside the original keys (the loop-seam keys added above): linear."""
    i = int(np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2))
    c = (x - t[i]) / (t[i + 1] - t[i]) if t[i + 1] > t[i] else 0.0
    return np.asarray(v[i]) + c * (np.asarray(v[i + 1]) - np.asarray(v[i]))


IMPORTER = Importer("Godot text scene", (".tscn",), detect, import_tscn)
