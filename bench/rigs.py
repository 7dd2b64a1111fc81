"""Synthetic rigs and animations for benchmarks: a long strip over a chain of
bones, sized by vertices and bones.

The strip's outline runs along the top edge and back along the bottom. Vertices
in the middle of a bone are rigid (one bone); around each joint they blend up
to four bones (the joint's two bones and their neighbours), so they are free
spline vertices for CCM. Every fourth joint carries a control cluster (the top
and bottom vertex nearest the joint) sampled at the poses that bend that joint
(two for every cluster, a third for the first two), and PSD shapes sculpt the
blended vertices around those joints at the same poses, so both corrective
methods do real work, in both pose-space scopes. The animation bends every bone with
smoothly varying, reproducible rotations and moves the root (rigid motions
only, so DQS accepts it).
"""

from __future__ import annotations

import numpy as np


def strip_rig(n_vertices: int, n_bones: int, *, seed: int = 0, cluster_every: int = 4) -> dict:
    """A ``ccm-rig`` dict with ``n_vertices`` outline vertices (even) and ``n_bones`` bones."""
    rng = np.random.default_rng(seed)
    length = 100.0
    n_side = n_vertices // 2
    xs = np.linspace(0.0, n_bones * length, n_side)
    bones = [
        {
            "name": f"b{j}",
            "parent": None if j == 0 else f"b{j - 1}",
            "x": 0.0 if j == 0 else length,
            "y": 0.0,
            "rotation": 0.0,
            "length": length,
        }
        for j in range(n_bones)
    ]
    # Weights: a smooth bump per bone, cut to the 4 largest; rigid where one dominates.
    centres = (np.arange(n_bones) + 0.5) * length
    raw = np.exp(-(((xs[:, None] - centres[None, :]) / (0.45 * length)) ** 2))
    top4 = np.argsort(-raw, axis=1, kind="stable")[:, :4]
    w = np.zeros_like(raw)
    np.put_along_axis(w, top4, np.take_along_axis(raw, top4, axis=1), axis=1)
    w[w < 0.02 * w.max(axis=1, keepdims=True)] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    rigid = w.max(axis=1) > 0.9
    w[rigid] = (w[rigid] == w[rigid].max(axis=1, keepdims=True)).astype(float)
    w = np.round(w, 12)
    w /= w.sum(axis=1, keepdims=True)

    def wmap(i):
        return {f"b{j}": float(w[i, j]) for j in np.nonzero(w[i])[0]}

    top = [[float(x), 10.0 + 2.0 * np.sin(x / 37.0)] for x in xs]
    bottom = [[float(x), -10.0 - 2.0 * np.cos(x / 41.0)] for x in xs[::-1]]
    outline = top + bottom
    weights = [wmap(i) for i in range(n_side)] + [wmap(i) for i in range(n_side)[::-1]]
    n = len(outline)

    joints = list(range(1, n_bones, cluster_every))
    clusters, sampled = [], []
    for j in joints:
        t = int(np.argmin(np.abs(xs - j * length)))
        clusters.append({"name": f"joint{j}", "vertices": [t, n - 1 - t]})
        sampled += [t, n - 1 - t]
    pose_names = ["bend", "twist", "curl"]
    # A joint's poses are distinct angles of it: each cluster's own pose space
    # (pose_space=per_cluster, its joint's rotation) has distinct samples.
    poses = {
        "bend": {f"b{j}": {"rotation": 60.0} for j in joints},
        "twist": {f"b{j}": {"rotation": -45.0} for j in joints},
        "curl": {f"b{j}": {"rotation": 30.0 * (2 + (j % 3))} for j in joints[:2]},
    }
    # The clusters each pose bends (curl: the first two).
    posed = {"bend": sampled, "twist": sampled, "curl": sampled[:4]}
    rest = np.array(outline)

    def jitter(idx, scale):
        return {str(i): [float(v) for v in rest[i] + rng.normal(0, scale, 2)] for i in idx}

    blended = np.nonzero(~np.concatenate([rigid, rigid[::-1]]))[0]
    near = [i for i in blended if any(abs(rest[i, 0] - j * length) < 0.3 * length for j in joints)]
    near = sorted(set(near) - set(sampled))
    cluster_samples = [
        {"pose": p, "part": "strip", "positions": jitter(posed[p], 3.0)} for p in pose_names
    ]
    psd_shapes = [
        {"pose": p, "part": "strip", "positions": jitter(sampled + near, 2.0)} for p in pose_names
    ]
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": f"strip-{n}-{n_bones}",
        "bones": bones,
        "parts": [{"name": "strip", "outline": outline, "weights": weights, "clusters": clusters}],
        "poses": poses,
        "cluster_samples": cluster_samples,
        "psd_shapes": psd_shapes,
    }


def strip_anim(n_bones: int, frames: int, *, fps: float = 50.0, seed: int = 1) -> dict:
    """A ``ccm-anim`` dict of exactly ``frames`` frames bending every bone."""
    rng = np.random.default_rng(seed)
    duration = (frames - 1) / fps
    # Keys span at least one frame's time, so a one-frame animation is valid too.
    key_times = np.linspace(0.0, max(duration, 1.0 / fps), max(2, int(duration) + 2))
    tracks = {}
    for j in range(n_bones):
        values = rng.uniform(-40.0, 40.0, len(key_times))
        values[0] = 0.0
        keys = [{"t": float(t), "value": float(v)} for t, v in zip(key_times, values, strict=True)]
        for k in keys[::2]:
            k["curve"] = [0.42, 0.0, 0.58, 1.0]
        tracks[f"b{j}"] = {"rotation": keys}
    tracks["b0"]["translation"] = [
        {"t": 0.0, "value": [0.0, 0.0]},
        {"t": float(key_times[-1]), "value": [50.0, -20.0]},
    ]
    return {"format": "ccm-anim", "version": 1, "fps": fps, "duration": duration, "tracks": tracks}
