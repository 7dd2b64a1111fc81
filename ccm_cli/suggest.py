"""Suggested control clusters and cluster samples for rigs that arrive without
them (docs/suggest.md, `ccm suggest` and `ccm import --suggest`).

Every imported rig has no clusters, and CCM without clusters puts a joint's
free vertices on a spline through its rigid vertices only, which can lose half
the area at the joint. For every *joint band* of a part (outline vertices
weighted between a bone and its parent only) this proposes the cluster the
paper's artist would pick, one band vertex nearest to half weight on each side
of the limb, and samples it at a bend either way: a round bend whose
centreline is a fillet of radius equal to the limb's half-width, tangent to
both bone lines, which keeps the joint's cross-section (its width, across the
bisector) where LBS shrinks it by cos(φ/2).

Pure: `suggest` takes a rig document (a dict, as parsed from JSON) and returns
a new one with the clusters, poses and samples added, and a `Report` of what
was suggested and what was not. Nothing here reads or writes files or prints.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from ccm_cli import formats, tol
from ccm_cli.errors import InputError, UsageError
from ccm_cli.formats.models import num
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

#: Default bend of the two sample poses, degrees (`--angle`).
DEFAULT_ANGLE = 90.0
#: The largest bend a suggested sample may have, degrees (docs/suggest.md: |φ| ≤ 150°).
MAX_BEND = 150.0
#: With an animation, a side it bends a joint by less than this (degrees) gets no sample.
MIN_ANIM_BEND = 15.0

_TOP_KEYS = list(formats.Rig.model_fields)
_PART_KEYS = list(formats.Part.model_fields)


@dataclass(frozen=True)
class Suggested:
    """One suggested cluster.

    Attributes
    ----------
    part : str
    parent, joint : str, the bones p and c of the band (the cluster is at c's origin)
    cluster : str, the new cluster's name
    vertices : tuple of int, outline indices within the part (one or two)
    poses : tuple of str, the sample poses, in order (+ side first)
    bends : tuple of float, c's rotation offset at each pose, degrees
    """

    part: str
    parent: str
    joint: str
    cluster: str
    vertices: tuple
    poses: tuple
    bends: tuple

    def line(self) -> str:
        vertices = ", ".join(map(str, self.vertices))
        poses = ", ".join(self.poses)
        return (
            f"{self.part}: joint {self.parent} -> {self.joint}: cluster {self.cluster!r} "
            f"of vertices {vertices}; samples at {poses}"
        )


@dataclass
class Report:
    """What `suggest` did.

    Attributes
    ----------
    suggested : list of Suggested
    new_poses : list of str, poses added to the rig (others were reused)
    no_band : list of str, parts (among those asked for) with no joint band
    kept : list of (part, joint, cluster), bands that already had a cluster
    unbent : list of (part, joint), bands the animation bends less than
        `MIN_ANIM_BEND` either way
    on_line : list of (part, joint), bands whose every vertex lies on the bone line
    """

    suggested: list = field(default_factory=list)
    new_poses: list = field(default_factory=list)
    no_band: list = field(default_factory=list)
    kept: list = field(default_factory=list)
    unbent: list = field(default_factory=list)
    on_line: list = field(default_factory=list)

    def lines(self) -> list[str]:
        """One line per suggested cluster, then the summary."""
        return [s.line() for s in self.suggested] + [self.summary()]

    def summary(self) -> str:
        n = len(self.suggested)
        parts = len({s.part for s in self.suggested})
        samples = sum(len(s.poses) for s in self.suggested)
        text = (
            f"suggested {_plural(n, 'cluster')} in {_plural(parts, 'part')}, "
            f"{_plural(samples, 'sample')} at {_plural(len(self.new_poses), 'new pose')}"
        )
        if self.kept:
            kept = ", ".join(f"{p}/{j} ({c!r})" for p, j, c in self.kept)
            text += f"; kept the clusters of {kept}"
        if self.unbent:
            unbent = ", ".join(f"{p}/{j}" for p, j in self.unbent)
            text += f"; not bent {num(MIN_ANIM_BEND)} degrees by the animation: {unbent}"
        if self.on_line:
            text += "; no band vertex off the bone line: " + ", ".join(
                f"{p}/{j}" for p, j in self.on_line
            )
        if self.no_band:
            text += "; no joint band in " + ", ".join(self.no_band)
        return text


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


# -- the geometry (arrays in, arrays out) ---------------------------------------


def _normal(v: np.ndarray) -> np.ndarray:
    """``v`` turned +90 degrees, (..., 2)."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.hypot(v[..., 0], v[..., 1])[..., None]


def joint_direction(parent_origin, joint, parent_axis) -> np.ndarray:
    """The unit direction u of a limb at its joint: from the parent bone's bind
    origin to the joint, or the parent's x axis where the two coincide."""
    d = np.asarray(joint, dtype=float) - np.asarray(parent_origin, dtype=float)
    length = float(np.hypot(*d))
    if not length > 0:
        d, length = np.asarray(parent_axis, dtype=float), float(np.hypot(*parent_axis))
    return d / length


def bend_angle(direction, parent_linear, child_linear) -> float:
    """φ, radians: the signed angle from u carried by the parent's motion to u
    carried by the child's (linear parts of ``W B⁻¹``, (2, 2) each)."""
    u_p, u_c = _unit(parent_linear @ direction), _unit(child_linear @ direction)
    return float(np.arctan2(_cross(u_p, u_c), np.dot(u_p, u_c)))


def round_bend(
    points: np.ndarray,
    *,
    joint: np.ndarray,
    direction: np.ndarray,
    moved_joint: np.ndarray,
    parent_linear: np.ndarray,
    child_linear: np.ndarray,
) -> np.ndarray:
    """Positions of a cluster's vertices in a round bend that keeps the joint's
    cross-section (docs/suggest.md).

    The limb's centreline bends on a fillet of radius w (the mean lateral
    offset ``|cross(u, v0 - J)|`` of the points: the half-width) tangent to
    both bone lines; it crosses the bisector at ``J' + s w (1/cos(φ/2) - 1) b``
    (s = sign φ, the inner side), and a point with lateral offset h and offset
    a along the bone lands at that point ``+ h b + a t``, b the bisector's
    normal, t its tangent (the unit mean of u_p and u_c). At φ = 0 this is the
    bind position.

    Parameters
    ----------
    points : (m, 2) float, bind positions v0
    joint : (2,) float, the child bone's bind origin J
    direction : (2,) float, the unit limb direction u at the joint
    moved_joint : (2,) float, the child's origin J' in the sample pose
    parent_linear, child_linear : (2, 2) float, linear parts of the parent's and
        the child's ``W B⁻¹`` in the sample pose

    Returns
    -------
    (m, 2) float
    """
    u = np.asarray(direction, dtype=float)
    d = np.asarray(points, dtype=float) - joint
    h = _cross(u, d)
    a = d @ u
    u_p, u_c = _unit(parent_linear @ u), _unit(child_linear @ u)
    phi = math.atan2(float(_cross(u_p, u_c)), float(np.dot(u_p, u_c)))
    b = _unit(_normal(u_p) + _normal(u_c))
    t = _unit(u_p + u_c)
    w = float(np.mean(np.abs(h)))
    inset = math.copysign(w * (1.0 / math.cos(phi / 2.0) - 1.0), phi)
    # Written as the bind position plus displacements, so φ = 0 (b = n(u),
    # t = u, J' = J) gives v0 back to rounding.
    shift = (np.asarray(moved_joint, dtype=float) - joint) + inset * b
    return points + shift + h[:, None] * (b - _normal(u)) + a[:, None] * (t - u)


# -- the rig --------------------------------------------------------------------


@dataclass(frozen=True)
class _Band:
    part: int  # index into rig.parts
    parent: int  # skeleton indices
    child: int
    vertices: np.ndarray  # outline indices within the part


def _bands(data: RigData, p: int) -> list[_Band]:
    """The joint bands of part ``p``, in skeleton order (parents first)."""
    layout = data.parts[p]
    w = data.weights[layout.start : layout.start + layout.n_outline]
    bands = []
    for c, parent in enumerate(data.skeleton.parent):
        if parent < 0:
            continue
        wc, wp = w[:, c], w[:, parent]
        band = (wc > 0) & (wc < 1) & (wp + wc >= 1 - tol.WEIGHT_SUM)
        if band.any():
            bands.append(_Band(p, int(parent), c, np.flatnonzero(band)))
    return bands


def cluster_vertices(points, child_weight, joint, direction) -> list[int]:
    """Indices (into ``points``) of a band's cluster vertices: on each side of
    the limb (the sign of ``cross(u, v0 - J)``), the vertex with the child's
    weight closest to 0.5 (within `tol.WEIGHT_SUM`), ties to the one nearest
    the joint, then the first.
    A vertex on the bone line is on neither side. Ordered by index.

    Parameters
    ----------
    points : (m, 2) float, the band vertices' bind positions
    child_weight : (m,) float
    joint, direction : (2,) float, J and u
    """
    d = np.asarray(points, dtype=float) - joint
    side = np.sign(_cross(direction, d))
    off_half = np.abs(np.asarray(child_weight, dtype=float) - 0.5)
    distance = np.hypot(d[:, 0], d[:, 1])
    chosen = []
    for s in (1.0, -1.0):
        (candidates,) = np.nonzero(side == s)
        if len(candidates):
            # Weights mean something to WEIGHT_SUM only: 0.45 and 0.55 tie.
            best = off_half[candidates].min()
            candidates = candidates[off_half[candidates] <= best + tol.WEIGHT_SUM]
            order = np.lexsort((candidates, distance[candidates]))
            chosen.append(int(candidates[order[0]]))
    return sorted(chosen)


def _wrap_degrees(x: np.ndarray) -> np.ndarray:
    """Degrees wrapped to (-180, 180] (the pose space wraps rotations so)."""
    return 180.0 - np.mod(180.0 - x, 360.0)


def _whole(x: float) -> float:
    """Rounded to whole degrees, half away from zero."""
    return math.copysign(math.floor(abs(x) + 0.5), x)


def anim_bends(data: RigData, anim) -> tuple[np.ndarray, np.ndarray]:
    """Per bone, the largest rotation offset the animation reaches on each
    side, wrapped to (-180, 180]: ``(most positive, most negative)``, (B,) each,
    0 where a side is never reached."""
    from ccm_cli.pipeline import POSE_BLOCK_FRAMES, Animator

    animator = Animator(data, anim)
    hi, lo = np.zeros(data.skeleton.n), np.zeros(data.skeleton.n)
    for first in range(0, animator.count, POSE_BLOCK_FRAMES):
        frames = np.arange(first, min(first + POSE_BLOCK_FRAMES, animator.count))
        rotation = _wrap_degrees(animator.poses(frames).rotation)
        hi = np.maximum(hi, rotation.max(axis=0))
        lo = np.minimum(lo, rotation.min(axis=0))
    return hi, lo


def _unique(name: str, taken) -> str:
    if name not in taken:
        return name
    k = 2
    while f"{name}_{k}" in taken:
        k += 1
    return f"{name}_{k}"


def _ordered(doc: dict, keys: list) -> dict:
    """``doc`` with its keys in the format's order (keys it lacks stay absent)."""
    return {k: doc[k] for k in keys if k in doc}


#: Significant digits of a suggested position, relative to the rig's size: the
#: fillet's positions are irrational anyway, and 12 digits keep the file free
#: of ``0.4999999999999999`` without moving a vertex by more than 1e-12 of the rig.
DIGITS = 12


def _float(x, decimals: int) -> float:
    return round(float(x), decimals) + 0.0  # no -0.0 in the file


def suggest(
    rig: dict,
    *,
    angle: float = DEFAULT_ANGLE,
    anim=None,
    parts=None,
    file: str = "rig.json",
) -> tuple[dict, Report]:
    """Propose control clusters and cluster samples for every joint band that
    has none (docs/suggest.md).

    Parameters
    ----------
    rig : dict, a ccm-rig document (validated here)
    angle : float, degrees: the sample poses bend each joint by +angle and
        -angle (ignored with ``anim``)
    anim : formats.Animation or None; given, each joint's samples are at the
        largest bends the animation reaches on each side, in whole degrees
        (sides under `MIN_ANIM_BEND` skipped)
    parts : iterable of str or None, the parts to look at (default: all)
    file : str, the rig's name in messages

    Returns
    -------
    (dict, Report): a new rig document (``rig`` is not modified), with the
    clusters, the poses they need and their samples added after the existing
    ones, and what was suggested.

    Raises
    ------
    UsageError : a part name the rig does not have, an angle that is not > 0
    InputError : a bend beyond `MAX_BEND` (naming the part and the joint)
    """
    if not (isinstance(angle, int | float) and math.isfinite(angle) and angle > 0):
        raise UsageError(f"--angle {angle}: expected a bend in degrees > 0 (at most 150)")
    model = formats.parse_rig(rig, file=file)
    data = RigData.from_rig(model, file=file)
    names = [part.name for part in model.parts]
    wanted = list(dict.fromkeys(names if parts is None else parts))
    for name in wanted:
        if name not in names:
            known = ", ".join(names)
            raise UsageError(f"--part {name!r}: the rig has no such part (it has: {known})")
    if anim is not None:
        bends_hi, bends_lo = anim_bends(data, anim)

    out = copy.deepcopy(rig)
    poses = dict(out.get("poses", {}))
    samples = list(out.get("cluster_samples", []))
    pose_of = {}  # (child, bend) -> pose name: one pose per bend of a joint
    report = Report()
    skeleton, bones = data.skeleton, data.skeleton.names
    decimals = max(0, DIGITS - math.ceil(math.log10(data.size)))

    for p, part in enumerate(model.parts):
        if part.name not in wanted:
            continue
        bands = _bands(data, p)
        if not bands:
            report.no_band.append(part.name)
            continue
        doc = out["parts"][p]
        clusters = list(doc.get("clusters", []))
        layout = data.parts[p]
        for band in bands:
            joint_name, parent_name = bones[band.child], bones[band.parent]
            have = [c.name for c in part.clusters if set(c.vertices) & set(band.vertices.tolist())]
            if have:
                report.kept.append((part.name, joint_name, have[0]))
                continue
            if anim is None:
                bends = [float(angle), -float(angle)]
            else:
                bends = [_whole(bends_hi[band.child]), _whole(bends_lo[band.child])]
                bends = [b for b in bends if abs(b) >= MIN_ANIM_BEND]
                if not bends:
                    report.unbent.append((part.name, joint_name))
                    continue
            joint = data.bind[band.child, :2, 2]
            direction = joint_direction(
                data.bind[band.parent, :2, 2], joint, data.bind[band.parent, :2, 0]
            )
            flat = layout.start + band.vertices
            pick = cluster_vertices(
                data.rest[flat], data.weights[flat, band.child], joint, direction
            )
            if not pick:
                report.on_line.append((part.name, joint_name))
                continue
            vertices = band.vertices[pick]
            cluster = _unique(joint_name, {c["name"] for c in clusters})
            clusters.append({"name": cluster, "vertices": [int(v) for v in vertices]})
            used = []
            for bend in bends:
                where = f"part {part.name!r}, joint {joint_name!r}"
                if abs(bend) > MAX_BEND:
                    raise InputError(
                        f"{where}: a sample bend of {num(bend)} degrees; expected at most "
                        f"{num(MAX_BEND)} (docs/suggest.md)",
                        file=file,
                        path=f"parts[{p}]",
                    )
                pose = Poses.rest(1, skeleton.n)
                pose.rotation[0, band.child] = bend
                world = skeleton.world(pose)[0]
                motion = world @ data.bind_inv
                parent_linear, child_linear = (
                    motion[band.parent, :2, :2],
                    motion[band.child, :2, :2],
                )
                phi = math.degrees(bend_angle(direction, parent_linear, child_linear))
                if abs(phi) > MAX_BEND + tol.BEND_LIMIT:
                    raise InputError(
                        f"{where}: rotating {joint_name!r} by {num(bend)} degrees bends the limb "
                        f"by {num(round(phi, 6))}; expected at most {num(MAX_BEND)} "
                        "(docs/suggest.md)",
                        file=file,
                        path=f"parts[{p}]",
                    )
                name = pose_of.get((band.child, bend))
                if name is None:
                    name = _existing_pose(data, pose) or _unique(
                        f"{joint_name}{'+' if bend > 0 else '-'}{num(abs(bend))}", poses
                    )
                    if name not in poses:
                        poses[name] = {joint_name: {"rotation": _number(bend)}}
                        report.new_poses.append(name)
                    pose_of[(band.child, bend)] = name
                positions = round_bend(
                    data.rest[layout.start + vertices],
                    joint=joint,
                    direction=direction,
                    moved_joint=world[band.child, :2, 2],
                    parent_linear=parent_linear,
                    child_linear=child_linear,
                )
                samples.append(
                    {
                        "pose": name,
                        "part": part.name,
                        "positions": {
                            str(int(v)): [_float(x, decimals), _float(y, decimals)]
                            for v, (x, y) in zip(vertices, positions, strict=True)
                        },
                    }
                )
                used.append(name)
            report.suggested.append(
                Suggested(
                    part=part.name,
                    parent=parent_name,
                    joint=joint_name,
                    cluster=cluster,
                    vertices=tuple(int(v) for v in vertices),
                    poses=tuple(used),
                    bends=tuple(bends),
                )
            )
        if clusters:
            doc["clusters"] = clusters
            out["parts"][p] = _ordered(doc, _PART_KEYS)

    if poses:
        out["poses"] = poses
    if samples:
        out["cluster_samples"] = samples
    return _ordered(out, _TOP_KEYS), report


def _number(x: float) -> int | float:
    """Whole degrees as a JSON integer."""
    return int(x) if float(x).is_integer() else float(x)


def _existing_pose(data: RigData, pose: Poses) -> str | None:
    """The name of a rig pose with exactly these offsets, if there is one: a
    second pose equal to it would be an input error (two sample poses at
    distance zero)."""
    for name, other in data.poses.items():
        if (
            np.array_equal(other.rotation, pose.rotation)
            and np.array_equal(other.translation, pose.translation)
            and np.array_equal(other.scale, pose.scale)
        ):
            return name
    return None
