"""A second family of synthetic rigs, unlike the bench strip (bench/rigs.py), to
check that the engine's speed is not tuned to one rig: a crowd of parts on a
branching bone tree.

- Bones form a random tree (each bone hangs from a random earlier one, at its
  tail or part-way along it, at a random angle), not a chain.
- 8 to 20 parts of very different sizes. Each part is a closed outline around a
  path of one to three bones of the tree (a bent capsule); every fourth part
  of at most 2,000 vertices also carries interior vertices along its spine
  (SPEC §6), a tenth of its vertices, as an imported mesh would (CCM moves
  them by dense mean value coordinates: outline x interior work per frame).
- Every vertex weighs on up to four bones, the nearest bone segments anywhere
  in the tree (not only the part's own), so a part's vertices reach bones of
  other branches; vertices near one bone alone are rigid.
- Every joint a part covers carries a control cluster (the outline vertices
  nearest the joint on both sides), sampled at 2 to 4 poses of its own, so the
  pose space has dozens of poses; PSD shapes sculpt the blended vertices
  around those joints at the same poses.

Sample positions are the LBS positions at their pose plus a random offset. The
animation (`crowd_anim`) rotates every bone and translates the root and a few
other bones (rigid motions only, so DQS accepts it).
"""

from __future__ import annotations

import numpy as np


def _fk(parent, x, y, rotation, length, extra_rotation=None):
    """World matrices (B, 3, 3) of bones listed parents first, and their heads
    and tails (B, 2) each."""
    n = len(parent)
    rot = np.radians(rotation + (0.0 if extra_rotation is None else extra_rotation))
    world = np.zeros((n, 3, 3))
    for j in range(n):
        c, s = np.cos(rot[j]), np.sin(rot[j])
        local = np.array([[c, -s, x[j]], [s, c, y[j]], [0.0, 0.0, 1.0]])
        world[j] = local if parent[j] < 0 else world[parent[j]] @ local
    heads = world[:, :2, 2]
    tails = heads + world[:, :2, 0] * length[:, None]
    return world, heads, tails


def _segment_distances(points, heads, tails):
    """Distance from every point (n, 2) to every bone segment, (n, B)."""
    d = tails - heads
    dd = np.maximum(np.einsum("bd,bd->b", d, d), 1e-12)
    rel = points[:, None, :] - heads[None]
    t = np.clip(np.einsum("nbd,bd->nb", rel, d) / dd, 0.0, 1.0)
    nearest = heads[None] + t[..., None] * d[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1)


def _capsule(spine, width, count):
    """``count`` points evenly spaced (by arc length) around a closed outline at
    ``width`` from the polyline ``spine`` (k, 2): one side out, a round cap,
    the other side back, a round cap."""
    seg = np.diff(spine, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    spine = np.vstack([spine[:1], spine[1:][keep]])
    dense = []
    for a, b in zip(spine[:-1], spine[1:], strict=True):
        steps = max(2, int(np.linalg.norm(b - a) / 2.0))
        dense.append(a + (b - a) * np.linspace(0.0, 1.0, steps, endpoint=False)[:, None])
    dense.append(spine[-1:])
    path = np.vstack(dense)
    tangent = np.gradient(path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    left = path + width * normal
    right = (path - width * normal)[::-1]
    ring = np.vstack(
        [left, _arc(path[-1], normal[-1], width), right, _arc(path[0], -normal[0], width)]
    )
    edges = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(edges)])
    s = np.linspace(0.0, cum[-1], count, endpoint=False)
    closed = np.vstack([ring, ring[:1]])
    return np.stack([np.interp(s, cum, closed[:, k]) for k in range(2)], axis=1), path


def _arc(centre, start_normal, width):
    """A half circle around ``centre`` from ``+start_normal`` to ``-start_normal``,
    turning clockwise (the outline's side of travel), ends excluded."""
    a0 = np.arctan2(start_normal[1], start_normal[0])
    angles = a0 - np.linspace(0.0, np.pi, 24)[1:-1]
    return centre + width * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def _weights(points, heads, tails, rng):
    """Up to four bones per point, the nearest segments anywhere in the tree;
    rigid (one bone) where one dominates."""
    dist = _segment_distances(points, heads, tails)
    near = np.argsort(dist, axis=1, kind="stable")[:, :4]
    d = np.take_along_axis(dist, near, axis=1)
    raw = 1.0 / (d + 1.0) ** 4 * rng.uniform(0.9, 1.1, d.shape)
    raw /= raw.sum(axis=1, keepdims=True)
    raw[raw < 0.03] = 0.0
    raw /= raw.sum(axis=1, keepdims=True)
    w = np.zeros(dist.shape)
    np.put_along_axis(w, near, raw, axis=1)
    rigid = w.max(axis=1) > 0.9
    w[rigid] = (w[rigid] == w[rigid].max(axis=1, keepdims=True)).astype(float)
    w = np.round(w, 12)
    return w / w.sum(axis=1, keepdims=True)


