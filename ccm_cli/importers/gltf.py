"""glTF 2.0 import: a planar skinned mesh, its skin's joints as ccm bones and
the joints' animation channels as ccm tracks.

glTF skins a vertex ``v`` (mesh space) as ``Σ w_j inv(G_mesh) G_j IBM_j v``
(the Khronos skinning formula, G the nodes' global matrices, IBM the inverse
bind matrices). ccm skins as ``Σ w_j W_j B_j⁻¹ v`` (docs/method.md) in a plane. So
the ccm plane is the mesh's plane in mesh space (an orthonormal basis ``u, v,
n``, ``n`` the side the triangles face), the bind matrices are ``B_j =
inv(IBM_j)`` and the posed ones ``W_j = inv(G_mesh) G_j``, both seen in that
plane. Each joint's frame is first turned by a fixed rotation ``C_j`` so that
its local z axis is the one that maps onto ``n``: the 3D frames then act on the
plane as 2D affine maps (their xy blocks), whatever axis convention the
exporter used. ``C_j`` cancels in ``W_j B_j⁻¹``, so the skinning is exact.

ccm's bones carry local values ``T R S`` relative to the parent joint; the
bind values come from ``inv(B_parent) B_j`` and every key of the animation is
the posed local transform, decomposed the same way, minus (rotation,
translation) or divided by (scale) the bind values (docs/method.md §1). A planar joint
rotation maps to an angle that is linear in the slerp parameter, so LINEAR
rotation keys stay linear (unwrapped the short way, as slerp goes); LINEAR
translation and scale are affine images of glTF's; STEP stays step;
CUBICSPLINE translation and scale become Bézier easings where ccm can say the
Hermite segment exactly (x1 = 1/3, x2 = 2/3 makes the easing's time linear),
and everything else is resampled at the frame rate.
"""

from __future__ import annotations

import math

import numpy as np

from ccm_cli import limits, tol
from ccm_cli.errors import InputError
from ccm_cli.importers import Importer, ImportResult, key, select_animation
from ccm_cli.importers.mesh import (
    check_frames,
    clean,
    decompose2,
    detect_fps,
    file_stem,
    mesh_parts,
    normalize_weights,
    unique_names,
    unwrap_degrees,
    wrap_degrees,
)
from ccm_cli.importers.source import (
    Source,
    decode_data_uri,
    limit_bytes,
    read_relative,
    short,
)

_DTYPE = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# ---------------------------------------------------------------------------
# Reading the file.


