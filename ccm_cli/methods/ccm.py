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
from ccm_cli.geometry import mean_value_coordinates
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
    basis : (r, 8) float, Hermite basis and derivative at ``u_bind``
    segments : (S,) int, the segments that hold free vertices; which : (r,) int into them
    near : (S, 4) int, fixed-vertex numbers a-1, a, a+1, a+2 (mod m) per segment
    blocks : list of (r0, r1, c0, c1, points, derivatives): the bind basis as
        dense blocks over runs of segments (free vertices ordered by segment),
        so that the spline at ``u_bind`` is a few small GEMMs per chunk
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
    basis: np.ndarray | None = None
    segments: np.ndarray | None = None
    which: np.ndarray | None = None
    near: np.ndarray | None = None
    blocks: list | None = None


#: Segments per dense block of the bind basis: 16 segments are 64 columns.
BLOCK_SEGMENTS = 16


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
        # Each vertex's own influences (largest first, zero-padded): the chunk's
        # work then grows with the influences, not with every bone clusters use.
        cw = self.cluster_weights
        count = max(1, int(np.max(np.count_nonzero(cw > 0, axis=1))))
        own = np.argsort(-cw, axis=1, kind="stable")[:, :count]  # into self.bones
        self.own_bones = self.bones[own]  # (v, I)
        self.own_weights = np.take_along_axis(cw, own, axis=1)
        self.delta_own = np.take_along_axis(self.delta, own[None, :, :, None], axis=2)

    def check(self, chunk: Chunk) -> None:
        if self.rbf is not None:
            self.rbf.space.check_scales(chunk.poses, lambda i: f"frame {chunk.frames[i]}")

    # -- free vertices ----------------------------------------------------
    #
    # The spline works "vertex-major": points as (m, 2, F), frames last, so
    # every step is a few contiguous passes over small rows, and the Hermite
    # basis of each free vertex, constant in time under ``free_parameter=bind``,
    # is computed once. That layout makes the segment gathers and the basis
    # products ~10x faster than on (F, m, 2) (docs/performance.md).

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
        # Free vertices in outline order from fixed[0], so each segment's run
        # is consecutive (the blocks of the bind basis rely on it).
        order = np.argsort(pos, kind="stable")
        free, pos, segment = free[order], pos[order], segment[order]
        pos_a = pos_fixed[segment]
        pos_b = np.append(pos_fixed, n_out)[segment + 1]
        outline = _Outline(fixed, free, segment, pos, pos_a, pos_b, None, None, None)
        # The segments that carry free vertices, and each free vertex's among them.
        outline.segments, outline.which = np.unique(segment, return_inverse=True)
        m = len(fixed)
        outline.near = (outline.segments[:, None] + np.arange(-1, 3)) % m  # (S, 4)

        bind = rig.rest[part.outline][None]  # (1, n_out, 2)
        outline.u_bind = self._fractions(outline, bind)[0]
        outline.basis = _hermite_basis(outline.u_bind)  # (r, 8)
        outline.blocks = _basis_blocks(outline.which, outline.basis)
        fixed_bind = rig.rest[part.start + fixed][:, :, None]  # (m, 2, 1)
        s_bind, ds_bind, chord = self._spline(
            outline, fixed_bind[outline.near], lambda: fixed_bind, outline.basis, blocks=None
        )
        fallback = np.array([1.0, 0.0])[None, :, None]
        tangent = self._directions(ds_bind, chord, fallback)[..., 0]  # (r, 2)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
        off = rig.rest[part.start + free] - s_bind[..., 0]
        outline.offset = np.stack(
            [np.einsum("rd,rd->r", off, tangent), np.einsum("rd,rd->r", off, normal)], -1
        )
        outline.tangent_bind = tangent
        return outline

    def _fractions(self, outline: _Outline, points: np.ndarray) -> np.ndarray:
        """Arc-length fraction of each free vertex along its run, (F, r)."""
        start = outline.fixed[0]
        points = np.roll(points, -start, axis=-2)  # from fixed[0]
        step = np.empty(points.shape)
        step[:, :-1] = points[:, 1:] - points[:, :-1]
        step[:, -1] = points[:, 0] - points[:, -1]
        edges = np.sqrt(step[..., 0] * step[..., 0] + step[..., 1] * step[..., 1])
        cum = np.concatenate([np.zeros(edges.shape[:-1] + (1,)), np.cumsum(edges, -1)], -1)
        along = cum[:, outline.pos] - cum[:, outline.pos_a]
        total = cum[:, outline.pos_b] - cum[:, outline.pos_a]
        even = (outline.pos - outline.pos_a) / (outline.pos_b - outline.pos_a)
        ok = total > self.eps
        return np.where(ok, along / np.where(ok, total, 1.0), even)

    def _spline(
        self, outline: _Outline, near: np.ndarray, fixed_points, basis: np.ndarray, blocks=None
    ):
        """Points and u-derivatives of the spline at each free vertex, and the
        chords of their segments, (r, 2, F) each.

        Only the fixed points around segments that hold free vertices enter:
        a segment a -> b = a+1 needs P[a-1..a+2] for its tangents.

        Parameters
        ----------
        near : (S, 4, 2, F) float, ``P[a-1], P[a], P[a+1], P[a+2]`` per segment
        fixed_points : callable returning all fixed points (m, 2, F), needed
            only when a knot spacing is zero (replaced by its frame's mean)
        basis : (r, 8) or (r, 8, F) float, from `_hermite_basis`
        blocks : `_Outline.blocks` for ``basis`` (the bind basis), or None
        """
        chords = _length(near[:, 1:] - near[:, :-1], axis=2)  # (S, 3, F)
        spacing = chords if self.alpha == 1.0 else chords**self.alpha
        spacing = np.where(chords > 0, spacing, 0.0)
        if not np.all(spacing > 0):
            # splines.knot_spacings works frame-major: (F, m, 2) -> (F, m).
            every = splines.knot_spacings(fixed_points().transpose(2, 0, 1), self.alpha).T
            spacing = every[outline.near[:, :3]]
        q = 1.0 - self.tension
        tangent_a = q * (near[:, 2] - near[:, 0]) / (spacing[:, 0] + spacing[:, 1])[:, None]
        tangent_b = q * (near[:, 3] - near[:, 1]) / (spacing[:, 1] + spacing[:, 2])[:, None]
        h = spacing[:, 1, None]
        # Per segment P_a, P_b, h m_a, h m_b, (S, 4, 2, F); then per free vertex.
        ends = np.stack([near[:, 1], near[:, 2], h * tangent_a, h * tangent_b], 1)
        n_seg, _, _, f = ends.shape
        r = len(outline.which)
        if blocks is not None:
            # (rows, 4 segments) @ (4 segments, 2F) per block: no per-vertex gather.
            flat = ends.reshape(n_seg * 4, 2 * f)
            points = np.empty((r, 2 * f))
            derivative = np.empty((r, 2 * f))
            for r0, r1, c0, c1, b_points, b_derivative in blocks:
                np.matmul(b_points, flat[c0:c1], out=points[r0:r1])
                np.matmul(b_derivative, flat[c0:c1], out=derivative[r0:r1])
            points, derivative = points.reshape(r, 2, f), derivative.reshape(r, 2, f)
        else:
            ends_v = ends[outline.which]
            if basis.ndim == 2:
                both = np.einsum(
                    "rjk,rkx->rjx", basis.reshape(r, 2, 4), ends_v.reshape(r, 4, 2 * f)
                )
                points = both[:, 0].reshape(r, 2, f)
                derivative = both[:, 1].reshape(r, 2, f)
            else:
                points = np.einsum("rkdf,rkf->rdf", ends_v, basis[:, :4])
                derivative = np.einsum("rkdf,rkf->rdf", ends_v, basis[:, 4:])
        which = outline.which
        return points, derivative, (lambda: (ends[:, 1] - ends[:, 0])[which])

    def _directions(self, derivative, chord, fallback):
        """Unit tangents from spline derivatives, (r, 2, F): where one is too
        short, the chord of its segment; where that vanishes, ``fallback``
        (the bind tangent; the x axis for the bind spline itself)."""
        length = _length(derivative)[:, None]
        if np.all(length > self.eps):
            return derivative / length
        chord = chord()
        chord_length = _length(chord)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(
                length > self.eps,
                derivative / length,
                np.where(chord_length > self.eps, chord / chord_length, fallback),
            )

    # -- evaluation -------------------------------------------------------

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        rig = self.rig
        lbs = chunk.lbs
        out = lbs.copy()
        if self.rbf is not None and len(self.vertices):
            out[:, self.vertices] += self._cluster_corrections(chunk)
        for part, outline in zip(rig.parts, self.outlines, strict=True):
            if outline is None:
                continue
            fixed = part.start + outline.fixed
            near = out[:, fixed[outline.near]].transpose(1, 2, 3, 0)  # (S, 4, 2, F)
            if self.lbs_parameter:
                u = self._fractions(outline, lbs[:, part.outline])  # (F, r)
                basis = _hermite_basis(np.ascontiguousarray(u.T))  # (r, 8, F)
            else:
                basis = outline.basis
            points, derivative, chord = self._spline(
                outline,
                near,
                lambda f=fixed: out[:, f].transpose(1, 2, 0),
                basis,
                blocks=None if self.lbs_parameter else outline.blocks,
            )
            if self.detail:
                t = self._directions(derivative, chord, outline.tangent_bind[:, :, None])
                o0, o1 = outline.offset[:, 0, None], outline.offset[:, 1, None]
                tx, ty = t[:, 0], t[:, 1]
                # S(u) + [T N] offset, in place: N is T turned +90 degrees.
                points[:, 0] += o0 * tx - o1 * ty
                points[:, 1] += o0 * ty + o1 * tx
            out[:, part.start + outline.free] = points.transpose(2, 0, 1)
        for part, mvc in zip(rig.parts, self.mvc, strict=True):
            if mvc is not None:
                # One GEMM over the chunk: (interior, outline) @ (outline, F * 2).
                f = len(chunk)
                correction = out[:, part.outline] - lbs[:, part.outline]
                flat = np.ascontiguousarray(correction.transpose(1, 0, 2)).reshape(-1, f * 2)
                moved = (mvc @ flat).reshape(-1, f, 2)
                out[:, part.interior] += moved.transpose(1, 0, 2)
        return out

    def _cluster_corrections(self, chunk: Chunk) -> np.ndarray:
        """``sum_j w_j W_j sum_k c_k d_kj`` per cluster vertex, (F, v, 2), over
        each vertex's own influences only."""
        c = self.rbf.weights(chunk.poses)[:, 1:]
        local = np.einsum("fk,kvid->fvid", c, self.delta_own)  # (F, v, I, 2)
        linear = chunk.world[:, self.own_bones, :2, :2]  # (F, v, I, 2, 2)
        x, y = local[..., 0], local[..., 1]
        moved = np.stack(
            [
                linear[..., 0, 0] * x + linear[..., 0, 1] * y,
                linear[..., 1, 0] * x + linear[..., 1, 1] * y,
            ],
            axis=-1,
        )
        return np.einsum("fvid,vi->fvd", moved, self.own_weights)


