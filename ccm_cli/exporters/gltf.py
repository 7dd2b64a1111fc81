"""A `bake.Playback` as glTF 2.0, through pygltflib: one skinned mesh whose
primitives are the rig's parts, one node per bone, the skin, and one
animation with the bones' channels and the morph targets' weights.

Layout (what engines and ccm's own importer read back):

- nodes ``0 .. B-1``: the bones in parents-first order, each with its bind
  translation ``(x, y, 0)``, rotation (a quaternion about z) and scale
  ``(sx, sy, 1)``; children as in the rig. A rig whose bones form several
  trees gets one more node, ``<rig>_skeleton``, above their roots, since glTF
  wants a skin's joints to share a root. The mesh node sits at the scene's
  root with the identity transform (glTF ignores a skinned mesh's own
  transform).
- mesh ``<rig>``: one triangle primitive per part (vertices in ccm's order,
  outline then interior, in the z = 0 plane; ``extras.name`` the part's
  name), JOINTS_0/WEIGHTS_0, and the same morph targets on every primitive
  (``extras.targetNames`` on the mesh), since a mesh has one weights vector.
- animation: per animated bone channel a sampler at the frame times (LINEAR,
  STEP for step keys), and a ``weights`` channel on the mesh node.

Every array is little-endian in one buffer, each buffer view 4-byte aligned;
nothing depends on the clock or on chance, so the same bake gives the same
bytes.
"""

from __future__ import annotations

import numpy as np
import pygltflib as gl

from ccm_cli import __version__
from ccm_cli.exporters.bake import Playback


class _Buffer:
    """Accessors and buffer views packed into one binary blob."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.length = 0
        self.views: list[gl.BufferView] = []
        self.accessors: list[gl.Accessor] = []

    def _view(self, data: bytes, target) -> int:
        pad = -self.length % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.length += pad
        self.views.append(
            gl.BufferView(buffer=0, byteOffset=self.length, byteLength=len(data), target=target)
        )
        self.chunks.append(data)
        self.length += len(data)
        return len(self.views) - 1

    def add(self, array, kind: str, *, target=None, bounds=False) -> int:
        """An accessor over ``array`` (count, components) of float32, uint8,
        uint16 or uint32; ``bounds`` records its min and max."""
        array = np.ascontiguousarray(array)
        ctype = {
            np.dtype(np.float32): gl.FLOAT,
            np.dtype(np.uint8): gl.UNSIGNED_BYTE,
            np.dtype(np.uint16): gl.UNSIGNED_SHORT,
            np.dtype(np.uint32): gl.UNSIGNED_INT,
        }[array.dtype]
        flat = array.reshape(len(array), -1)
        accessor = gl.Accessor(
            bufferView=self._view(array.astype(array.dtype.newbyteorder("<")).tobytes(), target),
            componentType=ctype,
            count=len(array),
            type=kind,
        )
        if bounds and len(flat):
            accessor.min = [_number(v) for v in flat.min(axis=0)]
            accessor.max = [_number(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * (-len(data) % 4)


def _number(value) -> float | int:
    """A JSON number that reads back to the same float32 (or integer)."""
    if isinstance(value, np.integer):
        return int(value)
    return float(value)


def _vec3(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(count, 2) -> (count, 3) float32 with the given z."""
    out = np.full((len(xy), 3), z, dtype=np.float32)
    out[:, :2] = xy
    return out


def _indices(triangles: np.ndarray, n: int) -> np.ndarray:
    flat = np.asarray(triangles, dtype=np.int64).reshape(-1, 1)
    dtype = np.uint16 if n < 0xFFFF else np.uint32
    return flat.astype(dtype)


def _floats(values) -> list[float]:
    return [float(v) for v in values]