class Document:
    """A parsed glTF: the JSON and its buffers, with typed accessor reads.

    Parameters
    ----------
    source : the file imported (buffers' relative URIs are relative to it)
    doc : its JSON value
    bin_chunk : a .glb's BIN chunk, which a buffer without a uri refers to
    """

    def __init__(self, source: Source, doc, *, bin_chunk: bytes | None = None):
        self.source = source
        self.path = source.path
        self.file = source.file
        self.json = doc
        if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
            raise InputError("not a glTF file (no 'asset' object)", file=self.file)
        version = str(doc["asset"].get("version", ""))
        if not version.startswith("2."):
            raise InputError(f"glTF version {version!r}, expected 2.x", file=self.file)
        self.buffers = [self._buffer(i, b, bin_chunk) for i, b in enumerate(self.get("buffers"))]

    def _buffer(self, i: int, buf: dict, bin_chunk: bytes | None) -> bytes:
        uri = buf.get("uri")
        where = f"buffers[{i}]"
        if uri is None:
            if bin_chunk is None:
                raise InputError(f"{where}: no uri and no GLB binary chunk", file=self.file)
            return bin_chunk
        if isinstance(uri, str) and uri.startswith("data:"):
            return decode_data_uri(uri, file=self.file, what=where)
        return read_relative(self.source, uri, what=where)

    def get(self, name: str) -> list:
        value = self.json.get(name, [])
        if not isinstance(value, list):
            raise InputError(f"{name}: expected an array", file=self.file)
        return value

    def item(self, name: str, index) -> dict:
        items = self.get(name)
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise InputError(f"{name}[{index}]: no such entry", file=self.file)
        return items[index]

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as a float64 (count, components) array
        (normalized integers scaled to [0, 1] / [-1, 1]).

        Its offsets, count and stride are checked against its buffer view and
        buffer before anything is allocated, so that a count of 10**12 is
        refused at once rather than tried."""
        return self._read(self.item("accessors", index), f"accessors[{index}]")

    def _read(self, acc: dict, where: str) -> np.ndarray:
        ctype, kind = acc.get("componentType"), acc.get("type")
        if ctype not in _DTYPE or kind not in _NCOMP:
            what = "componentType" if ctype not in _DTYPE else "type"
            raise InputError(
                f"{where}: missing or unknown {what} {acc.get(what)!r}", file=self.file
            )
        dtype = np.dtype(_DTYPE[ctype]).newbyteorder("<")
        ncomp = _NCOMP[kind]
        if kind in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise InputError(f"{where}: padded small-integer matrices unsupported", file=self.file)
        count = self._whole(acc.get("count"), f"{where}.count")
        elem = dtype.itemsize * ncomp
        if "bufferView" in acc:
            data, start, stride = self._span(acc, where, count, elem)
            out = np.empty((count, ncomp), dtype=np.float64)
            for c in range(ncomp):
                out[:, c] = np.ndarray(
                    (count,),
                    dtype=dtype,
                    buffer=data,
                    offset=start + c * dtype.itemsize,
                    strides=(stride,),
                )
        else:
            # Zeros (and perhaps sparse values): no buffer bounds the count, so
            # the file size limit does, as if the zeros were stored.
            if count * elem > limit_bytes():
                size = f"{count * elem / 1e6:.4g} MB of zeros"
                raise InputError(
                    f"{where}: count {count} without a buffer view: "
                    + limits.FILE_MB.message(None, shown=size),
                    file=self.file,
                )
            out = np.zeros((count, ncomp), dtype=np.float64)
        sparse = acc.get("sparse")
        if sparse:
            out = self._sparse(sparse, out, where, ctype, kind)
        if acc.get("normalized") and ctype in _NORM:
            out = np.maximum(out / _NORM[ctype], -1.0)
        if not np.all(np.isfinite(out)):
            raise InputError(f"{where}: not finite", file=self.file)
        return out

    def _sparse(self, sparse: dict, out: np.ndarray, where: str, ctype, kind) -> np.ndarray:
        """A copy of ``out`` with a sparse accessor's values substituted (raw
        integers, as ``out`` holds them: normalization comes after)."""
        n = self._whole(sparse.get("count"), f"{where}.sparse.count")
        if n > len(out):
            raise InputError(
                f"{where}.sparse.count: {n}, more than the accessor's count {len(out)}",
                file=self.file,
            )
        indices, values = sparse["indices"], sparse["values"]
        if indices.get("componentType") not in (5121, 5123, 5125):
            raise InputError(
                f"{where}.sparse.indices: componentType {indices.get('componentType')!r}, "
                "expected an unsigned integer type",
                file=self.file,
            )
        part = {"count": n, "type": "SCALAR", "componentType": indices["componentType"]}
        part |= {"bufferView": indices["bufferView"], "byteOffset": indices.get("byteOffset", 0)}
        idx = self._read(part, f"{where}.sparse.indices")[:, 0].astype(np.int64)
        if idx.size and idx.max() >= len(out):
            raise InputError(
                f"{where}.sparse.indices: index {idx.max()} past the count {len(out)}",
                file=self.file,
            )
        part = {"count": n, "type": kind, "componentType": ctype}
        part |= {"bufferView": values["bufferView"], "byteOffset": values.get("byteOffset", 0)}
        out = out.copy()
        out[idx] = self._read(part, f"{where}.sparse.values")
        return out

    def _span(self, acc: dict, where: str, count: int, elem: int) -> tuple[bytes, int, int]:
        """The buffer of an accessor's elements, the first one's byte offset in
        it and the stride, checked: the elements lie within the buffer view, and
        the view within its buffer."""
        index = acc["bufferView"]
        view = self.item("bufferViews", index)
        at = f"bufferViews[{index}]"
        b = view.get("buffer")
        if isinstance(b, bool) or not isinstance(b, int) or not 0 <= b < len(self.buffers):
            raise InputError(f"{at}.buffer: no such buffer {short(repr(b))}", file=self.file)
        data = self.buffers[b]
        view_start = self._whole(view.get("byteOffset", 0), f"{at}.byteOffset")
        view_length = self._whole(view.get("byteLength"), f"{at}.byteLength")
        if view_start + view_length > len(data):
            raise InputError(
                f"{at}: bytes {view_start} to {view_start + view_length}, past the end of "
                f"buffers[{b}] ({len(data)} bytes)",
                file=self.file,
            )
        offset = self._whole(acc.get("byteOffset", 0), f"{where}.byteOffset")
        stride = view.get("byteStride") or elem
        stride = self._whole(stride, f"{at}.byteStride")
        if stride < elem:
            raise InputError(
                f"{at}.byteStride: {stride}, less than an element of {where} ({elem} bytes)",
                file=self.file,
            )
        end = offset + (stride * (count - 1) + elem if count else 0)
        if end > view_length:
            raise InputError(
                f"{where}: reads past its buffer view ({count} elements of {elem} bytes, "
                f"{stride} apart, from byte {offset}: to byte {end} of {view_length})",
                file=self.file,
            )
        return data, view_start + offset, stride

    def _whole(self, value, where: str) -> int:
        """``value`` as an int >= 0 (a whole float too), else an error at ``where``."""
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(
                f"{where}: {short(repr(value))}, expected a whole number >= 0", file=self.file
            )
        return value


# ---------------------------------------------------------------------------
# Node transforms.


def quat_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a glTF quaternion ``[x, y, z, w]`` (normalized here)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs_matrix(t, q, s) -> np.ndarray:
    """``T · R · S`` as a (4, 4) matrix."""
    m = np.eye(4)
    m[:3, :3] = quat_matrix(q) * np.asarray(s, dtype=np.float64)[None, :]
    m[:3, 3] = t
    return m


class Nodes:
    """The node hierarchy: static local matrices, parents and globals."""

    def __init__(self, doc: Document):
        self.doc = doc
        self.nodes = doc.get("nodes")
        self.parent: dict[int, int] = {}
        for i in range(len(self.nodes)):
            for c in self.children(i):
                if c in self.parent:
                    raise InputError(
                        f"nodes[{c}] is a child of both nodes[{self.parent[c]}] and nodes[{i}]; "
                        "glTF nodes form trees",
                        file=doc.file,
                    )
                self.parent[c] = i
        self._check_acyclic()

    def children(self, i: int) -> list[int]:
        """The indices of node ``i``'s children, checked."""
        kids = self.nodes[i].get("children", [])
        if not isinstance(kids, list):
            raise InputError(f"nodes[{i}].children: expected an array", file=self.doc.file)
        for c in kids:
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < len(self.nodes):
                raise InputError(f"nodes[{i}]: bad child {short(repr(c))}", file=self.doc.file)
        return kids

    def _check_acyclic(self) -> None:
        # With one parent each, a cycle is a loop of parent links; walking up
        # from every node, each visited once, finds it (else every walk up the
        # tree, and the depth-first order, would go round for ever).
        done: set[int] = set()
        for start in range(len(self.nodes)):
            path: list[int] = []
            on_path: set[int] = set()
            i = start
            while i is not None and i not in done:
                if i in on_path:
                    loop = path[path.index(i) :][::-1]  # parent -> child
                    loop.append(loop[0])
                    shown = " -> ".join(f"nodes[{j}]" for j in loop[:6])
                    more = " -> ..." if len(loop) > 6 else ""
                    raise InputError(
                        f"the node hierarchy has a cycle: {shown}{more}", file=self.doc.file
                    )
                path.append(i)
                on_path.add(i)
                i = self.parent.get(i)
            done.update(path)

    def trs(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        node = self.nodes[i]
        return (
            np.asarray(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64),
            np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64),
            np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64),
        )

    def local(self, i: int) -> np.ndarray:
        node = self.nodes[i]
        if "matrix" in node:
            return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
        return trs_matrix(*self.trs(i))

    def chain(self, top: int | None, bottom: int) -> np.ndarray:
        """Product of the local matrices of the nodes strictly below ``top``
        down to and excluding ``bottom`` (``top`` None: from the root)."""
        m = np.eye(4)
        i = self.parent.get(bottom)
        while i is not None and i != top:
            m = self.local(i) @ m
            i = self.parent.get(i)
        if i != top:
            raise InputError(f"nodes[{bottom}] is not below nodes[{top}]", file=self.doc.file)
        return m

    def global_(self, i: int) -> np.ndarray:
        return self.chain(None, i) @ self.local(i)

    def name(self, i: int) -> str:
        return str(self.nodes[i].get("name", ""))

    def order(self) -> list[int]:
        """Nodes of the default scene (or all roots), depth first."""
        if self.doc.get("scenes"):
            scene = self.doc.item("scenes", self.doc.json.get("scene", 0))
            roots = list(scene.get("nodes", []))
            for r in roots:
                if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r < len(self.nodes):
                    raise InputError(f"scene: no such node {short(repr(r))}", file=self.doc.file)
        else:
            roots = [i for i in range(len(self.nodes)) if i not in self.parent]
        out, seen, stack = [], set(), list(reversed(roots))
        while stack:
            i = stack.pop()
            if i in seen:  # a root listed twice, or a root below another one
                continue
            seen.add(i)
            out.append(i)
            stack.extend(reversed(self.children(i)))
        return out


