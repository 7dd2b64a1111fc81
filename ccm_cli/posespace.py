"""Pose space and the interpolation of sample weights over it (docs/method.md,
"Pose space"), shared by PSD (Lewis, Cordner and Fong 2000) and CCM.

A method's sample poses ``X_1..X_K`` and the rest pose ``X_0`` are points in a
space whose coordinates are the channels the samples name: rotation offsets in
radians (differences wrapped to (-pi, pi]), translation offsets divided by the
rig's size, logs of scale. Two interpolations weigh the samples at any pose:
the Gaussian RBF ``c(X) = (Phi + lambda D)^-1 phi(X)`` (`RBF`; at lambda = 0
each sample is reproduced exactly, and the rest pose is never regularized, so
corrections vanish at rest), and over a pose space of one rotation the
piecewise-linear partition of unity that holds the outermost samples beyond
them (`Linear`).

Scope (``pose_space``): ``global`` interpolates every vertex over the whole
space; ``per_cluster`` interpolates each *group* of vertices (a control
cluster, a part's PSD shapes) over the channels of the joints that drive it
(`drivers`), from the samples at which it has data (`interpolations`). Groups
with the same channels and samples share one interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccm_cli import tol
from ccm_cli.errors import InputError
from ccm_cli.skeleton import Poses

ROTATION, TRANSLATION, SCALE = "rotation", "translation", "scale"


def wrap_angle(d: np.ndarray) -> np.ndarray:
    """Wrap angle differences (radians) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - d, 2.0 * np.pi)


