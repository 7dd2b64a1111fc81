"""The control cluster method (Bukatov, Gridchina and Zastavnoy 2013),
docs/method.md "CCM".

Control-cluster vertices get sample corrections in bone-local space,
interpolated over pose space (by default each cluster over the joints that
drive it: `posespace.interpolations`); every other fixed vertex (bound to one
bone) moves rigidly by LBS; the free vertices between them lie on a closed
cardinal spline through the fixed vertices (tension q, or a cluster's own at
its vertices), at their bind (or current LBS) arc-length fraction, plus their
bind offset from the bind-pose spline carried in the spline's moving frame
(``detail``). Interior mesh vertices (docs/method.md "Meshes") follow the
outline's corrections by mean value coordinates.

How a chunk is evaluated (docs/performance.md): LBS of the vertices whose
positions it needs (`lbs.Skinning`; free vertices only where the spline is not
enough: interiors and ``free_parameter=lbs`` need their LBS), the cluster
corrections added, then the splines of every outline at once. The spline math
is `ccm_cli.splines`'s, called through the module; this one decides which
vertices are fixed and free, where the free ones sit, and how the work is cut.
The windows ``P[a-1..a+2]`` of the segments with free vertices are gathered
from the current positions, and `splines.window_spacings` (with
`splines.knot_spacings` over the whole outline where a spacing is zero) and
`splines.hermite_ends` give the segment ends, planes (2F, 4S) (rows (x/y,
frame), columns (segment, P_a P_b h m_a h m_b)). Under ``free_parameter=bind``
the Hermite basis at each free vertex's bind fraction is constant, so for a
block of free vertices the points ``S``, the derivatives ``D`` and the detail
offset turned into the moving frame before its normalization, ``N = [D, D
turned +90°] (o0, o1)``, are GEMMs with matrices built once from
`splines.basis_matrix` (N mixes x and y: its left factor is the ends as (frame,
(x/y, column))); under ``free_parameter=lbs`` the fractions vary by frame and
each block evaluates the segments' cubics (`splines.power_coefficients`,
`splines.evaluate`). What is left per vertex-frame, ``S + N / |D|``, is a few
elementwise passes over the block while it is in cache, the last of which
writes into the output, by slices where the free vertices run consecutively.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccm_cli import posespace, splines, tol, transforms
from ccm_cli.errors import InputError
from ccm_cli.geometry import mean_value_coordinates
from ccm_cli.layout import CLUSTER, FREE, RIGID
from ccm_cli.methods import Chunk, Method, register
from ccm_cli.methods.lbs import Skinning

#: A block of free vertices costs this much beyond its products, in (free
#: vertex x basis column) units: ~15 numpy calls (~25 us) against the 8F
#: multiply-adds of S, D and N per unit (~13 ns at 32 frames).
SPLINE_BLOCK_COST = 2000
#: Most free vertices in one block (its temporaries, F x rows each, stay in L2).
SPLINE_BLOCK_ROWS = 512
#: Most segments in one block.
SPLINE_BLOCK_SEGMENTS = 16
#: Free vertices are written by slices where their runs of consecutive
#: indices are at least this long on average, else by one index array.
RUN_LENGTH = 16


@dataclass
class _Block:
    """A run of free vertices (rows r0:r1, in `_Spline` order) whose segments
    are columns c0:c1 of the segment ends (4 per segment), with the dense
    right factors of its products at the bind fractions (see the module):
    ``points``, ``derivative`` (c1 - c0, rows) and ``normal``
    (2 (c1 - c0), 2 rows), ``[[o0 D, o1 D], [-o1 D, o0 D]]`` for the
    derivative basis D, which gives ``[N_x | N_y]``. Its results go straight
    into the output: by slices along ``runs``, else by index (``flat``).
    """

    r0: int
    r1: int
    c0: int
    c1: int
    points: np.ndarray | None = None
    derivative: np.ndarray | None = None
    normal: np.ndarray | None = None
    #: its free vertices' flat indices, and their runs (`_runs`)
    flat: np.ndarray | None = None
    runs: list | None = None


@dataclass
class _Outline:
    """Where one part's free vertices sit on its spline (local outline indices).

    Attributes
    ----------
    fixed : (m,) int, fixed vertices in outline order
    free : (r,) int, free vertices, in outline order counted from fixed[0]
    pos, pos_a, pos_b : (r,) int, positions along the outline counted from
        fixed[0]: of the free vertex and of its segment's ends (pos_b may be n_out)
    segment : (r,) int, the segment (fixed[s] -> fixed[s+1 mod m]) of each free vertex
    rows : slice, its free vertices in `_Spline` order
    columns : slice, its segments with free vertices in `_Spline` order
    near : (S, 4) int, fixed-vertex numbers a-1, a, a+1, a+2 (mod m) of those segments
    """

    fixed: np.ndarray
    free: np.ndarray
    pos: np.ndarray
    pos_a: np.ndarray
    pos_b: np.ndarray
    segment: np.ndarray
    rows: slice
    columns: slice
    near: np.ndarray


@dataclass
class _Spline:
    """The free vertices of every outline, evaluated together (few numpy
    calls per chunk whatever the number of parts).

    Attributes
    ----------
    outlines : list of (part, `_Outline`), the parts whose free vertices are on splines
    controls : (C,) int, flat indices of the fixed vertices the segments need
    near : (S, 4) int, per segment with free vertices, its P[a-1], P[a],
        P[a+1], P[a+2] as indices into ``controls``
    which : (r,) int, each free vertex's segment (non-decreasing)
    flat : (r,) int, the free vertices' flat indices
    blocks : list of `_Block`
    u_bind : (r,) float, bind arc-length fraction
    offset : (2, r) float, bind offset from the bind spline in its (T_B, N_B) frame
    tangent_bind : (2, r) float, T_B
    tension : float, or (S, 2) float: q at each segment's P_a and P_b (where a
        cluster sets its own)
    """

    outlines: list
    controls: np.ndarray
    near: np.ndarray
    which: np.ndarray
    flat: np.ndarray
    tension: float | np.ndarray = 0.0
    blocks: list | None = None
    u_bind: np.ndarray | None = None
    offset: np.ndarray | None = None
    tangent_bind: np.ndarray | None = None


@register
class CCM(Method):
    name = "ccm"
    settings_keys = (
        "tension",
        "parameterization",
        "free_parameter",
        "pose_space",
        "interpolation",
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
        for part, members in zip(rig.parts, rig.clusters, strict=True):
            if not len(members) and np.any(rig.kinds[part.outline] == FREE):
                self.warnings.append(
                    f"part {part.name!r} has free outline vertices but no control cluster: "
                    "CCM puts them on a spline through its rigid vertices alone, which can "
                    "lose much of the area at a joint; `ccm suggest` proposes clusters and "
                    "samples for it"
                )
        outlines = [self._build_outline(part) for part in rig.parts]
        self.spline = self._build_spline(rig.parts, outlines)
        # LBS where the result needs it: not at free vertices that the spline
        # places, unless their part has interior vertices (whose corrections
        # are CCM - LBS) or u follows the LBS outline.
        wanted = np.ones(rig.n, dtype=bool)
        for part, outline in zip(rig.parts, outlines, strict=True):
            if outline is not None and not self.lbs_parameter and not part.n_interior:
                wanted[part.start + outline.free] = False
        self.skinning = Skinning(rig.weights, rig.rest, wanted=wanted)
        self.interiors = [
            self._build_interior(p, o) for p, o in zip(rig.parts, outlines, strict=True)
        ]

    # -- control clusters -------------------------------------------------

    def _build_clusters(self) -> None:
        rig = self.rig
        samples = rig.cluster_samples
        groups = _cluster_groups(rig)
        self.pose_weights = posespace.interpolations(rig, samples, groups, self.settings)
        names = self.pose_weights.names
        self.vertices = np.unique(samples.vertex)
        if not names:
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
        # Per scope of the interpolation, its sampled vertices (rows of
        # self.vertices) and their deltas at its poses. Every sampled vertex
        # is in a cluster, so in a group with samples.
        group_of = np.full(rig.n, -1)
        for g, group in enumerate(groups):
            group_of[group.vertices] = g
        scope_of = self.pose_weights.group_scope[group_of[self.vertices]]
        self.scope_rows = []
        for k, scope in enumerate(self.pose_weights.scopes):
            rows = np.nonzero(scope_of == k)[0]
            self.scope_rows.append((rows, self.delta_own[scope.poses][:, rows]))
        # One scope over every vertex and pose (pose_space=global, or one
        # joint): the corrections are one product, as global ones are.
        self.one_scope = len(self.scope_rows) == 1 and len(self.scope_rows[0][0]) == len(
            self.vertices
        )

    def check(self, chunk: Chunk) -> None:
        self.pose_weights.check_scales(chunk.poses, lambda i: f"frame {chunk.frames[i]}")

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
        # Free vertices in outline order from fixed[0], so each segment's run
        # is consecutive (the blocks rely on it).
        order = np.argsort(pos, kind="stable")
        free, pos, segment = free[order], pos[order], segment[order]
        segments = np.unique(segment)
        return _Outline(
            fixed=fixed,
            free=free,
            pos=pos,
            pos_a=pos_fixed[segment],
            pos_b=np.append(pos_fixed, n_out)[segment + 1],
            segment=segment,
            rows=slice(0, 0),
            columns=slice(0, 0),
            near=splines.window_indices(segments, len(fixed)),
        )

    def _build_spline(self, parts, outlines) -> _Spline | None:
        rig = self.rig
        splined = [(p, o) for p, o in zip(parts, outlines, strict=True) if o is not None]
        if not splined:
            return None
        near, which, flat = [], [], []
        rows = columns = 0
        for part, outline in splined:
            segments, local = np.unique(outline.segment, return_inverse=True)
            near.append(part.start + outline.fixed[outline.near])
            which.append(columns + local)
            flat.append(part.start + outline.free)
            outline.rows = slice(rows, rows + len(outline.free))
            outline.columns = slice(columns, columns + len(segments))
            rows, columns = outline.rows.stop, outline.columns.stop
        controls, near = np.unique(np.concatenate(near), return_inverse=True)
        flat = np.concatenate(flat)
        near = near.reshape(-1, 4)
        tension = self.tension
        if any(cluster.tension is not None for cluster in rig.cluster_list):
            # q of each fixed vertex: its cluster's, else the method's.
            q = np.where(np.isnan(rig.tension), self.tension, rig.tension)
            tension = q[controls[near[:, 1:3]]]  # (S, 2): at P_a and P_b
        spline = _Spline(
            outlines=splined,
            controls=controls,
            near=near,
            which=np.concatenate(which),
            flat=flat,
            tension=tension,
        )
        bind = rig.rest[None]  # (1, n, 2)
        pairs = bind.view(np.complex128)[..., 0]
        spline.u_bind = np.concatenate(
            [self._fractions(o, pairs[:, p.outline])[0] for p, o in splined]
        )
        spline.blocks = _spline_blocks(spline.which, spline.u_bind)
        for block in spline.blocks:
            block.flat = flat[block.r0 : block.r1]
            block.runs = _runs(block.flat)
        # The bind spline and its frame, with the x axis where nothing gives a direction.
        ends = self._segment_ends(spline, bind)
        s_bind, tangent = np.empty((2, rows)), np.empty((2, rows))
        for block in spline.blocks:
            points, derivative = self._block_spline(spline, block, ends, None)
            fallback = np.array([[[1.0]], [[0.0]]])
            (x, y), length, _ = self._directions(spline, block, ends, derivative, None, fallback)
            r = slice(block.r0, block.r1)
            s_bind[:, r] = points[:, 0]
            tangent[0, r], tangent[1, r] = (x / length)[0], (y / length)[0]
        off = rig.rest[flat].T - s_bind
        normal = np.stack([-tangent[1], tangent[0]])
        spline.offset = np.stack([(off * tangent).sum(0), (off * normal).sum(0)])
        spline.tangent_bind = tangent
        for block in spline.blocks:
            if not self.detail:
                block.derivative = None  # S alone
                continue
            o0, o1 = spline.offset[:, None, block.r0 : block.r1]
            d = block.derivative
            block.normal = np.block([[o0 * d, o1 * d], [-o1 * d, o0 * d]])
        return spline

    def _build_interior(self, part, outline):
        """For a part with interior vertices: the rows of its mean value
        coordinates that can be non-zero (its free vertices, in `_Spline`
        order, then its sampled cluster vertices) as a (m, n_int) matrix; its
        free vertices' rows in `_Spline` order (or None); its sampled cluster
        vertices' rows in ``self.vertices``."""
        if not part.n_interior:
            return None
        rig = self.rig
        mvc = mean_value_coordinates(rig.rest[part.outline], rig.rest[part.interior])
        free = outline.free if outline is not None else np.zeros(0, dtype=np.int64)
        inside = (self.vertices >= part.start) & (self.vertices < part.start + part.n_outline)
        if not self.pose_weights.names:
            inside[:] = False
        clusters = np.nonzero(inside)[0]
        columns = np.concatenate([free, self.vertices[clusters] - part.start])
        rows = outline.rows if outline is not None else None
        return np.ascontiguousarray(mvc[:, columns].T), rows, clusters

    def _fractions(self, outline: _Outline, points: np.ndarray) -> np.ndarray:
        """Arc-length fraction of each free vertex along its run, (F, r), for
        the outline's points (F, n_out) as complex x + iy."""
        n_out = points.shape[1]
        ring = points[:, (np.arange(n_out) + outline.fixed[0]) % n_out]  # from fixed[0]
        step = np.empty_like(ring)
        np.subtract(ring[:, 1:], ring[:, :-1], out=step[:, :-1])
        np.subtract(ring[:, :1], ring[:, -1:], out=step[:, -1:])
        cum = np.zeros((len(ring), n_out + 1))
        np.cumsum(np.abs(step), axis=1, out=cum[:, 1:])
        start = cum[:, outline.pos_a]
        along = cum[:, outline.pos] - start
        total = cum[:, outline.pos_b] - start
        even = (outline.pos - outline.pos_a) / (outline.pos_b - outline.pos_a)
        ok = total > self.eps
        return np.where(ok, along / np.where(ok, total, 1.0), even)

    def _segment_ends(self, spline: _Spline, points: np.ndarray) -> np.ndarray:
        """Per segment with free vertices, its Hermite ends
        (`splines.hermite_ends`), planes (2, F, S, 4), from the current
        positions ``points`` (F, n, 2).

        Only the fixed points around those segments enter: a segment a -> b =
        a+1 needs its window P[a-1..a+2]; all of an outline's fixed points
        only where one of its knot spacings is zero (`splines.knot_spacings`
        replaces it by the mean of that outline's others, in that frame).
        """
        controls = np.ascontiguousarray(points[:, spline.controls].transpose(2, 0, 1))
        windows = controls[:, :, spline.near]  # (2, F, S, 4)
        spacing = splines.window_spacings(windows, alpha=self.alpha)
        if not np.all(spacing > 0):
            for part, outline in spline.outlines:
                if np.all(spacing[:, outline.columns] > 0):
                    continue
                every = splines.knot_spacings(
                    points[:, part.start + outline.fixed], alpha=self.alpha
                )
                spacing[:, outline.columns] = every[:, outline.near[:, :3]]
        return splines.hermite_ends(windows, spacing, tension=spline.tension)

    def _block_spline(self, spline, block, ends, u):
        """Points and (with ``detail``) u-derivatives of the spline at a
        block's free vertices, planes (2, F, rows) each.

        ``u`` (F, r) are the fractions under ``free_parameter=lbs``, with
        ``ends`` the segments' cubics (`splines.power_coefficients`); None for
        the bind fractions, whose basis matrices the block holds, with
        ``ends`` the segment ends (2, F, S, 4).
        """
        _, f, n_seg, _ = ends.shape
        rows = block.r1 - block.r0
        if u is None:
            flat = ends.reshape(2 * f, 4 * n_seg)[:, block.c0 : block.c1]  # a view
            points = (flat @ block.points).reshape(2, f, rows)
            if block.derivative is None:
                return points, None
            return points, (flat @ block.derivative).reshape(2, f, rows)
        which = spline.which[block.r0 : block.r1]
        return splines.evaluate(ends, which, u[:, block.r0 : block.r1], derivative=self.detail)

    def _directions(self, spline, block, ends, derivative, normal, fallback):
        """``(x, y), length, normal`` whose ``(x, y) / length`` is the unit
        tangent of each free vertex of a block, (F, rows) each: the spline
        derivative; where that is too short, the chord of its segment; where
        that vanishes, ``fallback`` (2, 1, rows or 1). ``normal`` (2, F, rows),
        the offsets turned by ``(x, y)``, is replaced there too (if given).

        Where the derivative serves, the results are its components, its
        length and ``normal`` as given, whatever the other vertices and frames
        of the chunk need, so a frame's bits do not depend on them.
        """
        x, y = derivative
        length = np.multiply(x, x)
        length += y * y
        np.sqrt(length, out=length)
        ok = length > self.eps
        if np.all(ok):
            return (x, y), length, normal
        which = spline.which[block.r0 : block.r1]
        chord = ends[:, :, which, 1] - ends[:, :, which, 0]  # P_b - P_a, (2, F, rows)
        chord_length = np.sqrt(chord[0] * chord[0] + chord[1] * chord[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            unit = np.where(chord_length > self.eps, chord / chord_length, fallback)
        if normal is not None:
            o0, o1 = spline.offset[:, block.r0 : block.r1]
            turned = np.stack([o0 * unit[0] - o1 * unit[1], o0 * unit[1] + o1 * unit[0]])
            normal = np.where(ok, normal, turned)
        direction = (np.where(ok, x, unit[0]), np.where(ok, y, unit[1]))
        return direction, np.where(ok, length, 1.0), normal

    def _free_positions(self, spline: _Spline, out: np.ndarray, u) -> None:
        """Write the free vertices' positions into ``out`` (F, n, 2), which
        holds the current positions of the fixed ones; ``u`` (F, r) the
        fractions under ``free_parameter=lbs``, else None."""
        f = out.shape[0]
        ends = self._segment_ends(spline, out)
        if u is None:
            # The ends as (frame, (x/y, column)), the left factor of N.
            by_frame = np.ascontiguousarray(ends.transpose(1, 0, 2, 3)).reshape(f, 2, -1)
            coefficients = ends
        else:
            coefficients = splines.power_coefficients(ends)
        for block in spline.blocks:
            rows = slice(block.r0, block.r1)
            points, derivative = self._block_spline(spline, block, coefficients, u)
            if self.detail:
                if u is None:
                    left = by_frame[:, :, block.c0 : block.c1].reshape(f, -1)
                    normal = (left @ block.normal).reshape(f, 2, -1).transpose(1, 0, 2)
                else:
                    o0, o1 = spline.offset[:, rows]
                    dx, dy = derivative
                    normal = np.stack([o0 * dx - o1 * dy, o0 * dy + o1 * dx])
                fallback = spline.tangent_bind[:, None, rows]
                _, length, normal = self._directions(
                    spline, block, ends, derivative, normal, fallback
                )
                # S(u) + [T N] offset with T = D / |D|, N = T turned +90 degrees.
                moved = normal / length
            _write(out, block, points, moved if self.detail else None)

    # -- evaluation -------------------------------------------------------

    def evaluate(self, chunk: Chunk) -> np.ndarray:
        rig, spline = self.rig, self.spline
        f = len(chunk)
        out = self.skinning(chunk.skin)
        pairs = out.view(np.complex128)[..., 0]  # (F, n): (x, y) as x + iy
        u = None
        # The LBS positions of the free vertices of parts with interior vertices.
        lbs_free = [
            None if interior is None or interior[1] is None else out[:, spline.flat[interior[1]]]
            for interior in self.interiors
        ]
        if spline is not None and self.lbs_parameter:
            # Before the cluster corrections: u follows the LBS outline.
            u = np.concatenate(
                [self._fractions(o, pairs[:, p.outline]) for p, o in spline.outlines], axis=1
            )
        correction = None
        if self.pose_weights.names and len(self.vertices):
            correction = self._cluster_corrections(chunk)
            out[:, self.vertices] += correction
        if spline is not None:
            self._free_positions(spline, out, u)
            for k, interior in enumerate(self.interiors):
                if lbs_free[k] is not None:
                    # The free vertices' corrections CCM - LBS, (F, r_part, 2).
                    lbs_free[k] = out[:, spline.flat[interior[1]]] - lbs_free[k]
        for k, (part, interior) in enumerate(zip(rig.parts, self.interiors, strict=True)):
            if interior is None:
                continue
            mvc, _, clusters = interior
            # LBS + the blend of the outline's corrections (CCM - LBS): one GEMM
            # (2F, m) @ (m, interior) over the outline vertices that have any.
            corrections = [] if lbs_free[k] is None else [lbs_free[k]]
            if len(clusters):
                corrections.append(correction[:, clusters])
            if not corrections:
                continue
            flat = np.concatenate(corrections, axis=1).transpose(0, 2, 1).reshape(2 * f, -1)
            moved = (flat @ mvc).reshape(f, 2, -1)
            out[:, part.interior, 0] += moved[:, 0]
            out[:, part.interior, 1] += moved[:, 1]
        return out

    def _cluster_corrections(self, chunk: Chunk) -> np.ndarray:
        """``sum_j w_j W_j sum_k c_k d_kj`` per cluster vertex, (F, v, 2), over
        each vertex's own influences only."""
        weights = self.pose_weights.weights(chunk.poses)  # per scope, (F, K_s)
        if self.one_scope:
            local = np.einsum("fk,kvid->fvid", weights[0], self.delta_own)  # (F, v, I, 2)
        else:
            local = np.zeros((len(chunk),) + self.delta_own.shape[1:])
            for (rows, delta), c in zip(self.scope_rows, weights, strict=True):
                local[:, rows] = np.einsum("fk,kvid->fvid", c, delta)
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


def _cluster_groups(rig) -> list:
    """The `posespace.Group` of each control cluster; clusters of a part
    that share a vertex form one group (a vertex has one correction)."""
    by_part = {}
    for cluster in rig.cluster_list:
        by_part.setdefault(cluster.part, []).append(cluster)
    groups = []
    for p, clusters in sorted(by_part.items()):
        # Union-find over the part's clusters, joined through shared vertices.
        root = list(range(len(clusters)))

        def find(i, root=root):
            while root[i] != i:
                root[i] = root[root[i]]
                i = root[i]
            return i

        owner = {}
        for i, cluster in enumerate(clusters):
            for v in cluster.vertices.tolist():
                a, b = find(owner.setdefault(v, i)), find(i)
                root[max(a, b)] = min(a, b)
        members = {}
        for i in range(len(clusters)):
            members.setdefault(find(i), []).append(clusters[i])
        name = rig.parts[p].name
        for joined in members.values():  # in order of their first cluster
            names = " and ".join(repr(c.name) for c in joined)
            label = f"cluster {names} of part {name!r}"
            if len(joined) > 1:
                label = f"clusters {names} of part {name!r} (they share vertices)"
            vertices = np.unique(np.concatenate([c.vertices for c in joined]))
            groups.append(posespace.Group(label, joined[0].path, vertices))
    return groups


def _write(out, block: _Block, points, moved) -> None:
    """``points + moved`` (2, F, rows) each (``moved`` None: ``points``) into
    the block's free vertices of ``out`` (F, n, 2)."""
    if block.runs is not None:
        for lo, hi, r0, r1 in block.runs:
            for c in (0, 1):
                if moved is None:
                    out[:, lo:hi, c] = points[c, :, r0:r1]
                else:
                    np.add(points[c, :, r0:r1], moved[c, :, r0:r1], out=out[:, lo:hi, c])
        return
    # Scattered: one indexed write of (x, y) pairs.
    pairs = np.empty(points.shape[1:], dtype=np.complex128)
    for c, dest in ((0, pairs.real), (1, pairs.imag)):
        if moved is None:
            dest[...] = points[c]
        else:
            np.add(points[c], moved[c], out=dest)
    out.view(np.complex128)[:, block.flat, 0] = pairs


def _runs(flat: np.ndarray) -> list | None:
    """Runs of consecutive indices in ``flat``, ``(lo, hi, r0, r1)`` with
    ``flat[r0:r1] == lo..hi-1``; None where they are too short on average
    (`RUN_LENGTH`) to pay for a few numpy calls each."""
    cuts = np.nonzero(np.diff(flat) != 1)[0] + 1
    bounds = np.concatenate([[0], cuts, [len(flat)]])
    if len(flat) < RUN_LENGTH * (len(bounds) - 1):
        return None
    return [
        (int(flat[a]), int(flat[b - 1]) + 1, int(a), int(b))
        for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True)
    ]


def _spline_blocks(which: np.ndarray, u: np.ndarray) -> list:
    """Free vertices (ordered by segment) cut into `_Block` s of consecutive
    segments: a block of s segments and rows vertices costs
    ``SPLINE_BLOCK_COST + rows * 4 s`` (its dense bases have 4 s columns, of
    which each row uses 4), minimized by dynamic programming; a segment with
    more than `SPLINE_BLOCK_ROWS` vertices is split.

    Parameters
    ----------
    which : (r,) int, each free vertex's segment (0..S-1, non-decreasing)
    u : (r,) float, each free vertex's bind fraction
    """
    n_seg = int(which[-1]) + 1
    start = np.searchsorted(which, np.arange(n_seg + 1))  # rows of each segment
    best = [0.0] + [np.inf] * n_seg
    back = [0] * (n_seg + 1)
    for j in range(1, n_seg + 1):
        for i in range(j - 1, max(-1, j - 1 - SPLINE_BLOCK_SEGMENTS), -1):
            rows = start[j] - start[i]
            if rows > SPLINE_BLOCK_ROWS and j - i > 1:
                break
            cost = best[i] + SPLINE_BLOCK_COST + rows * 4 * (j - i)
            if cost < best[j]:
                best[j], back[j] = cost, i
    spans = []
    j = n_seg
    while j > 0:
        spans.append((back[j], j))
        j = back[j]
    blocks = []
    for s0, s1 in spans[::-1]:
        lo, hi = int(start[s0]), int(start[s1])
        for r0 in range(lo, hi, SPLINE_BLOCK_ROWS):
            r1 = min(r0 + SPLINE_BLOCK_ROWS, hi)
            segment, fraction = which[r0:r1] - s0, u[r0:r1]
            points = splines.basis_matrix(segment, fraction, s1 - s0)
            derivative = splines.basis_matrix(segment, fraction, s1 - s0, derivative=True)
            blocks.append(_Block(r0, r1, 4 * s0, 4 * s1, points, derivative))
    return blocks
