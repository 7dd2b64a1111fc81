"""A slow, loop-per-vertex implementation of docs/method.md (transforms, LBS,
pose space in both scopes and both interpolations, PSD, CCM with per-cluster
tension), written separately from the engine so the engine's vectorized code
can be checked against it."""

from __future__ import annotations

import math

import numpy as np


def mat(x, y, rot, sx, sy):
    c, s = math.cos(math.radians(rot)), math.sin(math.radians(rot))
    return np.array([[c * sx, -s * sy, x], [s * sx, c * sy, y], [0, 0, 1.0]])


def world_matrices(rig: dict, pose: dict) -> dict:
    """Bone name -> world matrix under a pose {bone: {rotation, translation, scale}}."""
    bones = {b["name"]: b for b in rig["bones"]}
    out = {}

    def get(name):
        if name in out:
            return out[name]
        b = bones[name]
        p = pose.get(name, {})
        dx, dy = p.get("translation", (0, 0))
        ms = p.get("scale", (1, 1))
        sc = b.get("scale", [1, 1])
        local = mat(
            b.get("x", 0) + dx,
            b.get("y", 0) + dy,
            b.get("rotation", 0) + p.get("rotation", 0),
            sc[0] * ms[0],
            sc[1] * ms[1],
        )
        parent = b.get("parent")
        out[name] = local if parent is None else get(parent) @ local
        return out[name]

    for name in bones:
        get(name)
    return out


def vertices(rig):
    """[(part index, local index, bind xy, weights dict)] in CSV order."""
    out = []
    for p, part in enumerate(rig["parts"]):
        pts = list(part["outline"]) + list(part.get("interior", []))
        ws = list(part["weights"]) + list(part.get("interior_weights", []))
        for i, (v, w) in enumerate(zip(pts, ws, strict=True)):
            total = sum(w.values())
            out.append((p, i, np.array(v, float), {k: x / total for k, x in w.items()}))
    return out


def blend(w, world, bind):
    m = np.zeros((3, 3))
    for j, wj in w.items():
        m += wj * world[j] @ np.linalg.inv(bind[j])
    return m


def apply(m, v):
    return (m @ np.array([v[0], v[1], 1.0]))[:2]


def lbs(rig, pose):
    world = world_matrices(rig, pose)
    bind = world_matrices(rig, {})
    return np.array([apply(blend(w, world, bind), v) for _, _, v, w in vertices(rig)])


def diag(rig):
    pts = np.array([v for _, _, v, _ in vertices(rig)])
    return float(np.linalg.norm(pts.max(0) - pts.min(0)))


def pose_vector(rig, channels, pose):
    out = []
    for bone, ch in channels:
        p = pose.get(bone, {})
        if ch == "rotation":
            out.append(("rot", math.radians(p.get("rotation", 0))))
        elif ch == "translation":
            t = p.get("translation", (0, 0))
            out += [("lin", t[0] / diag(rig)), ("lin", t[1] / diag(rig))]
        else:
            s = p.get("scale", (1, 1))
            out += [("lin", math.log(s[0])), ("lin", math.log(s[1]))]
    return out


def pose_distance(a, b):
    total = 0.0
    for (kind, x), (_, y) in zip(a, b, strict=True):
        d = x - y
        if kind == "rot":
            while d > math.pi:
                d -= 2 * math.pi
            while d <= -math.pi:
                d += 2 * math.pi
        total += d * d
    return math.sqrt(total)


def sample_names(rig, samples_key):
    names = []
    for s in rig.get(samples_key, []):
        if s["pose"] not in names:
            names.append(s["pose"])
    return names


def named_channels(rig, names):
    channels = []
    for n in names:
        for bone, chans in rig["poses"][n].items():
            for ch in ("rotation", "translation", "scale"):
                if ch in chans and (bone, ch) not in channels:
                    channels.append((bone, ch))
    return channels


def ancestors(rig, bone):
    """The bone and its ancestors, upwards."""
    parent = {b["name"]: b.get("parent") for b in rig["bones"]}
    out = [bone]
    while parent[out[-1]] is not None:
        out.append(parent[out[-1]])
    return out


