"""The bone hierarchy: poses (offsets from the bind values, docs/method.md §1) to world
matrices for many frames at once."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccm_cli import transforms


@dataclass(frozen=True)
class Poses:
    """Per-frame offsets from the bind values, for every bone.

    Attributes
    ----------
    rotation : (F, B) float
        Degrees added to the bind rotation.
    translation : (F, B, 2) float
        Added to the bind (x, y).
    scale : (F, B, 2) float
        Multiplies the bind scale.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: np.ndarray

    @classmethod
    def rest(cls, frames: int, bones: int) -> Poses:
        return cls(
            np.zeros((frames, bones)),
            np.zeros((frames, bones, 2)),
            np.ones((frames, bones, 2)),
        )

    def __len__(self) -> int:
        return self.rotation.shape[0]

    def __getitem__(self, index) -> Poses:
        return Poses(self.rotation[index], self.translation[index], self.scale[index])

    @staticmethod
    def stack(poses) -> Poses:
        return Poses(
            np.concatenate([p.rotation for p in poses]),
            np.concatenate([p.translation for p in poses]),
            np.concatenate([p.scale for p in poses]),
        )


@dataclass(frozen=True)
class Skeleton:
    """A forest of bones, ordered parents first.

    Attributes
    ----------
    names : list of str, length B
    parent : (B,) int, -1 for a root; ``parent[j] < j``
    xy : (B, 2) float, bind translation
    rotation : (B,) float, bind rotation in degrees
    scale : (B, 2) float, bind scale
    length : (B,) float
    """

    names: list
    parent: np.ndarray
    xy: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    length: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)

    def world(self, poses: Poses) -> np.ndarray:
        """World matrices ``W_j = W_parent · L_j``, shape (F, B, 3, 3)."""
        return np.ascontiguousarray(self.world_last(poses).transpose(3, 0, 1, 2))

    def world_last(self, poses: Poses) -> np.ndarray:
        """The same, frames last: (B, 3, 3, F), each bone's (3, 3, F) contiguous
        (`transforms.matmul_last`; the same bits as products over (F, 3, 3))."""
        local = transforms.trs(
            (self.xy[:, 0] + poses.translation[..., 0]).T,
            (self.xy[:, 1] + poses.translation[..., 1]).T,
            (self.rotation + poses.rotation).T,
            (self.scale[:, 0] * poses.scale[..., 0]).T,
            (self.scale[:, 1] * poses.scale[..., 1]).T,
        )  # (B, F, 3, 3)
        local = np.ascontiguousarray(local.transpose(0, 2, 3, 1))
        world = np.empty_like(local)
        for j, p in enumerate(self.parent.tolist()):
            if p < 0:
                world[j] = local[j]
            else:
                world[j] = transforms.matmul_last(world[p], local[j])
        return world

    def bind_world(self) -> np.ndarray:
        """Bind world matrices ``B_j``, shape (B, 3, 3)."""
        return self.world(Poses.rest(1, self.n))[0]

    def segments(self, world: np.ndarray) -> np.ndarray:
        """Bone head and tail in world space, (F, B, 2, 2): the head at the
        bone's origin, the tail at ``length`` along its local x axis."""
        heads = world[..., :2, 2]
        tails = heads + world[..., :2, 0] * self.length[:, None]
        return np.stack([heads, tails], axis=-2)