def document(play: Playback, *, name: str, animation: str, extras: dict) -> tuple[gl.GLTF2, bytes]:
    """The glTF document of ``play`` and its binary buffer (byteLength set, no uri)."""
    rig = play.rig
    sk = rig.skeleton
    buf = _Buffer()
    nb = sk.n

    # Bones.
    nodes = []
    for j in range(nb):
        z, w = play.bind_quat[j]
        nodes.append(
            gl.Node(
                name=sk.names[j],
                translation=[float(sk.xy[j, 0]), float(sk.xy[j, 1]), 0.0],
                rotation=[0.0, 0.0, float(z), float(w)],
                scale=[float(play.bind_scale[j, 0]), float(play.bind_scale[j, 1]), 1.0],
                children=[int(c) for c in np.nonzero(sk.parent == j)[0]],
            )
        )
    roots = [int(j) for j in np.nonzero(sk.parent < 0)[0]]
    mesh_node = len(nodes)
    nodes.append(gl.Node(name=name, mesh=0, skin=0))
    scene_nodes = [mesh_node]
    if len(roots) == 1:
        skeleton_root = roots[0]
        scene_nodes += roots
    else:
        skeleton_root = len(nodes)
        nodes.append(gl.Node(name=f"{name}_skeleton", children=roots))
        scene_nodes.append(skeleton_root)

    ibm = np.zeros((nb, 4, 4), dtype=np.float32)
    ibm[:, :2, :2] = play.ibm[:, :2, :2]
    ibm[:, :2, 3] = play.ibm[:, :2, 2]
    ibm[:, 2, 2] = ibm[:, 3, 3] = 1.0
    # glTF matrices are column-major.
    skin = gl.Skin(
        name=f"{name}_skin",
        inverseBindMatrices=buf.add(ibm.transpose(0, 2, 1).reshape(nb, 16), gl.MAT4),
        joints=list(range(nb)),
        skeleton=skeleton_root,
    )

    # Parts.
    infl = play.influences
    joints_dtype = np.uint8 if nb <= 256 else np.uint16
    basis = play.basis
    primitives = []
    for part, tris in zip(rig.parts, play.triangles, strict=True):
        sl = part.vertices
        attributes = gl.Attributes(
            POSITION=buf.add(_vec3(play.rest[sl]), gl.VEC3, target=gl.ARRAY_BUFFER, bounds=True),
            JOINTS_0=buf.add(infl.joints[sl].astype(joints_dtype), gl.VEC4, target=gl.ARRAY_BUFFER),
            WEIGHTS_0=buf.add(infl.weights[sl].astype(np.float32), gl.VEC4, target=gl.ARRAY_BUFFER),
        )
        targets = []
        if basis is not None:
            for t in range(basis.count):
                index = buf.add(
                    _vec3(basis.targets[t, sl]), gl.VEC3, target=gl.ARRAY_BUFFER, bounds=True
                )
                targets.append({"POSITION": index})
        primitives.append(
            gl.Primitive(
                attributes=attributes,
                indices=buf.add(_indices(tris, part.n), gl.SCALAR, target=gl.ELEMENT_ARRAY_BUFFER),
                mode=gl.TRIANGLES,
                targets=targets,
                extras={"name": part.name},
            )
        )
    mesh_extras = {"targetNames": list(basis.names)} if basis is not None and basis.count else {}
    mesh = gl.Mesh(name=name, primitives=primitives, extras=mesh_extras)

    # Animation.
    samplers, channels = [], []
    times = buf.add(play.times.astype(np.float32)[:, None], gl.SCALAR, bounds=True)

    def channel(output: int, node: int, path: str, step: bool = False) -> None:
        samplers.append(
            gl.AnimationSampler(
                input=times, output=output, interpolation=gl.ANIM_STEP if step else gl.ANIM_LINEAR
            )
        )
        channels.append(
            gl.AnimationChannel(
                sampler=len(samplers) - 1,
                target=gl.AnimationChannelTarget(node=node, path=path),
            )
        )

    for track in play.tracks:
        values = track.values
        if track.path == "rotation":
            out = np.zeros((len(values), 4), dtype=np.float32)
            out[:, 2:] = values
            output = buf.add(out, gl.VEC4)
        else:
            output = buf.add(_vec3(values, 0.0 if track.path == "translation" else 1.0), gl.VEC3)
        channel(output, track.bone, track.path, track.step)
    if basis is not None and basis.count:
        weights = basis.weights.astype(np.float32).reshape(-1, 1)
        channel(buf.add(weights, gl.SCALAR), mesh_node, gl.WEIGHTS)

    blob = buf.blob()
    doc = gl.GLTF2(
        asset=gl.Asset(generator=f"ccm {__version__}", version="2.0"),
        scene=0,
        scenes=[gl.Scene(name=name, nodes=scene_nodes)],
        nodes=nodes,
        meshes=[mesh],
        skins=[skin],
        animations=(
            [gl.Animation(name=animation, channels=channels, samplers=samplers, extras=extras)]
            if channels
            else []
        ),
        accessors=buf.accessors,
        bufferViews=buf.views,
        buffers=[gl.Buffer(byteLength=len(blob))],
    )
    return doc, blob


def glb(doc: gl.GLTF2, blob: bytes) -> bytes:
    """The binary glTF container of a document and its buffer."""
    doc.set_binary_blob(blob)
    try:
        return b"".join(doc.save_to_bytes())
    finally:
        doc.destroy_binary_blob()


def gltf_json(doc: gl.GLTF2, bin_name: str) -> bytes:
    """The ``.gltf`` JSON of a document whose buffer is the file ``bin_name`` beside it."""
    doc.buffers[0].uri = bin_name
    try:
        return (doc.gltf_to_json() + "\n").encode("utf-8")
    finally:
        doc.buffers[0].uri = None