def driving_bones(rig, bones):
    """Bones on the paths from the lowest common ancestor (excluded) down to
    each of ``bones``; from each root where there is none; ``bones`` if empty."""
    chains = [ancestors(rig, b) for b in bones]
    common = [b for b in chains[0] if all(b in c for c in chains)]
    out = set()
    for chain in chains:
        for b in chain:
            if common and b == common[0]:
                break
            out.add(b)
    return out or set(bones)


def wrap(angle):
    while angle > math.pi:
        angle -= 2 * math.pi
    while angle <= -math.pi:
        angle += 2 * math.pi
    return angle


def interpolate(rig, channels, names, pose, settings):
    """c(X) over the rest pose and ``names`` restricted to ``channels``; a
    list, c[0] for the rest pose."""
    points = [pose_vector(rig, channels, {})] + [
        pose_vector(rig, channels, rig["poses"][n]) for n in names
    ]
    k = len(points)
    x = pose_vector(rig, channels, pose)
    if settings.get("interpolation", "gaussian") == "linear":
        assert len(x) == 1 and channels[0][1] == "rotation"
        knots = sorted(range(k), key=lambda i: wrap(points[i][0][1]))
        xs = [wrap(points[i][0][1]) for i in knots]
        v = wrap(x[0][1])
        c = [0.0] * k
        if v <= xs[0]:
            c[knots[0]] = 1.0
        elif v >= xs[-1]:
            c[knots[-1]] = 1.0
        else:
            for j in range(k - 1):
                if xs[j] <= v <= xs[j + 1]:
                    t = (v - xs[j]) / (xs[j + 1] - xs[j])
                    c[knots[j]], c[knots[j + 1]] = 1 - t, t
                    break
        return c
    dist = np.array([[pose_distance(points[i], points[j]) for j in range(k)] for i in range(k)])
    sigma = settings.get("rbf_width")
    if sigma is None:
        sigma = np.mean([min(dist[i, j] for j in range(k) if j != i) for i in range(k)])
    phi = np.exp(-((dist / sigma) ** 2))
    lam = settings.get("rbf_regularization", 0)
    a = phi + lam * np.diag([0] + [1] * (k - 1))
    px = np.array([math.exp(-((pose_distance(x, p) / sigma) ** 2)) for p in points])
    return list(np.linalg.solve(a, px))


def cluster_group(rig, p, i):
    """The vertices of the clusters of part ``p`` that chain to vertex ``i``
    by shared vertices."""
    clusters = [set(c["vertices"]) for c in rig["parts"][p].get("clusters", [])]
    group = {i}
    grown = True
    while grown:
        grown = False
        for c in clusters:
            if c & group and not c <= group:
                group |= c
                grown = True
    return group


def rbf_weights(rig, samples_key, pose, settings, group=None):
    """{pose name: c_k(X)} for the method's sample poses (the rest pose left
    out). ``group``: (part index, vertex set) under pose_space=per_cluster;
    None, or pose_space=global: the whole rig."""
    names = sample_names(rig, samples_key)
    if not names:
        return {}
    channels = named_channels(rig, names)
    if group is not None and settings.get("pose_space", "per_cluster") == "per_cluster":
        p, members = group
        part = rig["parts"][p]
        weight_maps = list(part["weights"]) + list(part.get("interior_weights", []))
        bones = sorted({b for v in members for b, w in weight_maps[v].items() if w > 0})
        drive = driving_bones(rig, bones)
        channels = [(b, ch) for b, ch in channels if b in drive]
        names = [
            n
            for n in names
            if any(
                s["pose"] == n
                and s["part"] == part["name"]
                and any(int(k) in members for k in s["positions"])
                for s in rig.get(samples_key, [])
            )
        ]
        if not names:
            return {}
    c = interpolate(rig, channels, names, pose, settings)
    return dict(zip(names, c[1:], strict=True))


