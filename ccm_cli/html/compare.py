"""``OUT/index.html``: the methods of a run side by side or overlaid, frame by
frame, in a browser (`page_bytes`); positions gathered while the run writes
(`Collector`), a bounded number of frames (`ccm_cli.html.stride`)."""

from __future__ import annotations

import numpy as np

from ccm_cli import html
from ccm_cli.layout import CLUSTER, FREE, INTERIOR, RIGID

#: The page's name in OUT; a ``--frames`` shard of ``deform`` writes
#: ``index_AAAAA-BBBBB.html``.
PAGE = "index.html"
_KIND_NAMES = {RIGID: "rigid", FREE: "free", CLUSTER: "cluster", INTERIOR: "interior"}


def page_name(frames: tuple[int, int], count: int, width: int) -> str:
    start, stop = frames
    if (start, stop) == (0, count):
        return PAGE
    return f"index_{start:0{width}d}-{stop:0{width}d}.html"


class Collector:
    """The positions a page shows: every `stride`-th frame of ``frames``
    (A <= n < B) of every method, fed chunk by chunk as the run evaluates them.

    Parameters
    ----------
    job : run.Job
    frames : (A, B)
    budget : vertex-frames the page may hold (`html.PAGE_VERTEX_FRAMES`)
    """

    def __init__(self, job, frames, *, budget: int | None = None):
        self.job = job
        self.start, self.stop = frames
        m, n = len(job.specs), job.rig.n
        self.stride = html.stride(self.stop - self.start, m, n, budget=budget)
        self.frames: list[np.ndarray] = []
        self.positions: list[list[np.ndarray]] = [[] for _ in job.specs]
        self.bones: list[np.ndarray] = []

    def feed(self, chunk, keep, positions) -> None:
        """One evaluated chunk: ``keep`` (F,) bool, ``positions`` (F, n, 2) per method."""
        frames = chunk.frames
        wanted = keep & ((frames - self.start) % self.stride == 0)
        idx = np.nonzero(wanted)[0]
        if not len(idx):
            return
        self.frames.append(frames[idx])
        for mine, pos in zip(self.positions, positions, strict=True):
            mine.append(np.array(pos[idx]))
        self.bones.append(self.job.rig.skeleton.segments(chunk.world[idx]))

    def data(self, view, metric_frames, joined, summaries, *, title: str, command: str) -> dict:
        """The page's JSON: rig layout, methods, kept frames' positions and
        bones (16-bit, `html.quantize`), metrics per frame and the summary."""
        from ccm_cli.render import method_styles

        job, rig = self.job, self.job.rig
        frames = np.concatenate(self.frames) if self.frames else np.zeros(0, np.int64)
        m, n = len(job.specs), rig.n
        pos = (
            np.stack([np.concatenate(p) for p in self.positions])
            if self.frames
            else np.zeros((m, 0, n, 2))
        )
        bones = np.concatenate(self.bones) if self.bones else np.zeros((0, rig.skeleton.n, 2, 2))
        pts = [p.reshape(-1, 2) for p in (pos, bones) if p.size]
        if pts:
            every = np.concatenate(pts)
            lo, hi = every.min(axis=0), every.max(axis=0)
        else:
            lo, hi = np.zeros(2), np.ones(2)
        pad = 0.01 * max(float((hi - lo).max()), 1e-9)
        grid = (lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
        positions, origin, step = html.quantize(pos, grid)
        bone_data, _, _ = html.quantize(bones, grid)
        names = [spec.name for spec in job.specs]
        reference = names.index("lbs") if "lbs" in names else 0
        count = self.stop - self.start
        note = ""
        if self.stride > 1:
            note = (
                f"every {html.ordinal(self.stride)} frame of {count} is shown, to keep this "
                f"page under {html.PAGE_VERTEX_FRAMES:,} vertex-frames ({m} methods x {n} "
                "vertices); the PNG frames and metrics.csv hold every frame"
            )
        parts = [
            {
                "name": part.name,
                "start": part.start,
                "outline": part.n_outline,
                "n": part.n,
                "triangles": (np.asarray(part.triangles, dtype=np.int64) + part.start)
                .ravel()
                .tolist(),
            }
            for part in rig.parts
        ]
        series = []
        for values in joined:
            series.append(
                {
                    name: (
                        [bool(v) for v in values[name]]
                        if name == "simple"
                        else html.finite_or_none(values[name])
                    )
                    for name in values
                }
            )
        return {
            "format": "ccm-page",
            "version": 1,
            "title": title,
            "command": command,
            "rig": {
                "name": rig.name,
                "n": n,
                "parts": parts,
                "kinds": [_KIND_NAMES[int(k)] for k in rig.kinds],
                "bones": rig.skeleton.names,
                "size": float(rig.size),
            },
            "methods": [
                {"label": spec.text, "name": spec.name, "colour": colour, "dash": dash}
                for spec, (colour, dash) in zip(job.specs, method_styles(names), strict=True)
            ],
            "reference": reference,
            "clusters": [{"name": name, "vertices": idx.tolist()} for name, idx in job.clusters],
            "view": [float(v) for v in view],
            "fps": float(job.evaluator.animator.fps),
            "count": int(job.count),
            "range": [self.start, self.stop],
            "stride": self.stride,
            "note": note,
            "frames": frames.tolist(),
            "grid": {"origin": origin, "step": step},
            "positions": positions,
            "bonesData": bone_data,
            "metrics": {"frames": np.asarray(metric_frames).tolist(), "series": series},
            "summary": [
                {
                    "label": s.spec,
                    "worst_area": html.finite_or_none([s.worst_area])[0],
                    "mean_area": html.finite_or_none([s.mean_area])[0],
                    "not_simple": s.not_simple,
                    "frames": s.frames,
                    "worst_own_sample_error": html.finite_or_none([s.worst_sample_error])[0],
                    "input_positions": s.input_positions,
                }
                for s in summaries
            ],
        }


def page_bytes(data: dict) -> bytes:
    """The page of `Collector.data`."""
    return html.page(data["title"], data, "compare.js")