@dataclass(frozen=True)
class PoseSpace:
    """The coordinates of pose space for one method.

    Attributes
    ----------
    channels : list of (bone index, channel name), in bone order
    size : float, the rig's size (bind bounding-box diagonal)
    bone_names : list of str, for messages
    """

    channels: list
    size: float
    bone_names: list

    @property
    def is_rotation(self) -> np.ndarray:
        """(D,) bool: which coordinates are rotations (wrapped in distances)."""
        flags = []
        for _, ch in self.channels:
            flags += [True] if ch == ROTATION else [False, False]
        return np.array(flags, dtype=bool)

    def check_scales(self, poses: Poses, labels) -> None:
        """Refuse a scale <= 0 on a channel of this space (its log is taken).

        ``labels(i)`` names pose ``i`` in the message ("frame 12", "pose bend90").
        """
        for b, ch in self.channels:
            if ch != SCALE:
                continue
            bad = np.nonzero(~np.all(poses.scale[:, b] > 0, axis=-1))[0]
            if len(bad):
                raise InputError(
                    f"{labels(int(bad[0]))}: bone {self.bone_names[b]!r} has scale "
                    f"{poses.scale[bad[0], b].tolist()}, expected > 0 (pose space takes its log)"
                )

    def vectors(self, poses: Poses) -> np.ndarray:
        """Pose vectors, (F, D). Scales must have been checked (> 0)."""
        cols = []
        for b, ch in self.channels:
            if ch == ROTATION:
                cols.append(np.radians(poses.rotation[:, b])[:, None])
            elif ch == TRANSLATION:
                cols.append(poses.translation[:, b] / self.size)
            else:
                cols.append(np.log(poses.scale[:, b]))
        if not cols:
            return np.zeros((len(poses), 0))
        return np.concatenate(cols, axis=1)

    def distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Distances between every row of ``a`` (F, D) and of ``b`` (K, D): (F, K)."""
        d = a[:, None, :] - b[None, :, :]
        rot = self.is_rotation
        d[..., rot] = wrap_angle(d[..., rot])
        return np.sqrt(np.einsum("fkd,fkd->fk", d, d))


def _refuse_coincident(dist: np.ndarray, labels: list) -> None:
    """Refuse two points at distance 0 (``dist`` (P, P) with an infinite diagonal)."""
    k, l = np.unravel_index(np.argmin(dist), dist.shape)
    if dist[k, l] == 0.0:
        k, l = sorted((int(k), int(l)))
        raise InputError(
            f"{labels[k]} and {labels[l]} are the same point in pose space; "
            "expected distinct sample poses"
        )


@dataclass(frozen=True)
class RBF:
    """Gaussian RBF interpolation over the rest pose and K sample poses.

    Attributes
    ----------
    space : PoseSpace
    points : (K+1, D) float, ``points[0]`` is the rest pose
    sigma : float
    solve : (K+1, K+1) float, ``(Phi + lambda D)^-1``
    """

    space: PoseSpace
    points: np.ndarray
    sigma: float
    solve: np.ndarray

    @classmethod
    def build(
        cls,
        space: PoseSpace,
        sample_points: np.ndarray,
        names: list,
        *,
        rbf_width: float | None = None,
        rbf_regularization: float = 0.0,
    ) -> RBF:
        """Interpolation over ``sample_points`` (K, D), named ``names`` for errors."""
        points = np.vstack([np.zeros((1, sample_points.shape[1])), sample_points])
        labels = ["the rest pose"] + [f"pose {n!r}" for n in names]
        dist = space.distances(points, points)
        np.fill_diagonal(dist, np.inf)
        _refuse_coincident(dist, labels)
        sigma = float(np.mean(np.min(dist, axis=1))) if rbf_width is None else float(rbf_width)
        np.fill_diagonal(dist, 0.0)
        phi = np.exp(-((dist / sigma) ** 2))
        reg = np.full(len(points), float(rbf_regularization))
        reg[0] = 0.0
        system = phi + np.diag(reg)
        # Distinct poses can still make Phi singular to working precision: poses
        # very close for their width, or a width so large that every phi is 1.
        # Its inverse would then turn the samples into huge, meaningless weights.
        condition = float(np.linalg.cond(system)) if np.all(np.isfinite(system)) else np.inf
        if not condition <= tol.RBF_CONDITION:
            np.fill_diagonal(dist, np.inf)
            k, l = sorted(int(i) for i in np.unravel_index(np.argmin(dist), dist.shape))
            raise InputError(
                f"the pose-space interpolation is singular to working precision (condition "
                f"number {condition:.3g}, over {tol.RBF_CONDITION:.0e}) with rbf_width "
                f"{sigma:.6g}: the closest poses, {labels[k]} and {labels[l]}, are "
                f"{dist[k, l]:.3g} apart; expected sample poses farther apart for that width "
                "(set a smaller rbf_width, or rbf_regularization > 0)"
            )
        solve = np.linalg.inv(system)
        return cls(space, points, sigma, solve)

    def weights(self, poses: Poses) -> np.ndarray:
        """``c(X)`` for every frame, (F, K+1); column 0 weighs the rest pose."""
        x = self.space.vectors(poses)
        phi = np.exp(-((self.space.distances(x, self.points) / self.sigma) ** 2))
        # Phi is symmetric, so c = phi @ solve; einsum keeps each frame's bits
        # independent of the batch it is computed in.
        return np.einsum("fl,lk->fk", phi, self.solve)


@dataclass(frozen=True)
class Linear:
    """Piecewise-linear interpolation over a pose space of one rotation.

    The points (rest at 0 and the K samples, wrapped to (-pi, pi]) are sorted;
    ``c`` is the partition of unity of the hat functions over them, and beyond
    the outermost point on either side that point's weight is 1 (it *holds*).
    Weights lie in [0, 1], sum to 1 and are exact at the points; a point added
    beyond the last one leaves the weights below the old last point as they were.

    Attributes
    ----------
    space : PoseSpace, of one rotation channel
    points : (K+1, 1) float, ``points[0]`` is the rest pose
    knots : (K+1,) float, the points' wrapped angles, increasing
    order : (K+1,) int, the point at each knot
    """

    space: PoseSpace
    points: np.ndarray
    knots: np.ndarray
    order: np.ndarray

    @classmethod
    def build(cls, space: PoseSpace, sample_points: np.ndarray, names: list) -> Linear:
        """Interpolation over ``sample_points`` (K, 1), named ``names`` for errors."""
        if space.is_rotation.tolist() != [True]:
            raise InputError(
                f"interpolation 'linear' needs a pose space of one rotation; its channels are "
                f"{describe_channels(space)}; expected sample poses that name one rotation "
                "(or interpolation=gaussian)"
            )
        points = np.vstack([np.zeros((1, 1)), sample_points])
        labels = ["the rest pose"] + [f"pose {n!r}" for n in names]
        dist = space.distances(points, points)
        np.fill_diagonal(dist, np.inf)
        _refuse_coincident(dist, labels)
        angle = wrap_angle(points[:, 0])
        order = np.argsort(angle, kind="stable")
        return cls(space, points, angle[order], order)

    def weights(self, poses: Poses) -> np.ndarray:
        """``c(X)`` for every frame, (F, K+1); column 0 weighs the rest pose."""
        x = wrap_angle(self.space.vectors(poses)[:, 0])
        knots = self.knots
        i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2)
        lo, hi = knots[i], knots[i + 1]
        t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
        c = np.zeros((len(x), len(knots)))
        frames = np.arange(len(x))
        c[frames, self.order[i]] = 1.0 - t
        c[frames, self.order[i + 1]] = t
        return c


def describe_channels(space: PoseSpace) -> str:
    """``bone 'lower' rotation, bone 'hand' translation (3 components)``."""
    if not space.channels:
        return "none"
    names = ", ".join(f"bone {space.bone_names[b]!r} {ch}" for b, ch in space.channels)
    count = len(space.is_rotation)
    return f"{names} ({count} component{'' if count == 1 else 's'})"


def drivers(parent: np.ndarray, bones) -> np.ndarray:
    """The joints that drive vertices weighted on ``bones`` (J): the bones on
    the paths from the lowest common ancestor of J (excluded) down to each
    bone of J (included); where J has no common ancestor, the paths from each
    tree's root (included); J itself where that leaves nothing (one bone).

    Parameters
    ----------
    parent : (B,) int, -1 for a root
    bones : iterable of int, J

    Returns
    -------
    (d,) int, sorted
    """
    chains = []  # per bone of J, the bone and its ancestors, upwards
    for b in sorted({int(j) for j in bones}):
        chain = [b]
        while parent[chain[-1]] >= 0:
            chain.append(int(parent[chain[-1]]))
        chains.append(chain)
    if not chains:
        return np.zeros(0, dtype=np.int64)
    common = set(chains[0]).intersection(*chains[1:])
    found = set()
    if not common:
        found = set().union(*chains)
    else:
        lowest = next(b for b in chains[0] if b in common)
        for chain in chains:
            found.update(chain[: chain.index(lowest)])
    if not found:
        found = {chain[0] for chain in chains}
    return np.array(sorted(found), dtype=np.int64)


@dataclass(frozen=True)
class Group:
    """Vertices that share one interpolation under ``pose_space=per_cluster``.

    Attributes
    ----------
    label : str, for messages (``cluster 'elbow' of part 'arm'``)
    path : str, its JSON path, for messages
    vertices : (m,) int, flat vertex indices
    """

    label: str
    path: str
    vertices: np.ndarray


@dataclass(frozen=True)
class Scope:
    """One interpolation and the method's sample poses it weighs.

    Attributes
    ----------
    interpolation : `RBF` or `Linear`
    poses : (K,) int, indices into the method's sample poses: column k + 1 of
        the interpolation's weights is pose ``poses[k]``
    """

    interpolation: RBF | Linear
    poses: np.ndarray


@dataclass(frozen=True)
class Interpolations:
    """A method's sample weights over pose space.

    Attributes
    ----------
    names : list of str, the method's sample poses (the distinct poses its samples use)
    scopes : list of `Scope`
    group_scope : (G,) int, each group's scope (-1: the group has no sample)
    space : PoseSpace or None, every channel a scope reads (their scales must be > 0)
    """

    names: list
    scopes: list
    group_scope: np.ndarray
    space: PoseSpace | None

    def check_scales(self, poses: Poses, labels) -> None:
        if self.space is not None:
            self.space.check_scales(poses, labels)

    def weights(self, poses: Poses) -> list:
        """Per scope, the sample weights without the rest pose's, (F, K) each."""
        return [scope.interpolation.weights(poses)[:, 1:] for scope in self.scopes]