def psd(rig, pose, settings=None):
    settings = {**rig.get("settings", {}), **(settings or {})}
    world = world_matrices(rig, pose)
    bind = world_matrices(rig, {})
    verts = vertices(rig)
    out = []
    part_index = {part["name"]: p for p, part in enumerate(rig["parts"])}
    for p, i, v0, w in verts:
        total = v0.copy()
        shapes = [s for s in rig.get("psd_shapes", []) if part_index[s["part"]] == p]
        named = {int(k) for s in shapes for k in s["positions"]}
        c = rbf_weights(rig, "psd_shapes", pose, settings, (p, named)) if i in named else {}
        for shape in shapes:
            if str(i) not in shape["positions"]:
                continue
            mk = blend(w, world_matrices(rig, rig["poses"][shape["pose"]]), bind)
            s = np.array(shape["positions"][str(i)], float)
            delta = apply(np.linalg.inv(mk), s) - v0
            total = total + c[shape["pose"]] * delta
        out.append(apply(blend(w, world, bind), total))
    return np.array(out)


def cluster_positions(rig, pose, settings):
    """CCM positions of every outline vertex before the spline: cluster vertices
    corrected, others at LBS. Returns {(part, i): xy}."""
    world = world_matrices(rig, pose)
    bind = world_matrices(rig, {})
    part_index = {part["name"]: p for p, part in enumerate(rig["parts"])}
    out = {}
    for p, i, v0, w in vertices(rig):
        pos = apply(blend(w, world, bind), v0)
        group = (p, cluster_group(rig, p, i))
        c = rbf_weights(rig, "cluster_samples", pose, settings, group)
        for sample in rig.get("cluster_samples", []):
            if part_index[sample["part"]] != p or str(i) not in sample["positions"]:
                continue
            k = sample["pose"]
            s = np.array(sample["positions"][str(i)], float)
            xk = world_matrices(rig, rig["poses"][sample["pose"]])
            for j, wj in w.items():
                if wj > 0:
                    d = apply(np.linalg.inv(xk[j]), s) - apply(np.linalg.inv(bind[j]), v0)
                    pos = pos + wj * c[k] * (world[j][:2, :2] @ d)
        out[(p, i)] = pos
    return out


ALPHA = {"chord": 1.0, "centripetal": 0.5, "uniform": 0.0}


def hermite(pa, ma, pb, mb, h, u):
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    d00 = 6 * u**2 - 6 * u
    d10 = 3 * u**2 - 4 * u + 1
    d01 = -6 * u**2 + 6 * u
    d11 = 3 * u**2 - 2 * u
    point = h00 * pa + h10 * h * ma + h01 * pb + h11 * h * mb
    deriv = d00 * pa + d10 * h * ma + d01 * pb + d11 * h * mb
    return point, deriv


def closed_spline(points, alpha, q):
    """Knot spacings and tangents of a closed cardinal spline; ``q`` a tension
    per point (a list) or one for all."""
    m = len(points)
    q = list(q) if isinstance(q, list | tuple) else [q] * m
    spacing = [np.linalg.norm(points[(i + 1) % m] - points[i]) ** alpha for i in range(m)]
    spacing = [
        s if np.linalg.norm(points[(i + 1) % m] - points[i]) > 0 else 0.0
        for i, s in enumerate(spacing)
    ]
    nonzero = [s for s in spacing if s > 0]
    fill = sum(nonzero) / len(nonzero) if nonzero else 1.0
    spacing = [s if s > 0 else fill for s in spacing]
    tangents = [
        (1 - q[i]) * (points[(i + 1) % m] - points[i - 1]) / (spacing[i - 1] + spacing[i])
        for i in range(m)
    ]
    return spacing, tangents


def unit(v, fallback, eps):
    n = np.linalg.norm(v)
    return v / n if n > eps else fallback


