"""What a glTF skin with morph targets must hold so that a runtime plays a
method's frames: the pure arithmetic of `ccm export`, on arrays.

A glTF runtime skins a vertex (the Khronos skinning formula, mesh node at the
identity) as ``v' = Σ_k w_k G_jk IBM_jk (v0 + Σ_t a_t T_t)``: at most four
(joint, weight) pairs per vertex, joints' global matrices ``G`` composed from
their nodes' translation, rotation and scale (``G = G_parent · T R S``, as
ccm's ``W = W_parent · L``, docs/method.md §1), morph targets ``T_t`` added in rest
space with the animation's weights ``a_t``. So a method's correction over LBS
is stored as the rest-space displacement of PSD (Lewis 2000; docs/method.md)::

    δ = M(W)⁻¹ v' − v0,    M(W) = Σ_k w_k G_jk IBM_jk

with ``M`` built from exactly what the file holds — the four largest weights,
renormalized, as float32; the joints' float32 animation samples; the float32
inverse bind matrices — so that skinning ``v0 + δ`` gives the method's
positions up to the float32 rounding of δ itself. `Playback` is that reading
of the file; the writer (`gltf.py`) serializes its arrays, and the error
``ccm export`` reports is `Playback.positions` against the method's frames.

One target per frame (the weights track selects it) is exact; a truncated SVD
of the per-frame displacements (`compress`) stores N targets and an (F, N)
weights track instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ccm_cli import transforms
from ccm_cli.errors import InputError
from ccm_cli.keyframes import STEP
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

#: Joints a glTF vertex carries in JOINTS_0/WEIGHTS_0.
INFLUENCES = 4
#: Where the blend matrix is singular, a vertex whose method position is this
#: close (relative to the rig's size) to its plain skinned position needs no
#: correction (δ = 0); above float32 weight rounding (~1e-7), far below the
#: default reconstruction tolerance.
NO_CORRECTION = 1e-6
#: Default reconstruction tolerance of ``--targets auto``, relative to the rig's size.
DEFAULT_TOL = 1e-4


def f32(a) -> np.ndarray:
    """``a`` rounded to float32, as float64 (what a reader of the file gets)."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


# -- skin weights -------------------------------------------------------------


@dataclass(frozen=True)
class Influences:
    """Four (joint, weight) pairs per vertex, as JOINTS_0 / WEIGHTS_0 hold them.

    Attributes
    ----------
    joints : (n, 4) int, bone indices; 0 where the weight is 0 (glTF's padding)
    weights : (n, 4) float, float32 values summing to 1 (to float32 rounding),
        largest first
    dropped : (n,) float, the weight each vertex lost (0 for four or fewer)
    """

    joints: np.ndarray
    weights: np.ndarray
    dropped: np.ndarray

    @classmethod
    def from_weights(cls, weights: np.ndarray) -> Influences:
        """The four largest weights of ``weights`` (n, B), renormalized."""
        n, bones = weights.shape
        k = min(INFLUENCES, bones)
        # Stable on ties, so the choice is the same on every run.
        order = np.argsort(-weights, axis=1, kind="stable")[:, :k]
        kept = np.take_along_axis(weights, order, axis=1)
        total = kept.sum(axis=1)
        many = np.count_nonzero(weights, axis=1) > k
        dropped = np.where(many, np.maximum(weights.sum(axis=1) - total, 0.0), 0.0)
        w = (kept / total[:, None]).astype(np.float32)
        # The largest takes the float32 remainder: sums are 1 as closely as
        # float32 allows, and validators check them.
        w[:, 0] = np.float32(1.0) - w[:, 1:].sum(axis=1, dtype=np.float32)
        joints = np.zeros((n, INFLUENCES), dtype=np.int64)
        out = np.zeros((n, INFLUENCES), dtype=np.float32)
        joints[:, :k] = np.where(w > 0, order, 0)
        out[:, :k] = w
        return cls(joints, out.astype(np.float64), dropped)

    @property
    def truncated(self) -> np.ndarray:
        """(n,) bool, the vertices that had more than four influences."""
        return self.dropped > 0