_ORDER = {ROTATION: 0, TRANSLATION: 1, SCALE: 2}


def interpolations(rig, samples, groups: list, settings: dict) -> Interpolations:
    """The interpolations of a method's samples, by its ``pose_space`` and
    ``interpolation`` settings.

    Parameters
    ----------
    rig : model.RigData
    samples : model.Samples
    groups : list of `Group`; under ``pose_space=global`` every group gets the one scope
    settings : dict with ``pose_space``, ``interpolation``, ``rbf_width`` and
        ``rbf_regularization``

    Raises
    ------
    InputError
        Two sample poses (or one and the rest pose) at distance 0 in a scope's
        space; ``linear`` on a space that is not one rotation; a singular RBF.
    """
    names = samples.poses
    if not names:
        return Interpolations(names, [], np.full(len(groups), -1), None)
    named = {(b, ch) for n in names for b, ch in rig.pose_channels[n]}
    channels = sorted(named, key=lambda bc: (bc[0], _ORDER[bc[1]]))
    space = PoseSpace(channels, rig.size, rig.skeleton.names)
    poses = rig.named_poses(names)
    try:
        space.check_scales(poses, lambda i: f"pose {names[i]!r}")
    except InputError as exc:
        exc.file, exc.path = rig.file, "poses"
        raise
    vectors = space.vectors(poses)  # (K, D)
    if settings.get("pose_space") == "global":
        try:
            interpolation = _build(space, vectors, names, settings)
        except InputError as exc:
            if settings.get("interpolation") == "linear" and len(space.is_rotation) != 1:
                exc.message = f"the rig's one pose space of {samples.source}: {exc.message}"
                exc.path = samples.source
            exc.file, exc.path = rig.file, exc.path or "poses"
            raise
        scope = Scope(interpolation, np.arange(len(names)))
        return Interpolations(names, [scope], np.zeros(len(groups), dtype=np.int64), space)

    # Each channel's columns in the pose vectors.
    width = [1 if ch == ROTATION else 2 for _, ch in channels]
    start = np.concatenate([[0], np.cumsum(width)])
    pose_index = np.array([names.index(p) for p in samples.pose], dtype=np.int64)
    scopes, found, group_scope, used = [], {}, np.full(len(groups), -1), set()
    for g, group in enumerate(groups):
        has = np.zeros(len(names), dtype=bool)
        has[pose_index[np.isin(samples.vertex, group.vertices)]] = True
        ks = np.nonzero(has)[0]
        if not len(ks):
            continue
        bones = np.nonzero(np.any(rig.weights[group.vertices] > 0, axis=0))[0]
        driving = set(drivers(rig.skeleton.parent, bones).tolist())
        chosen = [i for i, (b, _) in enumerate(channels) if b in driving]
        key = (tuple(chosen), tuple(ks.tolist()))
        if key not in found:
            sub = PoseSpace([channels[i] for i in chosen], rig.size, rig.skeleton.names)
            columns = [c for i in chosen for c in range(start[i], start[i + 1])]
            points = vectors[np.ix_(ks, columns)]
            group_names = [names[k] for k in ks]
            _refuse_coincident_in_group(rig, samples, group, sub, points, group_names, driving)
            try:
                interpolation = _build(sub, points, group_names, settings)
            except InputError as exc:
                exc.message = f"{group.label}: {exc.message}"
                exc.file, exc.path = rig.file, group.path
                raise
            found[key] = len(scopes)
            scopes.append(Scope(interpolation, ks))
            used.update(chosen)
        group_scope[g] = found[key]
    union = PoseSpace([channels[i] for i in sorted(used)], rig.size, rig.skeleton.names)
    return Interpolations(names, scopes, group_scope, union if used else None)