def ccm(rig, pose, settings=None):
    settings = {**rig.get("settings", {}), **(settings or {})}
    defaults = {"tension": -0.5, "parameterization": "chord", "free_parameter": "bind"}
    settings = {**defaults, "detail": True, **settings}
    alpha = ALPHA[settings["parameterization"]]
    q = settings["tension"]
    eps = 1e-12 * diag(rig)
    fixed_pos = cluster_positions(rig, pose, settings)
    lbs_all = lbs(rig, pose)
    result = []
    start = 0
    for p, part in enumerate(rig["parts"]):
        n_out = len(part["outline"])
        n_int = len(part.get("interior", []))
        bind = [np.array(v, float) for v in part["outline"]]
        lbs_out = [lbs_all[start + i] for i in range(n_out)]
        cluster = {v for c in part.get("clusters", []) for v in c["vertices"]}
        fixed = []
        for i, w in enumerate(part["weights"]):
            total = sum(w.values())
            if i in cluster or any(x / total >= 1 - 1e-9 for x in w.values()):
                fixed.append(i)
        current = [fixed_pos[(p, i)] for i in range(n_out)]
        free = [i for i in range(n_out) if i not in fixed]
        if len(fixed) >= 3 and free:
            P = [current[i] for i in fixed]
            PB = [bind[i] for i in fixed]
            # A cluster's own tension at its vertices, the method's elsewhere.
            own = {
                v: c["tension"]
                for c in part.get("clusters", [])
                if c.get("tension") is not None
                for v in c["vertices"]
            }
            qs = [own.get(i, q) for i in fixed]
            spacing, tang = closed_spline(P, alpha, qs)
            spacing_b, tang_b = closed_spline(PB, alpha, qs)
            m = len(fixed)
            for s in range(m):
                a, b = fixed[s], fixed[(s + 1) % m]
                run = []
                i = (a + 1) % n_out
                while i != b:
                    run.append(i)
                    i = (i + 1) % n_out
                if not run:
                    continue

                def fractions(pts, run=run, a=a, b=b):
                    chain = [a] + run + [b]
                    lengths = [
                        np.linalg.norm(pts[chain[k + 1]] - pts[chain[k]])
                        for k in range(len(chain) - 1)
                    ]
                    total = sum(lengths)
                    if total <= eps:
                        return [(k + 1) / (len(run) + 1) for k in range(len(run))]
                    return [sum(lengths[: k + 1]) / total for k in range(len(run))]

                ub = fractions(bind)
                u = ub if settings["free_parameter"] == "bind" else fractions(lbs_out)
                for k, v in enumerate(run):
                    sb, dsb = hermite(
                        PB[s], tang_b[s], PB[(s + 1) % m], tang_b[(s + 1) % m], spacing_b[s], ub[k]
                    )
                    sc, dsc = hermite(
                        P[s], tang[s], P[(s + 1) % m], tang[(s + 1) % m], spacing[s], u[k]
                    )
                    if settings["detail"]:
                        tb = unit(dsb, unit(PB[(s + 1) % m] - PB[s], np.array([1.0, 0]), eps), eps)
                        t = unit(dsc, unit(P[(s + 1) % m] - P[s], tb, eps), eps)
                        fb = np.array([[tb[0], -tb[1]], [tb[1], tb[0]]])
                        fc = np.array([[t[0], -t[1]], [t[1], t[0]]])
                        sc = sc + fc @ np.linalg.inv(fb) @ (bind[v] - sb)
                    current[v] = sc
        for i in range(n_out):
            result.append(current[i])
        # interior: LBS + MVC of the outline corrections (see engine for MVC)
        corr = [current[i] - lbs_out[i] for i in range(n_out)]
        for i in range(n_int):
            x = np.array(part["interior"][i], float)
            lam = mvc(bind, x)
            result.append(lbs_all[start + n_out + i] + sum(lam[j] * corr[j] for j in range(n_out)))
        start += n_out + n_int
    return np.array(result)


def mvc(polygon, x):
    """Mean value coordinates, Hormann-Floater (2006), for a point not on the outline."""
    m = len(polygon)
    s = [np.array(v) - x for v in polygon]
    r = [np.linalg.norm(v) for v in s]
    tan_half = []
    for i in range(m):
        j = (i + 1) % m
        det = s[i][0] * s[j][1] - s[i][1] * s[j][0]
        tan_half.append(det / (r[i] * r[j] + s[i] @ s[j]))
    w = [(tan_half[i - 1] + tan_half[i]) / r[i] for i in range(m)]
    total = sum(w)
    return [x / total for x in w]