def skin_apply(skin: np.ndarray, infl: Influences, points: np.ndarray) -> np.ndarray:
    """Skinned positions ``Σ_k w_k skin_jk p``.

    Parameters
    ----------
    skin : (F, B, 3, 3) float, per-bone skinning matrices
    infl : Influences
    points : (n, 2) or (F, n, 2) float, rest-space points

    Returns
    -------
    (F, n, 2) float
    """
    out = 0.0
    for k in range(INFLUENCES):
        m = skin[:, infl.joints[:, k]]  # (F, n, 3, 3)
        out = out + infl.weights[:, k, None] * transforms.apply(m, points)
    return np.broadcast_to(out, (len(skin), len(infl.joints), 2)).copy()


def blend(skin: np.ndarray, infl: Influences) -> tuple[np.ndarray, np.ndarray]:
    """The per-vertex blend ``M = Σ_k w_k skin_jk`` and the scale it blends.

    Returns
    -------
    m : (F, n, 3, 3) float
    scale : (F, n) float, ``Σ_k w_k max|linear part of skin_jk|``, so that a
        blend that cancels (½ I + ½ R(180°)) counts as singular
    """
    f, n = len(skin), len(infl.joints)
    m = np.zeros((f, n, 3, 3))
    scale = np.zeros((f, n))
    big = np.abs(skin[..., :2, :2]).max(axis=(-2, -1))  # (F, B)
    for k in range(INFLUENCES):
        j, w = infl.joints[:, k], infl.weights[:, k]
        m += w[:, None, None] * skin[:, j]
        scale += w * big[:, j]
    return m, scale


# -- rest-space corrections ---------------------------------------------------


