"""Pose space and its Gaussian radial basis interpolation (SPEC §3), shared by
PSD (Lewis, Cordner and Fong 2000) and CCM.

A method's sample poses ``X_1..X_K`` and the rest pose ``X_0`` are points in a
space whose coordinates are the channels the samples name: rotation offsets in
radians (differences wrapped to (-pi, pi]), translation offsets divided by the
rig's size, logs of scale. ``c(X) = (Phi + lambda D)^-1 phi(X)`` weighs the
samples at any pose; at lambda = 0 each sample is reproduced exactly, and the
rest pose is never regularized, so corrections vanish at rest.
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
        k, l = np.unravel_index(np.argmin(dist), dist.shape)
        if dist[k, l] == 0.0:
            k, l = sorted((int(k), int(l)))
            raise InputError(
                f"{labels[k]} and {labels[l]} are the same point in pose space; "
                "expected distinct sample poses"
            )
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


def sample_rbf(rig, samples, settings: dict) -> tuple[RBF, list] | tuple[None, list]:
    """The RBF over a method's sample poses (the distinct poses its samples use).

    Parameters
    ----------
    rig : model.RigData
    samples : model.Samples
    settings : dict with ``rbf_width`` and ``rbf_regularization``

    Returns
    -------
    (RBF or None when there are no samples, list of pose names in RBF order)
    """
    names = samples.poses
    if not names:
        return None, names
    named = {(b, ch) for n in names for b, ch in rig.pose_channels[n]}
    order = {ROTATION: 0, TRANSLATION: 1, SCALE: 2}
    channels = sorted(named, key=lambda bc: (bc[0], order[bc[1]]))
    space = PoseSpace(channels, rig.size, rig.skeleton.names)
    poses = rig.named_poses(names)
    try:
        space.check_scales(poses, lambda i: f"pose {names[i]!r}")
        rbf = RBF.build(
            space,
            space.vectors(poses),
            names,
            rbf_width=settings.get("rbf_width"),
            rbf_regularization=settings.get("rbf_regularization") or 0.0,
        )
    except InputError as exc:
        exc.file, exc.path = exc.file or rig.file, exc.path or "poses"
        raise
    return rbf, names