def _length(v: np.ndarray, axis: int = 1) -> np.ndarray:
    """Lengths of vectors whose (x, y) run along ``axis``: sqrt of the sum of
    squares, as np.linalg.norm computes it (which is ~5x slower on an axis of two)."""
    index = (slice(None),) * (axis % v.ndim)
    x, y = v[index + (0,)], v[index + (1,)]  # views, where np.take would copy
    return np.sqrt(x * x + y * y)


def _hermite_basis(u: np.ndarray) -> np.ndarray:
    """`splines.hermite_basis` and its derivative at ``u`` (r,) or (r, F),
    stacked as (r, 8) or (r, 8, F): h00 h01 h10 h11, then their derivatives,
    in the order of the segment ends (P_a, P_b, h m_a, h m_b)."""
    h00, h10, h01, h11 = splines.hermite_basis(u)
    d00, d10, d01, d11 = splines.hermite_basis_derivative(u)
    return np.stack([h00, h01, h10, h11, d00, d01, d10, d11], axis=1)


def _basis_blocks(which: np.ndarray, basis: np.ndarray) -> list:
    """The per-vertex basis ``(r, 8)`` as dense blocks over runs of
    `BLOCK_SEGMENTS` segments: ``points[r0:r1] = b_points @ ends[c0:c1]`` with
    the segment ends flattened to rows ``4 s + k`` (P_a, P_b, h m_a, h m_b)."""
    blocks = []
    n_seg = int(which.max()) + 1 if len(which) else 0
    for s0 in range(0, n_seg, BLOCK_SEGMENTS):
        s1 = min(s0 + BLOCK_SEGMENTS, n_seg)
        r0, r1 = np.searchsorted(which, [s0, s1])
        rows = np.arange(r1 - r0)
        cols = 4 * (which[r0:r1] - s0)
        b_points = np.zeros((r1 - r0, 4 * (s1 - s0)))
        b_derivative = np.zeros_like(b_points)
        for k in range(4):
            b_points[rows, cols + k] = basis[r0:r1, k]
            b_derivative[rows, cols + k] = basis[r0:r1, 4 + k]
        blocks.append((int(r0), int(r1), 4 * s0, 4 * s1, b_points, b_derivative))
    return blocks