def _align_z(a: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking e_z to the unit vector ``a``: a signed axis
    permutation when ``a`` is an axis (so scale channels stay per-axis), else
    the shortest rotation."""
    e = np.eye(3)
    for k in range(3):
        for sign in (1.0, -1.0):
            if abs(a[k] - sign) < tol.AXIS_SNAP:
                if k == 2:
                    return np.eye(3) if sign > 0 else np.diag([1.0, -1.0, -1.0])
                if k == 0:
                    cols = (e[1], e[2], e[0]) if sign > 0 else (e[2], e[1], -e[0])
                else:
                    cols = (e[2], e[0], e[1]) if sign > 0 else (e[0], e[2], -e[1])
                return np.column_stack(cols)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, a)
    s, c = np.linalg.norm(axis), float(np.dot(z, a))
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _block(m: np.ndarray) -> np.ndarray:
    """The 2D affine (3, 3) that a plane-preserving 4x4 matrix is on xy."""
    return np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0.0, 0.0, 1.0]])


def _off_plane(m: np.ndarray) -> float:
    scale = max(np.abs(m[:3, :3]).max(), tol.TINY)
    return float(max(abs(m[0, 2]), abs(m[1, 2]), abs(m[2, 0]), abs(m[2, 1])) / scale)


def plane_basis(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The best-fit plane of ``points`` (n, 3).

    Returns ``Q`` (3, 3) with rows ``u, v, n`` (right-handed; ``n`` the side
    the triangles face, ``v`` the glTF up axis +y projected, else +z), the
    largest distance from the plane and the bounding-box diagonal."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre)
    n = vt[2] / np.linalg.norm(vt[2])
    for k in range(3):
        if abs(abs(n[k]) - 1) < tol.NORMAL_SNAP:
            n = np.sign(n[k]) * np.eye(3)[k]
    p = points[tris]
    facing = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]).sum(axis=0)
    if float(np.dot(facing, n)) < 0:
        n = -n
    up = np.array([0.0, 1.0, 0.0])
    v = up - np.dot(up, n) * n
    if np.linalg.norm(v) < tol.UP_PARALLEL:
        up = np.array([0.0, 0.0, 1.0])
        v = up - np.dot(up, n) * n
    v /= np.linalg.norm(v)
    u = np.cross(v, n)
    q = np.array([u, v, n])
    q[np.abs(q) < tol.BASIS_ZERO] = 0.0
    dist = float(np.abs((points - centre) @ n).max())
    size = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    return q, dist, size


# ---------------------------------------------------------------------------
# Mesh and skin.


def _triangles(prim: dict, doc: Document, n: int, where: str, warnings: list) -> np.ndarray:
    mode = prim.get("mode", 4)
    idx = (
        doc.accessor(prim["indices"])[:, 0].astype(np.int64)
        if "indices" in prim
        else np.arange(n, dtype=np.int64)
    )
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise InputError(f"{where}: index out of range", file=doc.file)
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:
        tris = [
            (idx[i], idx[i + 1], idx[i + 2]) if i % 2 == 0 else (idx[i + 1], idx[i], idx[i + 2])
            for i in range(len(idx) - 2)
        ]
        return np.array(tris, dtype=np.int64).reshape(-1, 3)
    if mode == 6:
        tris = [(idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1)]
        return np.array(tris, dtype=np.int64).reshape(-1, 3)
    return np.zeros((0, 3), dtype=np.int64)


class _Primitive:
    def __init__(self, points, weights, tris, label):
        self.points, self.weights, self.tris, self.label = points, weights, tris, label


def _read_primitives(doc, mesh_index, joint_names, warnings) -> list[_Primitive]:
    mesh = doc.item("meshes", mesh_index)
    mesh_name = mesh.get("name") or f"mesh{mesh_index}"
    prims = []
    for p, prim in enumerate(mesh.get("primitives", [])):
        where = f"meshes[{mesh_index}].primitives[{p}]"
        attrs = prim.get("attributes", {})
        if prim.get("mode", 4) not in (4, 5, 6):
            warnings.append(f"{where}: not triangles (mode {prim.get('mode')}); skipped")
            continue
        if "POSITION" not in attrs:
            raise InputError(f"{where}: no POSITION attribute", file=doc.file)
        if "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
            raise InputError(f"{where}: no JOINTS_0/WEIGHTS_0 (not skinned)", file=doc.file)
        if prim.get("targets"):
            warnings.append(f"{where}: morph targets ignored (ccm has no blend shapes)")
        pos = doc.accessor(attrs["POSITION"])
        n = len(pos)
        sets = []
        k = 0
        while f"JOINTS_{k}" in attrs and f"WEIGHTS_{k}" in attrs:
            j = doc.accessor(attrs[f"JOINTS_{k}"]).astype(np.int64)
            w = doc.accessor(attrs[f"WEIGHTS_{k}"])
            if len(j) != n or len(w) != n:
                raise InputError(
                    f"{where}: JOINTS_{k}/WEIGHTS_{k} count != POSITION count", file=doc.file
                )
            sets.append((j, w))
            k += 1
        weights = []
        for i in range(n):
            pairs = []
            for j, w in sets:
                for c in range(j.shape[1]):
                    if w[i, c] > 0:
                        if not 0 <= j[i, c] < len(joint_names):
                            raise InputError(
                                f"{where}: vertex {i} names joint {j[i, c]}, "
                                f"the skin has {len(joint_names)}",
                                file=doc.file,
                            )
                        pairs.append((joint_names[j[i, c]], w[i, c]))
            weights.append(normalize_weights(pairs, file=doc.file, what=f"{where}: vertex {i}"))
        tris = _triangles(prim, doc, n, where, warnings)
        # Weld vertices split only for UVs/normals (same position, same weights),
        # so that seams do not become boundary loops.
        keyed: dict = {}
        remap = np.empty(n, dtype=np.int64)
        for i in range(n):
            k2 = (tuple(pos[i]), tuple(sorted(weights[i].items())))
            remap[i] = keyed.setdefault(k2, len(keyed))
        keep = [None] * len(keyed)
        for i in range(n):
            if keep[remap[i]] is None:
                keep[remap[i]] = i
        if len(keyed) < n:
            warnings.append(f"{where}: {n - len(keyed)} duplicated vertices (seams) welded")
        label = mesh_name if len(mesh.get("primitives", [])) == 1 else f"{mesh_name}_{p}"
        prims.append(
            _Primitive(
                pos[keep], [weights[i] for i in keep], remap[tris] if len(tris) else tris, label
            )
        )
    if not prims:
        raise InputError(
            f"meshes[{mesh_index}] ({mesh_name}): no triangle primitives", file=doc.file
        )
    return prims


# ---------------------------------------------------------------------------
# The importer.


class _Skin:
    """Joint frames in the ccm plane and the maps from glTF channel values to
    ccm's local bone values."""

    def __init__(self, doc, nodes, mesh_node, skin_index, q, warnings):
        self.doc, self.nodes, self.warnings = doc, nodes, warnings
        skin = doc.item("skins", skin_index)
        self.joints = list(skin.get("joints", []))
        if not self.joints:
            raise InputError(f"skins[{skin_index}]: no joints", file=doc.file)
        nj = len(self.joints)
        if "inverseBindMatrices" in skin:
            ibm = doc.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
            if len(ibm) != nj:
                raise InputError(
                    f"skins[{skin_index}]: {len(ibm)} inverse bind matrices for {nj} joints",
                    file=doc.file,
                )
        else:
            ibm = np.repeat(np.eye(4)[None], nj, axis=0)
        self.names = unique_names([nodes.name(j) for j in self.joints], "joint")
        self.index = {node: k for k, node in enumerate(self.joints)}
        q4 = np.eye(4)
        q4[:3, :3] = q
        n = q[2]
        # Parent joint: nearest ancestor node that is a joint of this skin.
        self.parent: list[int | None] = []
        for node in self.joints:
            p = nodes.parent.get(node)
            while p is not None and p not in self.index:
                p = nodes.parent.get(p)
            self.parent.append(None if p is None else self.index[p])
        self.align = []
        self.bind2 = []
        for k in range(nj):
            frame = np.linalg.inv(ibm[k])
            a = np.linalg.solve(frame[:3, :3], n)
            c4 = np.eye(4)
            c4[:3, :3] = _align_z(a / np.linalg.norm(a))
            self.align.append(c4)
            f = q4 @ frame @ c4
            if _off_plane(f) > tol.IN_PLANE:
                raise InputError(
                    f"skin joint {self.names[k]!r}: its bind frame (inverse bind matrix) does not "
                    "map the mesh plane onto itself",
                    file=doc.file,
                )
            self.bind2.append(_block(f))
        mesh_inv = np.linalg.inv(nodes.global_(mesh_node))
        self.prefix = []
        for k, node in enumerate(self.joints):
            p = self.parent[k]
            if p is None:
                self.prefix.append(q4 @ mesh_inv @ nodes.chain(None, node))
            else:
                self.prefix.append(np.linalg.inv(self.align[p]) @ nodes.chain(self.joints[p], node))
        self.bind_values = []
        for k in range(nj):
            p = self.parent[k]
            local = self.bind2[k] if p is None else np.linalg.inv(self.bind2[p]) @ self.bind2[k]
            x, y, rot, sx, sy, skew = decompose2(local)
            if skew > tol.SKEW:
                warnings.append(
                    f"joint {self.names[k]!r}: its bind pose has skew (non-uniform scale of a "
                    "rotated parent); ccm cannot represent skew, dropped"
                )
            self.bind_values.append((x, y, rot, sx, sy))
        self._warned_plane: set[int] = set()

    def local_values(self, k: int, t=None, r=None, s=None) -> tuple:
        """ccm local values (x, y, rotation, sx, sy) of joint ``k`` with its
        node's translation/rotation/scale replaced where given."""
        t0, r0, s0 = self.nodes.trs(self.joints[k])
        m = (
            self.prefix[k]
            @ trs_matrix(t0 if t is None else t, r0 if r is None else r, s0 if s is None else s)
            @ self.align[k]
        )
        if _off_plane(m) > tol.IN_PLANE and k not in self._warned_plane:
            self._warned_plane.add(k)
            self.warnings.append(
                f"joint {self.names[k]!r}: animated out of the mesh plane; projected onto it"
            )
        return decompose2(_block(m))[:5]

    def offset(self, k: int, path: str, value) -> list[float]:
        """The ccm pose offset of joint ``k`` for one glTF channel value."""
        x, y, rot, sx, sy = self.local_values(
            k, **{{"translation": "t", "rotation": "r", "scale": "s"}[path]: value}
        )
        bx, by, brot, bsx, bsy = self.bind_values[k]
        if path == "translation":
            return [x - bx, y - by]
        if path == "rotation":
            return [rot - brot]
        return [sx / bsx, sy / bsy]


def _sampler_eval(interp, times, out, t, path):
    """glTF sampler value at time ``t`` (clamped), per the glTF 2.0 spec."""
    k = len(times)
    vals = out[1::3] if interp == "CUBICSPLINE" else out
    if t <= times[0] or k == 1:
        return vals[0]
    if t >= times[-1]:
        return vals[-1]
    i = int(np.searchsorted(times, t, side="right") - 1)
    dt = times[i + 1] - times[i]
    u = (t - times[i]) / dt
    if interp == "STEP":
        return vals[i]
    if interp == "CUBICSPLINE":
        a, b = out[3 * (i + 1)], out[3 * i + 2]
        u2, u3 = u * u, u * u * u
        v = (
            (2 * u3 - 3 * u2 + 1) * vals[i]
            + (u3 - 2 * u2 + u) * dt * b
            + (-2 * u3 + 3 * u2) * vals[i + 1]
            + (u3 - u2) * dt * a
        )
        return v / np.linalg.norm(v) if path == "rotation" else v
    if path == "rotation":
        q0, q1 = vals[i] / np.linalg.norm(vals[i]), vals[i + 1] / np.linalg.norm(vals[i + 1])
        d = float(np.dot(q0, q1))
        if d < 0:
            q1, d = -q1, -d
        if d > 1 - tol.SLERP_LINEAR:
            v = q0 + u * (q1 - q0)
            return v / np.linalg.norm(v)
        th = math.acos(min(d, 1.0))
        return (math.sin((1 - u) * th) * q0 + math.sin(u * th) * q1) / math.sin(th)
    return vals[i] + u * (vals[i + 1] - vals[i])


def _bezier_for(dv, p1, p2) -> tuple[float, float] | None:
    """(y1, y2) of an easing whose Bézier controls are ``v0 + y1·dv`` and
    ``v0 + y2·dv`` for every component, given the control offsets
    ``p1 = P1 - v0`` and ``p2 = v1 - P2``; None if no common pair exists."""
    scale = max(float(np.abs(dv).max()), float(np.abs(p1).max()), float(np.abs(p2).max()), tol.TINY)
    big = np.abs(dv) > tol.BEZIER_FIT * scale
    if not big.any():
        return None
    y1 = p1[big] / dv[big]
    y2 = 1.0 - p2[big] / dv[big]
    if np.ptp(y1) > tol.BEZIER_FIT or np.ptp(y2) > tol.BEZIER_FIT:
        return None
    if (
        np.abs(p1[~big]).max(initial=0.0) > tol.BEZIER_FIT * scale
        or np.abs(p2[~big]).max(initial=0.0) > tol.BEZIER_FIT * scale
    ):
        return None
    return float(y1[0]), float(y2[0])


def _convert_channel(skin: _Skin, k: int, path: str, times, out, interp, fps, notes) -> list[dict]:
    """ccm keys (offsets) for one glTF channel."""
    vals = out[1::3] if interp == "CUBICSPLINE" else out
    f = [skin.offset(k, path, v) for v in vals]
    pts: list[tuple[float, list[float], object]] = []
    for i, t in enumerate(times):
        curve = "step" if interp == "STEP" else "linear"
        extra: list[tuple[float, list[float]]] = []
        if interp == "CUBICSPLINE" and i + 1 < len(times):
            dt = times[i + 1] - times[i]
            exact = None
            if path != "rotation":
                # The offset is an affine (translation) or linear (scale) image of
                # the glTF value: map the Hermite tangents through its linear part.
                base = np.zeros(3) if path == "translation" else np.ones(3)
                f0 = np.array(skin.offset(k, path, base))
                jac = np.column_stack(
                    [np.array(skin.offset(k, path, base + np.eye(3)[c])) - f0 for c in range(3)]
                )
                b_out, a_in = out[3 * i + 2], out[3 * (i + 1)]
                dv = np.array(f[i + 1]) - np.array(f[i])
                exact = _bezier_for(dv, jac @ b_out * dt / 3, jac @ a_in * dt / 3)
                if (
                    exact is None
                    and np.abs(jac @ b_out).max() < tol.ZERO_TANGENT
                    and np.abs(jac @ a_in).max() < tol.ZERO_TANGENT
                ):
                    exact = (0.0, 1.0)
            if exact is not None:
                curve = [1 / 3, exact[0], 2 / 3, exact[1]]
            else:
                m0 = math.floor(times[i] * fps) + 1
                m1 = math.ceil(times[i + 1] * fps) - 1
                for m in range(m0, m1 + 1):
                    tm = m / fps
                    if times[i] + tol.KEY_TIME < tm < times[i + 1] - tol.KEY_TIME:
                        extra.append(
                            (tm, skin.offset(k, path, _sampler_eval(interp, times, out, tm, path)))
                        )
                notes.add(path)
        pts.append((t, f[i], curve))
        pts.extend((tm, v, "linear") for tm, v in extra)
    if path == "rotation":
        angles = unwrap_degrees([v[0] for _, v, _ in pts])
        return [key(t, a, c) for (t, _, c), a in zip(pts, angles, strict=True)]
    return [key(t, v, c) for t, v, c in pts]


def _time(x: float) -> float:
    """A float32 key time as the shortest decimal that reads back to it."""
    return float(str(np.float32(x)))


def _constant_offset(skin: _Skin, k: int, path: str, size: float):
    t, r, s = skin.nodes.trs(skin.joints[k])
    value = {"translation": t, "rotation": r, "scale": s}[path]
    off = skin.offset(k, path, value)
    if path == "translation" and max(abs(off[0]), abs(off[1])) > tol.REST_OFFSET * size:
        return [key(0.0, off)]
    if path == "rotation" and abs(wrap_degrees(off[0])) > tol.REST_OFFSET:
        return [key(0.0, wrap_degrees(off[0]))]
    if path == "scale" and max(abs(off[0] - 1), abs(off[1] - 1)) > tol.REST_OFFSET:
        return [key(0.0, off)]
    return None


def detect(source: Source) -> bool:
    doc = source.json_object()
    return doc is not None and isinstance(doc.get("asset"), dict)


def import_gltf(source: Source, *, animation=None, fps=None) -> ImportResult:
    """Import a ``.gltf`` file (see the module docstring)."""
    doc = Document(source, source.json("glTF JSON"))
    return import_document(doc, animation, fps)


def import_document(doc: Document, animation=None, fps=None) -> ImportResult:
    """Import a glTF document, read from a ``.gltf`` or a ``.glb``."""
    path = doc.path
    warnings: list[str] = []
    nodes = Nodes(doc)
    order = nodes.order()
    skinned = [i for i in order if "mesh" in nodes.nodes[i] and "skin" in nodes.nodes[i]]
    if not skinned:
        if any("mesh" in nodes.nodes[i] for i in order):
            raise InputError("no skinned mesh: the meshes have no skin", file=doc.file)
        raise InputError("no mesh in the scene", file=doc.file)
    mesh_node = skinned[0]
    if len(skinned) > 1:
        others = ", ".join(nodes.name(i) or f"nodes[{i}]" for i in skinned[1:])
        warnings.append(f"only the first skinned mesh is imported; ignored: {others}")
    node = nodes.nodes[mesh_node]
    mesh_index = node["mesh"]
    mesh_label = doc.item("meshes", mesh_index).get("name") or f"mesh{mesh_index}"
    skin_json = doc.item("skins", node["skin"])
    joint_nodes = list(skin_json.get("joints", []))
    joint_names = unique_names([nodes.name(j) for j in joint_nodes], "joint")
    prims = _read_primitives(doc, mesh_index, joint_names, warnings)

    all_pts = np.concatenate([p.points for p in prims])
    all_tris = np.concatenate(
        [
            p.tris + off
            for p, off in zip(
                prims, np.cumsum([0] + [len(p.points) for p in prims])[:-1], strict=True
            )
        ]
    )
    q, dist, size = plane_basis(all_pts, all_tris)
    if size == 0 or dist > tol.PLANAR * size:
        raise InputError(
            f"mesh {mesh_label!r} is not planar: its vertices lie up to {dist:.6g} from their "
            f"best-fit plane (mesh size {size:.6g}); ccm rigs are 2D",
            file=doc.file,
        )
    skin = _Skin(doc, nodes, mesh_node, node["skin"], q, warnings)

    # Parts: one per connected component of each primitive.
    part_docs, labels = [], []
    for prim in prims:
        pts2 = (prim.points @ q.T)[:, :2]
        used = np.unique(prim.tris)
        if len(used) < len(prim.points):
            warnings.append(
                f"{prim.label}: {len(prim.points) - len(used)} vertices in no triangle dropped"
            )
        comps = mesh_parts(prim.tris, pts2, file=doc.file, what=f"mesh {prim.label!r}")
        for c, comp in enumerate(comps):
            labels.append(prim.label if len(comps) == 1 else f"{prim.label}_{c + 1}")
            if comp.holes:
                warnings.append(
                    f"{labels[-1]}: the mesh has {comp.holes + 1} boundary loops; the outline is "
                    "the outer one, the holes' vertices are interior"
                )
            part = {
                "name": None,
                "outline": [[clean(a), clean(b)] for a, b in pts2[comp.outline]],
                "weights": [prim.weights[i] for i in comp.outline],
            }
            if comp.interior:
                part["interior"] = [[clean(a), clean(b)] for a, b in pts2[comp.interior]]
                part["interior_weights"] = [prim.weights[i] for i in comp.interior]
            part["triangles"] = comp.triangles.tolist()
            part_docs.append(part)
    for part, name in zip(part_docs, unique_names(labels, "part"), strict=True):
        part["name"] = name

    bones = []
    origins = [b[:2] for b in skin.bind_values]
    for k, name in enumerate(skin.names):
        x, y, rot, sx, sy = skin.bind_values[k]
        kids = [c for c in range(len(skin.names)) if skin.parent[c] == k]
        length = math.hypot(*origins[kids[0]]) * abs(sx) if kids else 0.0
        bones.append(
            {
                "name": name,
                "parent": None if skin.parent[k] is None else skin.names[skin.parent[k]],
                "x": clean(x),
                "y": clean(y),
                "rotation": clean(wrap_degrees(rot)),
                "scale": [clean(sx), clean(sy)],
                "length": clean(length),
            }
        )
    stem = file_stem(path.stem)
    u, v, n = (", ".join(f"{clean(c):g}" for c in row) for row in q)
    rig = {
        "format": "ccm-rig",
        "version": 1,
        "name": stem,
        "note": (
            f"Imported from glTF {path.name}: mesh {mesh_label!r} with skin "
            f"{skin_json.get('name') or node['skin']!r}, in mesh space; the rig's plane has "
            f"x = ({u}), y = ({v}), normal ({n}). Bind pose from the inverse bind matrices; "
            "outlines are the meshes' boundary loops, other vertices interior."
        ),
        "bones": bones,
        "parts": part_docs,
    }

    # Animations.
    anims = doc.get("animations")
    names = unique_names([a.get("name", "") for a in anims], "animation")
    chosen = select_animation(names, animation, file=doc.file)
    out_anims: dict[str, dict] = {}
    stems = unique_names([file_stem(nm) for nm in names], "animation")
    for a_index, (anim, nm, st) in enumerate(zip(anims, names, stems, strict=True)):
        if nm not in chosen:
            continue
        out_anims[st] = _animation(doc, skin, anim, a_index, nm, fps, size, warnings)
    return ImportResult(stem, rig, out_anims, warnings)


def _animation(doc, skin, anim, a_index, name, fps, size, warnings) -> dict:
    samplers = anim.get("samplers", [])
    channels: dict[tuple[int, str], tuple] = {}
    ignored: set[str] = set()
    all_times: list[float] = []
    duration = 0.0
    for c, ch in enumerate(anim.get("channels", [])):
        target = ch.get("target", {})
        node, path = target.get("node"), target.get("path")
        smp = samplers[ch["sampler"]]
        times = np.array([_time(t) for t in doc.accessor(smp["input"])[:, 0]])
        duration = max(duration, float(times.max()) if len(times) else 0.0)
        if node not in skin.index:
            ignored.add(
                f"{doc.json['nodes'][node].get('name') or node}" if node is not None else "?"
            )
            continue
        if path not in ("translation", "rotation", "scale"):
            warnings.append(
                f"animation {name!r}: channel {c} ({path}) ignored: ccm animates bones only"
            )
            continue
        if "matrix" in doc.json["nodes"][node]:
            raise InputError(
                f"animations[{a_index}].channels[{c}]: targets a node with a matrix", file=doc.file
            )
        interp = smp.get("interpolation", "LINEAR")
        out = doc.accessor(smp["output"])
        expect = 3 * len(times) if interp == "CUBICSPLINE" else len(times)
        if len(out) != expect or len(times) == 0 or np.any(np.diff(times) <= 0):
            raise InputError(
                f"animations[{a_index}].samplers[{ch['sampler']}]: bad input/output", file=doc.file
            )
        channels[(skin.index[node], path)] = (times, out, interp)
        all_times.extend(times.tolist())
    if ignored:
        warnings.append(
            f"animation {name!r}: channels of nodes that are not joints of the skin ignored: "
            + ", ".join(sorted(ignored))
        )
    rate = fps if fps is not None else detect_fps(all_times)
    check_frames([duration, *all_times], rate, file=doc.file, what=f"animation {name!r}")
    resampled: set[str] = set()
    tracks: dict[str, dict] = {}
    for k, bone in enumerate(skin.names):
        track = {}
        for path in ("rotation", "translation", "scale"):
            if (k, path) in channels:
                times, out, interp = channels[(k, path)]
                keys = _convert_channel(skin, k, path, times, out, interp, rate, resampled)
            else:
                keys = _constant_offset(skin, k, path, size)
            if keys:
                track[path] = keys
        if track:
            tracks[bone] = track
    if resampled:
        warnings.append(
            f"animation {name!r}: CUBICSPLINE {', '.join(sorted(resampled))} resampled at "
            f"{rate:g} fps where ccm's curves cannot say it exactly"
        )
    return {
        "format": "ccm-anim",
        "version": 1,
        "note": f"Imported from glTF animation {name!r}; offsets from the bind pose.",
        "fps": clean(rate),
        "duration": clean(duration),
        "tracks": tracks,
    }


IMPORTER = Importer("glTF 2.0 JSON", (".gltf",), detect, import_gltf)
