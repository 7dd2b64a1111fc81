"""Quality metrics of deformed frames (docs/method.md §10), for `ccm compare`.

Per frame, for the positions one method gives: the summed unsigned outline
area and perimeter of the parts relative to the bind pose, whether every part's
outline is still a simple ring (shapely; parts may overlap one another), the
largest relative change of an outline edge's length, and, at frames whose pose
is one of the rig's named poses, the largest distance from a vertex the artist
placed for that pose (in ``cluster_samples`` or ``psd_shapes``) to where the
method put it. Every method is measured against the same targets, so LBS and
DQS are held to the artist's intent too. The run's summary is fairer than
that column: it charges each method only for the samples it is given (CCM its
cluster samples, PSD its shapes; LBS and DQS, given none, all of them), so CCM
is not blamed for missing PSD's extra sculpted vertices (`own_targets`).
Areas, perimeters and edge lengths are computed for all frames of a chunk at
once (the shoelace formula); simplicity by shapely's vectorized ``linearrings`` and ``is_simple``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ccm_cli import tol
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

#: The metrics, in the column order of ``metrics.csv``.
NAMES = ("area_ratio", "perimeter_ratio", "simple", "edge_distortion", "sample_error")


@dataclass
class FrameMetrics:
    """Metrics of F frames of one method; NaN where a value is undefined.

    Attributes
    ----------
    area_ratio, perimeter_ratio, edge_distortion, sample_error : (F,) float
    simple : (F,) bool
    """

    area_ratio: np.ndarray
    perimeter_ratio: np.ndarray
    simple: np.ndarray
    edge_distortion: np.ndarray
    sample_error: np.ndarray
    #: the sample error against the method's own samples (`own_targets`), for
    #: the summary; not a column of metrics.csv
    own_sample_error: np.ndarray | None = None

    def __getitem__(self, index) -> FrameMetrics:
        own = None if self.own_sample_error is None else self.own_sample_error[index]
        return FrameMetrics(*(getattr(self, name)[index] for name in NAMES), own)


#: Which samples a method is given, by method name (`Metrics.own_targets`).
OWN_SAMPLES = {"ccm": ("cluster",), "psd": ("psd",)}


def input_positions(rig: RigData, method: str) -> int:
    """How many artist-sampled vertex positions a method uses (the paper's
    "input data" comparison): PSD its shapes' positions, CCM its cluster
    samples', LBS and DQS none."""
    if method == "psd":
        return len(rig.psd_shapes.vertex)
    if method == "ccm":
        return len(rig.cluster_samples.vertex)
    return 0


def _row_sums(a: np.ndarray) -> np.ndarray:
    """Sums along the last axis, added strictly in order: unlike ``sum``,
    whose order may depend on the array's shape, each row gets the same bits
    in whatever chunk of frames it sits (as `transforms.matmul`)."""
    if a.shape[-1] == 0:
        return np.zeros(a.shape[:-1])
    return np.cumsum(a, axis=-1)[..., -1]


