"""The control cluster method (Bukatov, Gridchina and Zastavnoy 2013), SPEC §3.

Control-cluster vertices get sample corrections in bone-local space,
interpolated over pose space; every other fixed vertex (bound to one bone) moves
rigidly by LBS; the free vertices between them lie on a closed cardinal spline
through the fixed vertices, at their bind (or current LBS) arc-length fraction,
plus their bind offset from the bind-pose spline carried in the spline's moving
frame (``detail``). Interior mesh vertices (SPEC §6) follow the outline's
corrections by mean value coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccm_cli import splines, tol, transforms
from ccm_cli.errors import InputError
from ccm_cli.geometry import closed_edge_lengths, mean_value_coordinates
from ccm_cli.layout import CLUSTER, RIGID
from ccm_cli.methods import Chunk, Method, register
from ccm_cli.posespace import sample_rbf


@dataclass
class _Outline:
    """Precomputed spline data of one part's outline (local outline indices).

    Attributes
    ----------
    fixed : (m,) int, fixed vertices in outline order
    free : (r,) int, free vertices
    segment : (r,) int, the segment (fixed[s] -> fixed[s+1 mod m]) of each free vertex
    pos, pos_a, pos_b : (r,) int, positions along the outline counted from
        fixed[0]: of the free vertex and of its segment's ends (pos_b may be n_out)
    u_bind : (r,) float, bind arc-length fraction
    offset : (r, 2) float, bind offset from the bind spline in its (T_B, N_B) frame
    tangent_bind : (r, 2) float, T_B
    """

    fixed: np.ndarray
    free: np.ndarray
    segment: np.ndarray
    pos: np.ndarray
    pos_a: np.ndarray
    pos_b: np.ndarray
    u_bind: np.ndarray
    offset: np.ndarray
    tangent_bind: np.ndarray


@register
class CCM(Method):
    name = "ccm"
    settings_keys = (
        "tension",
        "parameterization",
        "free_parameter",
        "detail",
        "rbf_width",
        "rbf_regularization",
    )

    def __init__(self, rig, settings):
        super().__init__(rig, settings)
        self.alpha = splines.ALPHA[settings["parameterization"]]
        self.tension = float(settings["tension"])
        self.detail = bool(settings["detail"])
        self.lbs_parameter = settings["free_parameter"] == "lbs"
        self.eps = tol.TANGENT * rig.size
        self._build_clusters()
        self.outlines = [self._build_outline(part) for part in rig.parts]
        self.mvc = [
            mean_value_coordinates(rig.rest[p.outline], rig.rest[p.interior])
            if p.n_interior
            else None
            for p in rig.parts
        ]

    # -- control clusters -------------------------------------------------

    def _build_clusters(self) -> None:
        rig = self.rig
        samples = rig.cluster_samples
        self.rbf, names = sample_rbf(rig, samples, self.settings)
        self.vertices = np.unique(samples.vertex)
        if self.rbf is None:
            return
        # Only the bones that carry weight on a sampled cluster vertex matter.
        w = rig.weights[self.vertices]
        self.bones = np.nonzero(np.any(w > 0, axis=0))[0]
        self.cluster_weights = w[:, self.bones]

        row = np.array([names.index(p) for p in samples.pose], dtype=np.int64)
        col = np.searchsorted(self.vertices, samples.vertex)
        world = rig.skeleton.world(rig.named_poses(names))[:, self.bones]  # (K, Bu, 3, 3)
        uses = rig.weights[samples.vertex][:, self.bones] > 0  # (S, Bu)
        singular = transforms.is_singular(world[row]) & uses
        if np.any(singular):
            s, j = (int(a[0]) for a in np.nonzero(singular))
            raise InputError(
                f"bone {rig.skeleton.names[self.bones[j]]!r} has a singular world matrix at "
                f"pose {samples.pose[s]!r}; expected an invertible one where a cluster "
                "sample uses it",
                file=rig.file,
                path="cluster_samples",
            )
        sample_local = transforms.apply(
            transforms.inverse_affine(world[row]), samples.position[:, None, :]
        )  # (S, Bu, 2)
        bind_local = transforms.apply(
            rig.bind_inv[self.bones][None], rig.rest[samples.vertex][:, None, :]
        )
        d = np.where(uses[..., None], sample_local - bind_local, 0.0)
        self.delta = np.zeros((len(names), len(self.vertices), len(self.bones), 2))
        self.delta[row, col] = d

    def check(self, chunk: Chunk) -> None:
        if self.rbf is not None:
            self.rbf.space.check_scales(chunk.poses, lambda i: f"frame {chunk.frames[i]}")

    # -- free vertices ----------------------------------------------------

    def _build_outline(self, part) -> _Outline | None:
        rig = self.rig
        kinds = rig.kinds[part.outline]
        fixed = np.nonzero((kinds == RIGID) | (kinds == CLUSTER))[0]
        free = np.nonzero(~((kinds == RIGID) | (kinds == CLUSTER)))[0]
        if not len(free):
            return None
        if len(fixed) < 3:
            self.warnings.append(
                f"part {part.name!r} has {len(fixed)} fixed outline vertices (fewer than 3): "
                "its free vertices stay at their LBS positions"
            )
            return None
        n_out = part.n_outline
        pos_fixed = fixed - fixed[0]
        pos = (free - fixed[0]) % n_out
        segment = np.searchsorted(pos_fixed, pos, side="right") - 1
        pos_a = pos_fixed[segment]
        pos_b = np.append(pos_fixed, n_out)[segment + 1]
        outline = _Outline(fixed, free, segment, pos, pos_a, pos_b, None, None, None)

        bind = rig.rest[part.outline][None]  # (1, n_out, 2)
        outline.u_bind = self._fractions(outline, bind)[0]
        s_bind, ds_bind = self._spline(outline, bind[:, fixed], outline.u_bind[None])
        tangent = self._directions(outline, ds_bind, bind[:, fixed], fallback=None)[0]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
        off = rig.rest[part.start + free] - s_bind[0]
        outline.offset = np.stack(
            [np.einsum("rd,rd->r", off, tangent), np.einsum("rd,rd->r", off, normal)], -1
        )
        outline.tangent_bind = tangent
        return outline

    def _fractions(self, outline: _Outline, points: np.ndarray) -> np.ndarray:
        """Arc-length fraction of each free vertex along its run, (F, r)."""
        start = outline.fixed[0]
        edges = np.roll(closed_edge_lengths(points), -start, axis=-1)  # from fixed[0]
        cum = np.concatenate([np.zeros(edges.shape[:-1] + (1,)), np.cumsum(edges, -1)], -1)
        along = cum[:, outline.pos] - cum[:, outline.pos_a]
        total = cum[:, outline.pos_b] - cum[:, outline.pos_a]
        even = (outline.pos - outline.pos_a) / (outline.pos_b - outline.pos_a)
        ok = total > self.eps
        return np.where(ok, along / np.where(ok, total, 1.0), even)

    def _spline(self, outline: _Outline, fixed_points: np.ndarray, u: np.ndarray):
        """Points and u-derivatives of the spline at each free vertex, (F, r, 2) each."""
        spacing = splines.knot_spacings(fixed_points, self.alpha)
        tangents = splines.tangents(fixed_points, spacing, self.tension)
        a = outline.segment
        b = (a + 1) % len(outline.fixed)
        args = (fixed_points[:, a], tangents[:, a], fixed_points[:, b], tangents[:, b])
        h = spacing[:, a]
        return (
            splines.hermite(*args, h, u),
            splines.hermite(*args, h, u, derivative=True),
        )

    def _directions(self, outline, derivative, fixed_points, *, fallback):
        """Unit tangents from spline derivatives, (F, r, 2): where one is too
        short, the chord of its segment; where that vanishes, ``fallback``
        (the bind tangent; the x axis for the bind spline itself)."""
        a = outline.segment
        b = (a + 1) % len(outline.fixed)
        chord = fixed_points[:, b] - fixed_points[:, a]
        length = np.linalg.norm(derivative, axis=-1, keepdims=True)
        chord_length = np.linalg.norm(chord, axis=-1, keepdims=True)
        if fallback is None:
            fallback = np.broadcast_to(np.array([1.0, 0.0]), derivative.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(
                length > self.eps,
                derivative / length,
                np.where(chord_length > self.eps, chord / chord_length, fallback),
            )
        return out

    # -- evaluation -------------------------------------------------------

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        rig = self.rig
        lbs = chunk.lbs
        out = lbs.copy()
        if self.rbf is not None and len(self.vertices):
            c = self.rbf.weights(chunk.poses)[:, 1:]
            local = np.einsum("fk,kvbd->fvbd", c, self.delta)
            linear = chunk.world[:, self.bones, :2, :2]
            out[:, self.vertices] += np.einsum(
                "vb,fbij,fvbj->fvi", self.cluster_weights, linear, local
            )
        for part, outline in zip(rig.parts, self.outlines, strict=True):
            if outline is None:
                continue
            current = out[:, part.outline]
            fixed_points = current[:, outline.fixed]
            if self.lbs_parameter:
                u = self._fractions(outline, lbs[:, part.outline])
            else:
                u = np.broadcast_to(outline.u_bind, (len(chunk), len(outline.free)))
            points, derivative = self._spline(outline, fixed_points, u)
            if self.detail:
                t = self._directions(
                    outline, derivative, fixed_points, fallback=outline.tangent_bind[None]
                )
                n = np.stack([-t[..., 1], t[..., 0]], axis=-1)
                points = (
                    points + outline.offset[None, :, 0:1] * t + outline.offset[None, :, 1:2] * n
                )
            out[:, part.start + outline.free] = points
        for part, mvc in zip(rig.parts, self.mvc, strict=True):
            if mvc is not None:
                correction = out[:, part.outline] - lbs[:, part.outline]
                out[:, part.interior] += np.einsum("io,fod->fid", mvc, correction)
        return out
