"""Deformation methods behind one registry.

Every method is built once for a rig and its settings, then maps a chunk of
frames to positions of shape ``(F, n, 2)`` for every vertex (`layout.py` order).
A new method is one module with a `Method` subclass and one `register` line.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ccm_cli import transforms
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses


class Chunk:
    """A batch of frames: their poses, world matrices and the skinning
    matrices ``W_j B_j^-1``; LBS positions computed on first use.

    ``skinning`` is the rig's `lbs.Skinning` (built once per rig by the
    evaluator); without it one is built for this chunk. ``matrices``, if
    given, are ``(world, skin)`` for these frames, computed by the caller for
    many chunks at once (each frame's bits are its own: `transforms.matmul`). PSD and CCM run their
    own LBS product instead, which adds their corrections while it is in
    cache (PSD) or leaves out what the spline replaces (CCM).
    """

    def __init__(
        self, rig: RigData, poses: Poses, frames: np.ndarray, *, skinning=None, matrices=None
    ):
        self.rig = rig
        self.poses = poses
        self.frames = frames
        if matrices is None:
            world = rig.skeleton.world(poses)
            matrices = world, transforms.matmul(world, rig.bind_inv)
        #: (F, B, 3, 3) world matrices and skinning matrices ``W_j B_j^-1``
        self.world, self.skin = matrices
        self._skinning = skinning

    def __len__(self) -> int:
        return len(self.poses)

    @cached_property
    def lbs(self) -> np.ndarray:
        from ccm_cli.methods.lbs import Skinning

        skinning = self._skinning or Skinning(self.rig.weights, self.rig.rest)
        return skinning(self.skin)


class Method:
    """Base class: a deformation method built for one rig and settings."""

    #: registry name
    name: str = ""
    #: rig settings this method reads (and accepts as overrides); each is a
    #: field of `formats.Settings`, which says its type, range and default
    settings_keys: tuple = ()

    def __init__(self, rig: RigData, settings: dict):
        self.rig = rig
        self.settings = settings
        self.warnings: list[str] = []

    def check(self, chunk: Chunk) -> None:
        """Raise `InputError` when a frame of the chunk breaks a precondition."""

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        """Positions of every vertex, (F, n, 2)."""
        raise NotImplementedError


REGISTRY: dict[str, type[Method]] = {}


def register(cls: type[Method]) -> type[Method]:
    REGISTRY[cls.name] = cls
    return cls


def _load() -> None:
    from ccm_cli.methods import ccm, dqs, lbs, psd  # noqa: F401


_load()