def _build(space, points, names, settings):
    """An `RBF` or a `Linear` interpolation, by ``settings``."""
    if settings.get("interpolation") == "linear":
        return Linear.build(space, points, names)
    return RBF.build(
        space,
        points,
        names,
        rbf_width=settings.get("rbf_width"),
        rbf_regularization=settings.get("rbf_regularization") or 0.0,
    )


def _refuse_coincident_in_group(rig, samples, group, space, points, names, driving) -> None:
    """Refuse a group's restricted sample at distance 0 from the rest pose or
    from another one, naming the group, both poses and the channels it sees."""
    points = np.vstack([np.zeros((1, points.shape[1])), points])
    dist = space.distances(points, points)
    np.fill_diagonal(dist, np.inf)
    if not np.any(dist == 0.0):
        return
    k, l = sorted(int(i) for i in np.argwhere(dist == 0.0)[0])
    labels = ["the rest pose"] + [f"pose {n!r}" for n in names]
    bones = ", ".join(repr(rig.skeleton.names[b]) for b in sorted(driving))
    raise InputError(
        f"{group.label}: {labels[k]} and {labels[l]} are the same point in its pose space "
        f"(the joints that drive it: bones {bones}; channels: {describe_channels(space)}); "
        "expected sample poses that move those joints, each differently "
        "(or pose_space=global)",
        file=rig.file,
        path=samples.path(names[l - 1], group.vertices),
    )