def crowd_rig(n_vertices: int, n_bones: int, seed: int = 0) -> dict:
    """A ``ccm-rig`` dict of ``n_vertices`` vertices (outline and interior)
    over a tree of ``n_bones`` bones, in 8 to 20 parts (fewer when there are
    under 64 vertices per part)."""
    rng = np.random.default_rng(seed)
    names = [f"b{j}" for j in range(n_bones)]
    parent = np.full(n_bones, -1)
    x, y = np.zeros(n_bones), np.zeros(n_bones)
    rotation = np.zeros(n_bones)
    length = rng.uniform(60.0, 120.0, n_bones)
    children = np.zeros(n_bones)
    for j in range(1, n_bones):
        # Prefer bones with few children: a bushy tree, with long branches too.
        p = 1.0 / (1.0 + children[:j]) ** 2
        parent[j] = rng.choice(j, p=p / p.sum())
        children[parent[j]] += 1
        x[j] = length[parent[j]] * (1.0 if rng.random() < 0.75 else rng.uniform(0.3, 0.8))
        rotation[j] = rng.uniform(-110.0, 110.0)
    rotation[0] = rng.uniform(0.0, 360.0)
    bind_world, heads, tails = _fk(parent, x, y, rotation, length)

    # Parts: paths of 1-3 bones (grandparent, parent, bone), sizes spread wide.
    n_parts = int(rng.integers(8, 21))
    n_parts = min(n_parts, max(1, n_vertices // 64))
    if n_parts <= n_bones:
        centres = rng.permutation(n_bones)[:n_parts]
    else:
        centres = rng.integers(0, n_bones, n_parts)
    share = rng.dirichlet(np.full(n_parts, 0.7))
    sizes = np.maximum(48, np.floor(share * n_vertices)).astype(int)
    while sizes.sum() > n_vertices:
        sizes[np.argmax(sizes)] -= sizes.sum() - n_vertices
    sizes[np.argmax(sizes)] += n_vertices - sizes.sum()

    parts, cluster_samples, psd_shapes, poses = [], [], [], {}
    clustered = []  # (part name, rest, weights, joint bone, cluster)
    for k, (bone, size) in enumerate(zip(centres.tolist(), sizes.tolist(), strict=True)):
        chain = [bone]
        while len(chain) < int(rng.integers(1, 4)) and parent[chain[0]] >= 0:
            chain.insert(0, int(parent[chain[0]]))
        # Through every head and tail: a bone hung part-way along its parent
        # starts there, not at the parent's tail.
        spine = np.vstack([heads[chain[0]]] + [p for j in chain for p in (heads[j], tails[j])])
        width = rng.uniform(8.0, 25.0)
        n_int = size // 10 if k % 4 == 3 and size <= 2000 else 0
        n_out = size - n_int
        outline, path = _capsule(spine, width, n_out)
        interior = np.zeros((0, 2))
        if n_int:
            along = np.linspace(0.0, 1.0, (n_int + 1) // 2 + 2)[1:-1]
            idx = np.clip((along * (len(path) - 1)).astype(int), 1, len(path) - 2)
            tangent = path[idx + 1] - path[idx - 1]
            tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
            normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
            inner = np.vstack([path[idx] + 0.4 * width * normal, path[idx] - 0.4 * width * normal])
            interior = inner[:n_int]
        w = _weights(np.vstack([outline, interior]), heads, tails, rng)

        def wmap(row):
            return {names[j]: float(row[j]) for j in np.nonzero(row)[0]}

        name = f"part{k}"
        part = {
            "name": name,
            "outline": outline.round(9).tolist(),
            "weights": [wmap(r) for r in w[:n_out]],
        }
        if n_int:
            part["interior"] = interior.round(9).tolist()
            part["interior_weights"] = [wmap(r) for r in w[n_out:]]
        # A cluster at every joint of the path: the outline vertex nearest the
        # joint on each side, and a neighbour of each on every other joint.
        clusters = []
        for j in chain[1:]:
            joint = heads[j]
            dist = np.linalg.norm(outline - joint, axis=1)
            first = int(np.argmin(dist))
            ring = np.abs((np.arange(n_out) - first + n_out // 2) % n_out - n_out // 2)
            second = int(np.argmin(np.where(ring > n_out // 4, dist, np.inf)))
            members = {first, second}
            if j % 2:
                members |= {(first + 1) % n_out, (second + 1) % n_out}
            members -= {v for c in clusters for v in c["vertices"]}
            if len(members) >= 2:
                clusters.append({"name": f"joint{j}", "vertices": sorted(members)})
                clustered.append((name, np.vstack([outline, interior]), w, j, clusters[-1]))
        if clusters:
            part["clusters"] = clusters
        parts.append(part)

    # Poses: 2-4 per clustered joint, bending it (and sometimes its parent),
    # shared by the parts that cover that joint.
    joint_poses = {}
    for _, _, _, j, _ in clustered:
        if j in joint_poses:
            continue
        count = int(rng.integers(2, 5))
        angles = rng.choice([-75.0, -50.0, -25.0, 25.0, 50.0, 75.0], count, replace=False)
        joint_poses[j] = []
        for a in angles.tolist():
            offsets = {names[j]: {"rotation": a}}
            if parent[j] >= 0 and rng.random() < 0.5:
                offsets[names[parent[j]]] = {"rotation": -0.3 * a}
            pose_name = f"bend{j}_{int(a):+d}"
            poses[pose_name] = offsets
            extra = np.zeros(n_bones)
            for b, ch in offsets.items():
                extra[names.index(b)] = ch["rotation"]
            world, _, _ = _fk(parent, x, y, rotation, length, extra)
            joint_poses[j].append((pose_name, world @ np.linalg.inv(bind_world)))  # (B, 3, 3)
    for name, rest, w, j, cluster in clustered:
        homo = np.concatenate([rest, np.ones((len(rest), 1))], axis=1)
        # PSD: the blended vertices within reach of the joint, and the cluster's.
        reach = np.linalg.norm(rest - heads[j], axis=1) < 2.5 * 25.0
        named = sorted(set(np.nonzero(reach & (w.max(axis=1) < 1.0))[0].tolist()))
        named = sorted(set(named) | set(cluster["vertices"]))
        for pose_name, skin in joint_poses[j]:
            lbs = np.einsum("nb,bij,nj->ni", w, skin[:, :2], homo)

            def jitter(vertices, scale, lbs=lbs):
                return {
                    str(v): (lbs[v] + rng.normal(0.0, scale, 2)).round(9).tolist() for v in vertices
                }

            cluster_samples.append(
                {"pose": pose_name, "part": name, "positions": jitter(cluster["vertices"], 2.0)}
            )
            psd_shapes.append({"pose": pose_name, "part": name, "positions": jitter(named, 1.5)})

    bones = []
    for j in range(n_bones):
        bone = {
            "name": names[j],
            "parent": None if parent[j] < 0 else names[parent[j]],
            "x": float(x[j]),
            "y": float(y[j]),
            "rotation": float(rotation[j]),
            "length": float(length[j]),
        }
        bones.append(bone)
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": f"crowd-{n_vertices}-{n_bones}-{seed}",
        "bones": bones,
        "parts": parts,
        "poses": poses,
        "cluster_samples": cluster_samples,
        "psd_shapes": psd_shapes,
    }


def crowd_anim(n_bones: int, frames: int, seed: int = 1, *, fps: float = 50.0) -> dict:
    """A ``ccm-anim`` dict of exactly ``frames`` frames: every bone rotates
    (linear and eased keys at uneven times), the root and a few other bones
    translate; no scale, so every motion is rigid."""
    rng = np.random.default_rng(seed)
    duration = (frames - 1) / fps
    tracks = {}
    for j in range(n_bones):
        count = max(2, int(duration * rng.uniform(0.5, 2.0)) + 2)
        times = np.sort(rng.uniform(0.0, duration, count))
        times[0], times[-1] = 0.0, duration
        times = np.unique(times)
        values = rng.uniform(-45.0, 45.0, len(times))
        keys = []
        for t, v in zip(times.tolist(), values.tolist(), strict=True):
            key = {"t": t, "value": v}
            if rng.random() < 0.5:
                key["curve"] = [0.42, 0.0, 0.58, 1.0]
            keys.append(key)
        track = {"rotation": keys}
        if j == 0 or rng.random() < 0.1:
            end = {"t": float(duration), "value": rng.uniform(-30.0, 30.0, 2).tolist()}
            # One frame (duration 0) holds one key: key times must increase.
            track["translation"] = [{"t": 0.0, "value": [0.0, 0.0]}] + ([end] if duration else [])
        tracks[f"b{j}"] = track
    return {"format": "ccm-anim", "version": 1, "fps": fps, "duration": duration, "tracks": tracks}