class Metrics:
    """The metrics of one rig, measured frame by frame.

    Parameters
    ----------
    rig : RigData
    """

    def __init__(self, rig: RigData):
        self.rig = rig
        # Outline edges i -> i+1 of every part, flat and contiguous per part.
        first, edge_a, edge_b = [], [], []
        for part in rig.parts:
            ring = np.arange(part.outline.start, part.outline.stop)
            edge_a.append(ring)
            edge_b.append(np.roll(ring, -1))
            first.append(np.full(len(ring), part.start))
        ends = np.cumsum([p.n_outline for p in rig.parts]).tolist()
        self.part_bounds = list(zip([0, *ends[:-1]], ends, strict=True))
        self.first = np.concatenate(first)
        self.edge_a = np.concatenate(edge_a)
        self.edge_b = np.concatenate(edge_b)
        self.rings = [np.arange(p.outline.start, p.outline.stop) for p in rig.parts]

        bind = rig.rest[None]
        self.bind_area = float(self._areas(bind)[0])
        bind_lengths = self._lengths(bind)[0]
        self.bind_perimeter = float(_row_sums(bind_lengths[None])[0])
        # A zero-length bind edge has no relative change; it is left out.
        self.edge_ok = bind_lengths > 0
        self.bind_lengths = np.where(self.edge_ok, bind_lengths, 1.0)

        # Sample targets of both kinds, grouped by pose (first use order).
        poses, vertex, position, kind = [], [], [], []
        for name, samples in (("cluster", rig.cluster_samples), ("psd", rig.psd_shapes)):
            poses += samples.pose
            vertex.append(samples.vertex)
            position.append(samples.position)
            kind += [name] * len(samples.vertex)
        self.target_kind = np.array(kind, dtype=object)
        self.pose_names = list(dict.fromkeys(poses))
        self.target_pose = np.array([self.pose_names.index(p) for p in poses], dtype=np.int64)
        self.target_vertex = np.concatenate(vertex)
        self.target_position = np.concatenate(position).reshape(-1, 2)

    # -- pieces

    def _areas(self, points: np.ndarray) -> np.ndarray:
        """Summed unsigned outline area of the parts, (F,), for points (F, n, 2)."""
        # Relative to each part's first vertex: the shoelace loses nothing to
        # a rig drawn far from the origin.
        rel_a = points[:, self.edge_a] - points[:, self.first]
        rel_b = points[:, self.edge_b] - points[:, self.first]
        cross = rel_a[..., 0] * rel_b[..., 1] - rel_b[..., 0] * rel_a[..., 1]  # (F, E)
        per_part = np.stack(
            [0.5 * np.abs(_row_sums(cross[:, a:b])) for a, b in self.part_bounds], axis=1
        )
        return _row_sums(per_part)

    def _lengths(self, points: np.ndarray) -> np.ndarray:
        """Outline edge lengths, (F, E)."""
        d = points[:, self.edge_b] - points[:, self.edge_a]
        return np.hypot(d[..., 0], d[..., 1])

    def _simple(self, points: np.ndarray) -> np.ndarray:
        """Whether every part's outline is a simple ring, (F,) bool."""
        out = np.ones(len(points), dtype=bool)
        for ring in self.rings:
            out &= shapely.is_simple(shapely.linearrings(points[:, ring]))
        return out

    def matches(self, poses: Poses) -> np.ndarray:
        """Which named poses (with sample targets) each frame is at, (F, P) bool.

        Every bone channel within `tol.POSE_MATCH` of the pose's offsets, the
        channels a pose does not name at their defaults (docs/method.md §10, literally:
        a rotation 360° away is another pose of the animation, not this one).
        """
        out = np.zeros((len(poses), len(self.pose_names)), dtype=bool)
        for k, name in enumerate(self.pose_names):
            pose = self.rig.poses[name]
            rot = np.abs(poses.rotation - pose.rotation) <= tol.POSE_MATCH
            trans = np.abs(poses.translation - pose.translation) <= tol.POSE_MATCH
            scale = np.abs(poses.scale - pose.scale) <= tol.POSE_MATCH
            out[:, k] = rot.all(axis=1) & trans.all(axis=(1, 2)) & scale.all(axis=(1, 2))
        return out

    def own_targets(self, method: str | None) -> np.ndarray:
        """Which sample targets, (T,) bool, method ``method`` is measured
        against in the summary: its own samples (`OWN_SAMPLES`); every target
        for a method given none (LBS, DQS) or for None."""
        kinds = OWN_SAMPLES.get(method)
        if kinds is None:
            return np.ones(len(self.target_vertex), dtype=bool)
        return np.isin(self.target_kind, kinds) if len(self.target_kind) else np.zeros(0, bool)

    def _sample_error(self, points, matches, targets) -> np.ndarray:
        if not targets.any():
            return np.full(len(points), np.nan)
        active = matches[:, self.target_pose] & targets  # (F, T)
        d = points[:, self.target_vertex] - self.target_position
        dist = np.hypot(d[..., 0], d[..., 1])
        error = np.max(np.where(active, dist, -np.inf), axis=1)
        return np.where(active.any(axis=1), error, np.nan)

    # -- the metrics

    def measure(
        self, points: np.ndarray, matches: np.ndarray, method: str | None = None
    ) -> FrameMetrics:
        """Metrics of F frames.

        Parameters
        ----------
        points : (F, n, 2) float, one method's positions
        matches : (F, P) bool, from `matches` for the same frames
        method : the method's name, for ``own_sample_error`` (`own_targets`)

        Returns
        -------
        FrameMetrics
        """
        lengths = self._lengths(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            area = self._areas(points) / self.bind_area
            perimeter = _row_sums(lengths) / self.bind_perimeter
        if self.edge_ok.any():
            change = np.abs(lengths / self.bind_lengths - 1.0)
            distortion = np.max(np.where(self.edge_ok, change, 0.0), axis=1)
        else:
            distortion = np.full(len(points), np.nan)
        every = np.ones(len(self.target_vertex), dtype=bool)
        return FrameMetrics(
            area_ratio=np.where(np.isfinite(area), area, np.nan),
            perimeter_ratio=np.where(np.isfinite(perimeter), perimeter, np.nan),
            simple=self._simple(points),
            edge_distortion=distortion,
            sample_error=self._sample_error(points, matches, every),
            own_sample_error=self._sample_error(points, matches, self.own_targets(method)),
        )


@dataclass
class Summary:
    """One method's metrics over a run: the area ratio farthest from 1 (a
    loss or a gain, whichever is larger) and the mean area ratio, frames whose
    outline is not simple, the worst error against the method's own samples
    (`Metrics.own_targets`; NaN if no frame was at a sampled pose), in rig
    units, and the sampled positions the method used."""

    spec: str
    worst_area: float
    mean_area: float
    not_simple: int
    frames: int
    worst_sample_error: float
    input_positions: int


def summarize(spec: str, method: str, rig: RigData, metrics: list[FrameMetrics]) -> Summary:
    """Summary of one method over the chunks' metrics."""
    area = np.concatenate([m.area_ratio for m in metrics]) if metrics else np.zeros(0)
    simple = np.concatenate([m.simple for m in metrics]) if metrics else np.zeros(0, bool)
    error = (
        np.concatenate(
            [m.sample_error if m.own_sample_error is None else m.own_sample_error for m in metrics]
        )
        if metrics
        else np.zeros(0)
    )
    finite = area[np.isfinite(area)]
    if len(finite):
        worst = float(finite[np.argmax(np.abs(finite - 1.0))])
        mean = float(finite.mean())
    else:
        worst = mean = float("nan")
    errors = error[np.isfinite(error)]
    return Summary(
        spec=spec,
        worst_area=worst,
        mean_area=mean,
        not_simple=int(np.count_nonzero(~simple)),
        frames=len(simple),
        worst_sample_error=float(errors.max()) if len(errors) else float("nan"),
        input_positions=input_positions(rig, method),
    )