def rest_corrections(
    skin: np.ndarray,
    infl: Influences,
    rest: np.ndarray,
    positions: np.ndarray,
    *,
    size: float,
    frames: np.ndarray,
    rig: RigData,
    label: str,
    file: str | None = None,
) -> np.ndarray:
    """``δ = M⁻¹ p − v0``: the rest-space displacement whose skinning is ``p``.

    Parameters
    ----------
    skin : (F, B, 3, 3) float, the skinning matrices the file plays
    infl : Influences
    rest : (n, 2) float, bind positions as the file holds them
    positions : (F, n, 2) float, the method's positions
    size : float, the rig's size (for the no-correction tolerance)
    frames : (F,) int, frame indices (for messages)
    rig, label, file : for messages

    Returns
    -------
    (F, n, 2) float

    Raises
    ------
    InputError
        where ``M`` is singular and the method moves the vertex off its plain
        skinned position: no rest-space displacement reaches it.
    """
    m, scale = blend(skin, infl)
    skinned = transforms.apply(m, rest)
    need = np.hypot(*(positions - skinned).transpose(2, 0, 1)) > NO_CORRECTION * size
    singular = transforms.is_singular(m, scale=scale)
    bad = singular & need
    if bad.any():
        f, v = (int(a[0]) for a in np.nonzero(bad))
        raise InputError(
            f"frame {int(frames[f])}: {rig.vertex_name(v)}: the blend matrix "
            f"M(W) = Σ w_j W_j B_j⁻¹ of its {np.count_nonzero(infl.weights[v])} exported "
            f"influences is singular, so {label}'s position cannot be written as a rest-space "
            "morph target; expected an invertible blend wherever the method corrects LBS",
            file=file,
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        local = transforms.apply(transforms.inverse_affine(m), positions)
    delta = local - rest
    delta[singular] = 0.0  # and not needed there: skinning v0 is close enough
    return delta


# -- compression --------------------------------------------------------------


@dataclass(frozen=True)
class Basis:
    """Morph targets and the per-frame weights that mix them.

    Attributes
    ----------
    targets : (N, n, 2) float
    weights : (F, N) float
    names : list of str, length N
    """

    targets: np.ndarray
    weights: np.ndarray
    names: list

    @property
    def count(self) -> int:
        return len(self.targets)

    def deltas(self, frames=slice(None)) -> np.ndarray:
        """The displacements the targets give at ``frames``, (F', n, 2)."""
        w = self.weights[frames]
        return np.einsum("ft,tvc->fvc", w, self.targets)

    def rounded(self) -> Basis:
        """The same basis with float32 values, as the file stores it."""
        return Basis(f32(self.targets), f32(self.weights), self.names)


def per_frame(deltas: np.ndarray, width: int) -> Basis:
    """One target per frame, selected by an identity weights track."""
    f = len(deltas)
    return Basis(deltas.copy(), np.eye(f), [f"frame_{i:0{width}d}" for i in range(f)])


class SVD:
    """The truncated SVD of per-frame displacements ``(F, n, 2)``:
    ``D ≈ U_N S_N V_Nᵀ``, targets ``S_k V_k`` and weights ``U_fk``.

    Each singular vector's sign is fixed (its largest component positive) so
    the file does not depend on the LAPACK build's choice.
    """

    def __init__(self, deltas: np.ndarray):
        f, n, _ = deltas.shape
        self.shape = deltas.shape
        u, s, vt = np.linalg.svd(deltas.reshape(f, 2 * n), full_matrices=False)
        if len(s):
            flip = np.sign(vt[np.arange(len(s)), np.argmax(np.abs(vt), axis=1)])
            flip[flip == 0] = 1.0
            u, vt = u * flip, vt * flip[:, None]
        self.u, self.s, self.vt = u, s, vt

    @property
    def rank(self) -> int:
        return len(self.s)

    def basis(self, count: int) -> Basis:
        f, n, _ = self.shape
        targets = (self.s[:count, None] * self.vt[:count]).reshape(count, n, 2)
        names = [f"basis_{k:0{len(str(max(count - 1, 0)))}d}" for k in range(count)]
        return Basis(targets, self.u[:, :count].copy(), names)


# -- what the file plays ------------------------------------------------------


@dataclass(frozen=True)
class Track:
    """One animated joint channel as the file samples it.

    Attributes
    ----------
    bone : int
    path : "translation", "rotation" or "scale"
    values : (F, 2) float32 values: (x, y) translation, (z, w) of a
        quaternion about z, or (sx, sy) scale
    step : bool, STEP interpolation (else LINEAR)
    """

    bone: int
    path: str
    values: np.ndarray
    step: bool


def quaternion_z(degrees) -> np.ndarray:
    """(z, w) of the quaternion turning ``degrees`` about z, shape (..., 2).

    Half-angles taken from the unwrapped angle, so consecutive samples of a
    continuous rotation are on the same hemisphere (slerp between them turns
    the way ccm does while a frame turns by less than 180°)."""
    half = np.radians(np.asarray(degrees, dtype=np.float64)) / 2
    return np.stack([np.sin(half), np.cos(half)], axis=-1)


def trs_matrices(translation, quat, scale) -> np.ndarray:
    """``T · R(q) · S`` for quaternions about z (glTF's TRS), (..., 3, 3).

    The quaternion is normalized first, as runtimes do (three.js's slerp
    does; a float32 unit quaternion is off by up to ~1e-7, which the
    unnormalized formula would turn into a scale)."""
    quat = quat / np.hypot(quat[..., :1], quat[..., 1:])
    z, w = quat[..., 0], quat[..., 1]
    c, s = 1.0 - 2.0 * z * z, 2.0 * z * w
    out = np.zeros(translation.shape[:-1] + (3, 3))
    out[..., 0, 0] = c * scale[..., 0]
    out[..., 0, 1] = -s * scale[..., 1]
    out[..., 1, 0] = s * scale[..., 0]
    out[..., 1, 1] = c * scale[..., 1]
    out[..., :2, 2] = translation
    out[..., 2, 2] = 1.0
    return out


@dataclass
class Playback:
    """A skinned mesh with morph targets as a glTF runtime reads it.

    Attributes
    ----------
    rig : RigData
    times : (F,) float, float32 frame times
    bind_translation, bind_quat, bind_scale : (B, 2) float, the joints' node
        values (float64, as JSON holds them)
    tracks : list of Track
    ibm : (B, 3, 3) float, float32 inverse bind matrices
    rest : (n, 2) float, float32 bind positions
    influences : Influences
    basis : Basis or None, float32 morph targets and weights
    triangles : list of (T, 3) int, per part
    """

    rig: RigData
    times: np.ndarray
    bind_translation: np.ndarray
    bind_quat: np.ndarray
    bind_scale: np.ndarray
    tracks: list
    ibm: np.ndarray
    rest: np.ndarray
    influences: Influences
    triangles: list
    basis: Basis | None = None
    notes: dict = field(default_factory=dict)

    @classmethod
    def from_rig(cls, rig: RigData, animator, triangles: list) -> Playback:
        """The skin and joint animation of ``rig`` playing ``animator`` (every frame)."""
        sk = rig.skeleton
        frames = np.arange(animator.count)
        poses = animator.poses(frames)
        bind_inv = rig.bind_inv.copy()
        # A bone without weight may have a singular bind (RigData zeroes its
        # inverse): any invertible matrix serves, none of its vertices move by it.
        bind_inv[transforms.is_singular(rig.bind)] = np.eye(3)
        tracks = []
        for b, name, channel in animator.channels:
            values = _local_values(sk, poses, b, name)
            step = len(channel.t) > 1 and bool(np.all(channel.kind[:-1] == STEP))
            tracks.append(Track(b, name, f32(values), step))
        return cls(
            rig=rig,
            times=f32(frames / animator.fps),
            bind_translation=sk.xy.copy(),
            bind_quat=quaternion_z(sk.rotation),
            bind_scale=sk.scale.copy(),
            tracks=tracks,
            ibm=f32(bind_inv),
            rest=f32(rig.rest),
            influences=Influences.from_weights(rig.weights),
            triangles=triangles,
        )

    @property
    def count(self) -> int:
        return len(self.times)

    def skin(self, frames: np.ndarray) -> np.ndarray:
        """Skinning matrices ``G_j IBM_j`` at frame indices (F,), (F, B, 3, 3)."""
        f = len(frames)
        sk = self.rig.skeleton
        t = np.broadcast_to(self.bind_translation, (f, sk.n, 2)).copy()
        q = np.broadcast_to(self.bind_quat, (f, sk.n, 2)).copy()
        s = np.broadcast_to(self.bind_scale, (f, sk.n, 2)).copy()
        for track in self.tracks:
            target = {"translation": t, "rotation": q, "scale": s}[track.path]
            target[:, track.bone] = track.values[frames]
        local = trs_matrices(t, q, s)
        world = np.empty_like(local)
        for j, p in enumerate(sk.parent):
            world[:, j] = local[:, j] if p < 0 else transforms.matmul(world[:, p], local[:, j])
        return transforms.matmul(world, self.ibm)

    def positions(self, frames: np.ndarray) -> np.ndarray:
        """Every vertex at frame indices (F,) as the file plays it, (F, n, 2)."""
        points = self.rest if self.basis is None else self.rest + self.basis.deltas(frames)
        return skin_apply(self.skin(frames), self.influences, points)


def _local_values(sk, poses: Poses, b: int, name: str) -> np.ndarray:
    """A bone's local node value per frame: translation (x, y), rotation
    quaternion (z, w) or scale (sx, sy), (F, 2)."""
    if name == "translation":
        return sk.xy[b] + poses.translation[:, b]
    if name == "rotation":
        return quaternion_z(sk.rotation[b] + poses.rotation[:, b])
    return sk.scale[b] * poses.scale[:, b]


def worst(errors: np.ndarray, frames: np.ndarray) -> tuple[float, int, int]:
    """The largest of per-vertex errors (F, n): (value, frame, vertex)."""
    if not errors.size:
        return 0.0, 0, 0
    f, v = np.unravel_index(int(np.argmax(errors)), errors.shape)
    return float(errors[f, v]), int(frames[f]), int(v)


def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-point Euclidean distance of (..., 2) arrays."""
    d = a - b
    return np.hypot(d[..., 0], d[..., 1])
