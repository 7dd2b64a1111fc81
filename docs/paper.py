"""Reproduce Bukatov, Gridchina and Zastavnoy (2013) on the shipped cylinder.

Makes every number and image of ``docs/paper.md``::

    .venv/bin/python docs/paper.py

It writes the experiment inputs into ``docs/paper/`` (animations and a PSD
rig variant, used by the ``ccm compare`` commands quoted in the doc, the
linear-weight cylinders of sections 4c and 5c, and the two-limb rig of section
7), runs those commands for the side-by-side images, draws figures of its own
(``fig1_model.png``, ``fig3_curves.png``, ``fig3_elbow.png``,
``fig7_interpolation.png``, ``fig7_cluster_tension.png``) into
``docs/images/paper/`` and prints the measured tables as Markdown. Positions
come from `ccm_cli.pipeline.evaluate_positions`; the reference shape is
``ideal_bend`` of ``samples/make_cylinder.py`` (fillet radius 20 unless a rig
variant says otherwise). Deterministic: the same code gives the same tables and the same
image bytes.

Measures (per frame, ``angle`` = rotation of ``lower`` in degrees):

- ``area_bind``: outline area / bind area (the ``area_ratio`` of ``ccm compare``);
- ``area_ideal``: outline area / area of the ideal bend at that angle;
- ``mean_d``: mean distance to the ideal over the 38 mixed-weight (band) vertices;
- ``max_d``: largest distance to the ideal over all vertices;
- ``mean_free``, ``max_free``: mean and largest distance to the ideal over the
  free vertices (band minus the two cluster vertices: 36 on the shipped rig);
- ``width``: distance between the two elbow cluster vertices (ideal: 20);
- ``turn_out``, ``turn_in``: the largest turning angle (degrees) at a vertex of
  the outer (bottom) and inner (top) edge; a corner gives a large value, a round
  bend spreads its turning over many vertices;
- ``reverse``: the largest turning against the bend on either edge (a bulge or
  a wiggle; 0 for the ideal);
- ``simple``: the outline is a simple ring (shapely, as ``ccm compare``).
"""

from __future__ import annotations

import copy
import csv
import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np
import shapely

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ccm_cli import formats, pipeline  # noqa: E402
from ccm_cli.model import RigData  # noqa: E402
from ccm_cli.skeleton import Poses  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "samples" / "cylinder" / "rig.json"
INPUTS = ROOT / "docs" / "paper"
IMAGES = ROOT / "docs" / "images" / "paper"
SIZE = 320
STEP = 5
LAST = 150
CURVE_LAST = 135
TABLE_ANGLES = (30, 60, 90, 120)
SWEEP_ANGLES = (15, 30, 45, 60, 75, 90, 105, 120, 135, 150)
CLUSTER = (12, 37)
TOP = slice(0, 25)
BOTTOM = slice(25, 50)
COLORS = {
    "ideal": "#444444",
    "lbs": "#c0392b",
    "psd": "#e67e22",
    "ccm": "#2471a3",
    "dqs": "#27ae60",
    "psd1": "#8e44ad",
}


def _load_make_cylinder():
    spec = importlib.util.spec_from_file_location(
        "make_cylinder", ROOT / "samples" / "make_cylinder.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MC = _load_make_cylinder()


# -- inputs ------------------------------------------------------------------


def sweep_anim(step: int = STEP, last: int = LAST) -> dict:
    """``lower`` from 0 to ``last`` degrees at 1 fps, a key every frame, so frame n
    is exactly n * step degrees."""
    keys = [{"t": n, "value": n * step} for n in range(last // step + 1)]
    return {
        "format": "ccm-anim",
        "version": 1,
        "fps": 1,
        "duration": len(keys) - 1,
        "tracks": {"lower": {"rotation": keys}},
    }


def pose_anim(angle: float) -> dict:
    """One frame with ``lower`` at ``angle`` (so the view box fits that pose)."""
    return {
        "format": "ccm-anim",
        "version": 1,
        "fps": 1,
        "duration": 0,
        "tracks": {"lower": {"rotation": [{"t": 0, "value": angle}]}},
    }


def base_rig() -> dict:
    return json.loads(RIG.read_text(encoding="utf-8"))


def bind_points(rig: dict) -> np.ndarray:
    return np.array(rig["parts"][0]["outline"], dtype=float)


def band_mask(rig: dict) -> np.ndarray:
    """Mixed-weight vertices (the elbow band)."""
    return np.array([len(w) == 2 for w in rig["parts"][0]["weights"]])


def cluster(rig: dict) -> tuple[int, int]:
    """Outline indices of the two elbow cluster vertices (``CLUSTER`` on the
    shipped rig)."""
    top, bottom = rig["parts"][0]["clusters"][0]["vertices"]
    return top, bottom


def free_mask(rig: dict) -> np.ndarray:
    free = band_mask(rig)
    free[list(cluster(rig))] = False
    return free


def psd_variant(rig: dict, poses: dict[str, float], per_edge: int | None) -> dict:
    """The rig with PSD shapes at ``poses`` (name -> angle), each naming the
    ``per_edge`` band vertices nearest the joint on each edge (None: every band
    vertex, 0: only the two cluster vertices), at their ideal-bend positions
    (the shipped sample's own construction)."""
    out = copy.deepcopy(rig)
    xs = MC.stations()
    outline = MC.bind_outline(xs)
    if per_edge == 0:
        vertices = list(CLUSTER)
    elif per_edge is None:
        vertices = [int(i) for i in np.nonzero(band_mask(rig))[0]]
    else:
        vertices = MC.psd_indices(xs, per_edge)
    out["poses"] = {**rig["poses"], **{n: {"lower": {"rotation": a}} for n, a in poses.items()}}
    out["psd_shapes"] = [
        {"pose": name, "part": "arm", "positions": MC._positions(outline, vertices, angle)}
        for name, angle in poses.items()
    ]
    return out


def shapes_at(rig: dict, poses: dict[str, float], per_edge: int | None, radius: float) -> dict:
    """Any cylinder rig with PSD shapes at ``poses`` (name -> angle), each
    naming the ``per_edge`` mixed-weight vertices nearest the joint on each
    edge (None: every mixed-weight vertex) at the ideal bend of fillet
    ``radius``."""
    out = copy.deepcopy(rig)
    bind = bind_points(rig)
    band = np.nonzero(band_mask(rig))[0]
    if per_edge is None:
        vertices = band.tolist()
    else:
        vertices = []
        for side in (bind[band, 1] > 0, bind[band, 1] < 0):
            edge = band[side]
            near = sorted(edge.tolist(), key=lambda i: (abs(bind[i, 0] - MC.JOINT_X), i))
            vertices += near[:per_edge]
        vertices = sorted(vertices)
    out["poses"] = {**rig["poses"], **{n: {"lower": {"rotation": a}} for n, a in poses.items()}}
    out["psd_shapes"] = []
    for name, angle in poses.items():
        points = MC.ideal_bend(bind[vertices], angle, radius=radius)
        positions = {
            str(i): [MC._num(x), MC._num(y)] for i, (x, y) in zip(vertices, points, strict=True)
        }
        out["psd_shapes"].append({"pose": name, "part": "arm", "positions": positions})
    return out


def ccm_variant(rig: dict, poses: dict[str, float], radius: float = MC.FILLET_RADIUS) -> dict:
    """The rig with its cluster sampled at ``poses`` (name -> angle), at the
    ideal bend of fillet ``radius`` (the shipped sample's construction)."""
    out = copy.deepcopy(rig)
    bind = bind_points(rig)
    vertices = list(cluster(rig))
    out["poses"] = {**rig["poses"], **{n: {"lower": {"rotation": a}} for n, a in poses.items()}}
    out["cluster_samples"] = []
    for name, angle in poses.items():
        points = MC.ideal_bend(bind[vertices], angle, radius=radius)
        positions = {
            str(i): [MC._num(x), MC._num(y)] for i, (x, y) in zip(vertices, points, strict=True)
        }
        out["cluster_samples"].append({"pose": name, "part": "arm", "positions": positions})
    return out


def linear_weights(outline, band: tuple[float, float]) -> list[dict]:
    """Weight maps of ``outline`` (n, 2): ``lower`` rises linearly from 0 to 1 over
    bind x in ``band``."""
    lo, hi = band
    weights = []
    for x, _ in outline:
        u = round(min(max((x - lo) / (hi - lo), 0.0), 1.0), MC.DECIMALS)
        w = {}
        if u < 1:
            w["upper"] = MC._num(1.0 - u)
        if u > 0:
            w["lower"] = MC._num(u)
        weights.append(w)
    return weights


def linear_weight_variant(rig: dict) -> dict:
    """The rig with linear instead of smoothstep weights over the band [50, 150]."""
    out = copy.deepcopy(rig)
    out["parts"][0]["weights"] = linear_weights(rig["parts"][0]["outline"], MC.BAND)
    return out


def linear_cylinder(rig: dict, band: tuple[float, float], radius: float, xs=None) -> dict:
    """The shipped cylinder rebuilt with linear weights over ``band``, its one
    cluster sample (bend90) at ``ideal_bend`` of fillet ``radius``, and no PSD
    shapes. ``xs``: bind x of the vertices along one edge (default: every
    ``BAND_STEP`` from 0 to ``LENGTH``)."""
    if xs is None:
        xs = np.arange(0.0, MC.LENGTH + MC.BAND_STEP / 2, MC.BAND_STEP)
    outline = MC.bind_outline(xs)
    top, bottom = MC.cluster_indices(xs)
    angle = MC.SAMPLE_ANGLES[MC.CLUSTER_POSE]
    sample = MC.ideal_bend(outline[[top, bottom]], angle, radius=radius)
    lo, hi = (MC._num(b) for b in band)
    out = copy.deepcopy(rig)
    out["name"] = f"cylinder-linear-{lo}-{hi}"
    out["note"] = (
        f"Written by docs/paper.py: the shipped cylinder with {len(xs)} vertices per edge "
        f"(x = {', '.join(str(MC._num(x)) for x in xs[:3])}, ... {MC._num(xs[-1])}), linear "
        f"weights over [{lo}, {hi}], its {MC.CLUSTER_POSE} cluster sample from ideal_bend with "
        f"fillet radius {MC._num(radius)}, no PSD shapes."
    )
    out["parts"][0]["outline"] = [[MC._num(px), MC._num(py)] for px, py in outline]
    out["parts"][0]["weights"] = linear_weights(outline, band)
    out["parts"][0]["clusters"] = [{"name": "elbow", "vertices": [top, bottom]}]
    out["poses"] = {MC.CLUSTER_POSE: {"lower": {"rotation": MC._num(angle)}}}
    out["cluster_samples"] = [
        {
            "pose": MC.CLUSTER_POSE,
            "part": "arm",
            "positions": {
                str(i): [MC._num(px), MC._num(py)]
                for i, (px, py) in zip((top, bottom), sample, strict=True)
            },
        }
    ]
    del out["psd_shapes"]
    return out


def psd_positions_count(rig: dict) -> int:
    return sum(len(s["positions"]) for s in rig["psd_shapes"])


def ccm_positions_count(rig: dict) -> int:
    return sum(len(s["positions"]) for s in rig["cluster_samples"])


# -- measures ----------------------------------------------------------------


def evaluate(rig: dict, anim: dict, spec: str, frames) -> np.ndarray:
    """Positions (F, n, 2) of ``spec`` at ``frames``."""
    r = formats.parse_rig(rig)
    a = formats.parse_anim(anim, rig=r)
    return pipeline.evaluate_positions(r, a, spec, frames)


def ideal(rig: dict, angle: float, radius: float = MC.FILLET_RADIUS) -> np.ndarray:
    return MC.ideal_bend(bind_points(rig), angle, radius=radius)


def area(points: np.ndarray) -> float:
    """Unsigned shoelace area of a closed outline (n, 2)."""
    p = points - points[0]
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def turning(points: np.ndarray) -> np.ndarray:
    """Signed turning angles (degrees, + = left) at the inner vertices of a polyline."""
    a = points[1:-1] - points[:-2]
    b = points[2:] - points[1:-1]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=1)))


def measure(rig: dict, points: np.ndarray, angle: float, radius: float = MC.FILLET_RADIUS) -> dict:
    """Every measure of the module docstring for one frame (bend angle > 0),
    against the ideal bend of fillet ``radius``."""
    bind = bind_points(rig)
    ref = ideal(rig, angle, radius)
    d = np.hypot(*(points - ref).T)
    top, bottom = cluster(rig)
    t_in, t_out = turning(points[TOP]), turning(points[BOTTOM])
    return {
        "area_bind": area(points) / area(bind),
        "area_ideal": area(points) / area(ref),
        "mean_d": float(d[band_mask(rig)].mean()),
        "max_d": float(d.max()),
        "mean_free": float(d[free_mask(rig)].mean()),
        "max_free": float(d[free_mask(rig)].max()),
        "width": float(np.hypot(*(points[top] - points[bottom]))),
        "turn_out": float(np.abs(t_out).max()),
        "turn_in": float(np.abs(t_in).max()),
        # The top edge turns left (+) and the bottom edge right (-) with the bend.
        "reverse": float(max(0.0, -t_in.min(), t_out.max())),
        "simple": bool(shapely.is_simple(shapely.linearrings(points))),
    }


def sweep(
    rig: dict, spec: str, angles, step: int = STEP, radius: float = MC.FILLET_RADIUS
) -> dict[int, dict]:
    """angle -> measures (against the ideal of fillet ``radius``), for angles
    that are multiples of ``step``."""
    frames = [a // step for a in angles]
    last = max(angles)
    positions = evaluate(rig, sweep_anim(step, max(last, step)), spec, frames)
    return {a: measure(rig, p, a, radius) for a, p in zip(angles, positions, strict=True)}


def ideal_sweep(rig: dict, angles) -> dict[int, dict]:
    return {a: measure(rig, ideal(rig, a), a) for a in angles}


def rigid_offset(rig: dict, angle: float) -> float:
    """Largest distance between the ideal and the rigid (single-bone) vertices'
    bone motion: 0 while the fillet stays inside the weight band."""
    rigid = ~band_mask(rig)
    lbs = evaluate(rig, pose_anim(angle), "lbs", [0])[0]
    return float(np.hypot(*(ideal(rig, angle) - lbs)[rigid].T).max())


def first_not_simple(rig: dict, spec: str, last: int = LAST) -> str:
    angles = list(range(STEP, last + 1, STEP))
    m = sweep(rig, spec, angles)
    bad = [a for a in angles if not m[a]["simple"]]
    return f"{bad[0]}°" if bad else "never"


# -- output ------------------------------------------------------------------


def fmt(x) -> str:
    """3-4 significant digits; booleans as yes/no."""
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, str):
        return x
    if abs(x) < 5e-5:
        return "0"
    if abs(x) >= 1000:
        return f"{x:.0f}"
    return f"{x:.4g}"


def table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def show(title: str, text: str) -> None:
    print(f"\n### {title}\n\n{text}")


def write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(MC.dumps(data) + "\n", encoding="utf-8", newline="\n")


def ccm_command() -> list[str]:
    exe = Path(sys.executable).with_name("ccm")
    return [str(exe)] if exe.exists() else [shutil.which("ccm") or "ccm"]


def compare(rig: Path, anim: Path, methods: str, out: Path, *extra: str) -> Path:
    """Run ``ccm compare`` from the repository root; return OUT."""
    args = ["compare", _rel(rig), _rel(anim), "--methods", methods, "-o", str(out), *extra]
    subprocess.run(ccm_command() + args, cwd=ROOT, check=True, capture_output=True, text=True)
    return out


def _rel(path: Path) -> str:
    return str(Path(path).resolve().relative_to(ROOT))


def compare_image(rig: Path, angle: int, methods: str, name: str, tmp: Path) -> None:
    anim = INPUTS / f"pose_{angle:03d}.anim.json"
    out = compare(rig, anim, methods, tmp / name, "--size", str(SIZE), "--format", "png")
    IMAGES.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(out / "compare" / "frame_00000.png", IMAGES / f"{name}.png")
    print(
        f"image {name}.png: ccm compare {_rel(rig)} {_rel(anim)} --methods {methods} "
        f"-o OUT --size {SIZE} --format png"
    )


def save(fig, name: str) -> None:
    IMAGES.mkdir(parents=True, exist_ok=True)
    fig.savefig(IMAGES / name, dpi=100, metadata={"Software": None})
    plt.close(fig)


def figure_model(rig: dict) -> None:
    """Fig. 1: the bind cylinder (weights, bones, cluster, PSD vertices) and the
    ideal bend at 90 degrees with the sample positions."""
    bind = bind_points(rig)
    lower = np.array([w.get("lower", 0.0) for w in rig["parts"][0]["weights"]])
    psd = sorted({int(v) for s in rig["psd_shapes"] for v in s["positions"]})
    fig, axes = plt.subplots(
        1, 2, figsize=(9.0, 3.0), layout="constrained", gridspec_kw={"width_ratios": [2.1, 1]}
    )
    ax = axes[0]
    ax.fill(*bind.T, color="#eef2f6", ec="#34495e", lw=1)
    sc = ax.scatter(*bind.T, c=lower, cmap="viridis", s=16, zorder=3, vmin=0, vmax=1)
    ax.plot([0, 100, 200], [0, 0, 0], color="#7b5e3b", lw=2, marker="o", ms=3)
    ax.scatter(*bind[psd].T, s=80, facecolors="none", edgecolors="#e67e22", lw=1.3, zorder=4)
    ax.scatter(*bind[list(CLUSTER)].T, marker="s", s=40, color="#c0392b", zorder=5)
    ax.set_ylim(-22, 22)
    ax.set_title("bind pose: colour = weight of lower, ■ cluster, ○ PSD vertices", fontsize=8)
    cb = fig.colorbar(sc, ax=ax, orientation="horizontal", shrink=0.4, aspect=30)
    cb.ax.tick_params(labelsize=7)
    ax = axes[1]
    ref = ideal(rig, 90)
    lbs = evaluate(rig, pose_anim(90), "lbs", [0])[0]
    ax.fill(*ref.T, color="#e6e6e6", ec="#444444", lw=1, label="ideal bend")
    ax.plot(*np.vstack([lbs, lbs[:1]]).T, color="#c0392b", lw=1, ls="--", label="LBS")
    for s in rig["psd_shapes"]:
        if s["pose"] == "bend90":
            pts = np.array(list(s["positions"].values()))
            ax.scatter(
                *pts.T,
                s=80,
                facecolors="none",
                edgecolors="#e67e22",
                lw=1.3,
                zorder=4,
                label="PSD sample",
            )
    pts = np.array(list(rig["cluster_samples"][0]["positions"].values()))
    ax.scatter(*pts.T, marker="s", s=40, color="#c0392b", zorder=5, label="cluster sample")
    ax.plot([0, 100, 100], [0, 0, 100], color="#7b5e3b", lw=2, marker="o", ms=3)
    ax.set_xlim(45, 135)
    ax.set_ylim(-20, 60)
    ax.set_title("bend90: ideal bend, LBS and the samples", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    for ax in axes:
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    save(fig, "fig1_model.png")


def figure_elbow(rig: dict) -> None:
    """Close-ups of the elbow against the ideal bend at 45, 90 and 120 degrees."""
    angles = (45, 90, 120)
    fig, axes = plt.subplots(1, 3, figsize=(9.6, 3.4), layout="constrained")
    for ax, a in zip(axes, angles, strict=True):
        ref = ideal(rig, a)
        ax.fill(*ref.T, color="#e6e6e6", ec="#888888", lw=0.8, label="ideal bend")
        for name in ("lbs", "psd", "ccm"):
            p = evaluate(rig, pose_anim(a), name, [0])[0]
            ax.plot(*np.vstack([p, p[:1]]).T, color=COLORS[name], lw=1.2, label=name.upper())
        c, s = np.cos(np.radians(a)), np.sin(np.radians(a))
        ax.plot([0, 100, 100 + 100 * c], [0, 0, 100 * s], color="#7b5e3b", lw=1, alpha=0.6)
        ax.set_xlim(40, 140)
        ax.set_ylim(-25, 55)
        ax.set_aspect("equal")
        ax.set_title(f"{a}°", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper left")
    save(fig, "fig3_elbow.png")


def figure_curves(rig: dict, series: dict[str, dict[int, dict]], psd1: dict[int, dict]) -> None:
    """Fig. 3 curves: area/bind, mean distance to the ideal and elbow width over
    the angle."""
    fig, axes = plt.subplots(1, 3, figsize=(9.6, 2.9), layout="constrained")
    keys = (
        ("area_bind", "area / bind area"),
        ("mean_d", "mean distance to ideal (band)"),
        ("width", "elbow width (ideal 20)"),
    )
    for ax, (key, title) in zip(axes, keys, strict=True):
        for name, values in [*series.items(), ("psd1", psd1)]:
            angles = [a for a in sorted(values) if a <= CURVE_LAST]
            label = "PSD, one shape" if name == "psd1" else name.upper()
            ls = ":" if name == "psd1" else "-"
            ax.plot(
                angles,
                [values[a][key] for a in angles],
                color=COLORS[name],
                ls=ls,
                lw=1.3,
                label=label if name != "ideal" else "ideal bend",
            )
        for a in (45, 90):
            ax.axvline(a, color="#bbbbbb", lw=0.8, zorder=0)
        ax.axvspan(120, CURVE_LAST, color="#f2f2f2", zorder=-1)
        ax.set_xlim(0, CURVE_LAST)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("rotation of lower (°)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xticks(range(0, CURVE_LAST + 1, 15))
    axes[0].legend(fontsize=7)
    save(fig, "fig3_curves.png")


# -- sections ----------------------------------------------------------------


def section_model(rig: dict) -> None:
    angles = (30, 45, 60, 90, 120, 135, 150)
    rows = []
    for a in angles:
        m = measure(rig, ideal(rig, a), a)
        half = MC.fillet_half_length(a)
        squeeze = (np.radians(a) / 2) / np.tan(np.radians(a) / 2)
        rows.append([f"{a}°", m["area_bind"], half, squeeze, m["width"], rigid_offset(rig, a)])
    header = ["angle", "ideal area / bind", "fillet a", "band squeeze", "elbow width", "rigid off"]
    show("1. the ideal bend", table(header, rows))
    print(
        f"\nsampled positions: CCM {len(rig['cluster_samples'][0]['positions'])}, "
        f"PSD {psd_positions_count(rig)}"
    )


def rbf_weight(angle: float, sample: float = 90.0) -> float:
    """The pose-space weight (docs/method.md 5.3) of a single sample pose at ``sample``
    degrees (rest and the sample; default width: their distance)."""
    sigma = np.radians(sample)

    def phi(r):
        return np.exp(-((r / sigma) ** 2))

    gram = np.array([[1.0, phi(sigma)], [phi(sigma), 1.0]])
    rhs = [phi(np.radians(angle)), phi(np.radians(abs(angle - sample)))]
    return float(np.linalg.solve(gram, rhs)[1])


def section_notes(rig: dict) -> None:
    weights = ", ".join(f"{a}° {fmt(rbf_weight(a))}" for a in (10, 30, 60, 105, 120, 135, 150))
    print(f"\npose-space weight of the bend90 sample (rest + bend90): {weights}")
    s = np.array(rig["cluster_samples"][0]["positions"][str(CLUSTER[1])])
    d = s - bind_points(rig)[CLUSTER[1]]
    print(f"outer cluster vertex's bend90 correction in upper's frame: ({fmt(d[0])}, {fmt(d[1])})")


TENSIONS = (("ccm:tension=0.5", "0.5"), ("ccm", "−0.5"), ("ccm:tension=-1", "−1"))


def section_tension(rig: dict) -> None:
    rows = []
    measured = {spec: sweep(rig, spec, TABLE_ANGLES) for spec, _ in TENSIONS}
    ideal_m = ideal_sweep(rig, TABLE_ANGLES)
    for a in TABLE_ANGLES:
        for spec, q in TENSIONS:
            m = measured[spec][a]
            rows.append(
                [
                    f"{a}°",
                    q,
                    m["area_bind"],
                    m["area_ideal"],
                    m["mean_d"],
                    m["max_d"],
                    m["turn_out"],
                    m["turn_in"],
                    m["reverse"],
                    m["simple"],
                ]
            )
        i = ideal_m[a]
        rows.append([f"{a}°", "ideal", i["area_bind"], 1.0, 0.0, 0.0, i["turn_out"]])
        rows[-1] += [i["turn_in"], i["reverse"], i["simple"]]
    header = ["angle", "q", "area/bind", "area/ideal", "mean d", "max d"]
    header += ["turn out", "turn in", "reverse", "simple"]
    show("2. tension", table(header, rows))
    small = (5, 10, 15, 20, 30)
    rows = [[f"{a}°"] + [sweep(rig, "lbs", small)[a]["area_bind"]] for a in small]
    for spec, _ in TENSIONS:
        m = sweep(rig, spec, small)
        for row, a in zip(rows, small, strict=True):
            row.append(m[a]["area_bind"])
    show(
        "2b. area / bind at small angles",
        table(["angle", "LBS", "q = 0.5", "q = −0.5", "q = −1"], rows),
    )
    firsts = [[q, first_not_simple(rig, spec)] for spec, q in TENSIONS]
    show("2c. first non-simple frame (5° steps)", table(["q", "first not simple"], firsts))


METHODS = ("lbs", "psd", "ccm", "dqs")


def section_methods(rig: dict, psd1_rig: dict) -> dict:
    series = {"ideal": ideal_sweep(rig, range(0, LAST + 1, STEP))}
    for spec in METHODS:
        series[spec] = sweep(rig, spec, list(range(0, LAST + 1, STEP)))
    psd1 = sweep(psd1_rig, "psd", list(range(0, LAST + 1, STEP)))
    for key, title in (("area_bind", "3a. area / bind"), ("area_ideal", "3b. area / ideal")):
        names = [n for n in series if key != "area_ideal" or n != "ideal"]
        rows = [[f"{a}°"] + [series[n][a][key] for n in names] for a in SWEEP_ANGLES]
        show(title, table(["angle", *[n.upper() for n in names]], rows))
    rows = [
        [f"{a}°"]
        + [f"{fmt(series[n][a]['mean_d'])} / {fmt(series[n][a]['max_d'])}" for n in METHODS]
        for a in SWEEP_ANGLES
    ]
    show(
        "3c. distance to ideal, mean (band) / max", table(["angle", *map(str.upper, METHODS)], rows)
    )
    rows = [[f"{a}°"] + [series[n][a]["width"] for n in METHODS] for a in SWEEP_ANGLES]
    show("3d. elbow width (ideal 20)", table(["angle", *map(str.upper, METHODS)], rows))
    firsts = [[n.upper(), first_not_simple(rig, n)] for n in METHODS]
    show("3e. first non-simple frame (5° steps)", table(["method", "first not simple"], firsts))
    return {"series": series, "psd1": psd1}


def section_claims(rig: dict, psd1_rig: dict, series: dict, psd1: dict) -> None:
    past = (90, 105, 120, 135)
    rows = []
    for a in past:
        for name, values in (("LBS", series["lbs"]), ("PSD one shape", psd1)):
            m = values[a]
            rows.append([f"{a}°", name, m["area_bind"], m["mean_d"], m["max_d"], m["width"]])
        m = series["ccm"][a]
        rows.append([f"{a}°", "CCM", m["area_bind"], m["mean_d"], m["max_d"], m["width"]])
    show(
        "4a. past the sample angle (PSD with one shape at bend90, 6 positions)",
        table(["angle", "method", "area/bind", "mean d", "max d", "elbow width"], rows),
    )
    variants = [
        ("CCM (shipped), cluster at bend90", rig, "ccm"),
        ("CCM, cluster at bend90, bend135", ccm_variant(rig, LATE_POSES), "ccm"),
        ("PSD, cluster vertices at bend90", psd_variant(rig, {"bend90": 90.0}, 0), "psd"),
        ("PSD, 6 vertices at bend90", psd1_rig, "psd"),
        ("PSD (shipped), 6 vertices at bend45, bend90", rig, "psd"),
        ("PSD, 6 vertices at bend90, bend135", psd_variant(rig, LATE_POSES, 3), "psd"),
        ("PSD, band at bend90", psd_variant(rig, {"bend90": 90.0}, None), "psd"),
        (
            "PSD, band at bend45, bend90",
            psd_variant(rig, {"bend45": 45.0, "bend90": 90.0}, None),
            "psd",
        ),
        ("PSD, band at bend90, bend135", psd_variant(rig, LATE_POSES, None), "psd"),
    ]
    rows = []
    for name, r, spec in variants:
        m = sweep(r, spec, DATA_ANGLES)
        count = ccm_positions_count(r) if spec == "ccm" else psd_positions_count(r)
        rows.append(
            [name, count] + [f"{fmt(m[a]['mean_d'])} / {fmt(m[a]['max_d'])}" for a in DATA_ANGLES]
        )
    show(
        "4b. sampled positions vs distance to ideal, mean (band) / max "
        "(band: all 38 mixed-weight vertices)",
        table(["method", "positions", *[f"{a}°" for a in DATA_ANGLES]], rows),
    )
    section_area(rig)


LATE_POSES = {"bend90": 90.0, "bend135": 135.0}
"""The paper's second sample: at a larger angle than the first."""
DATA_ANGLES = (30, 45, 60, 75, 90, 105, 120, 135)


def area_rigs(rig: dict) -> list:
    """(name, rig, fillet radius of its ideal) of section 4c: the shipped
    (smoothstep) cylinder and two with linear weights."""
    full = linear_cylinder(rig, (0.0, 200.0), LINEAR_RADIUS)
    return [
        ("shipped: smoothstep over [50, 150], r = 20", rig, MC.FILLET_RADIUS),
        ("linear over [50, 150], r = 20", linear_weight_variant(rig), MC.FILLET_RADIUS),
        ("linear over [0, 200], r = 15 (rig_linear_0_200.json)", full, LINEAR_RADIUS),
    ]


def section_area(rig: dict) -> None:
    """Area at the sample pose (90°) on cylinders with smoothstep and linear
    weights, PSD with 6 and with all band vertices."""
    rows = []
    for name, r, radius in area_rigs(rig):
        r = ccm_variant(r, {"bend90": 90.0}, radius)
        six = shapes_at(r, {"bend90": 90.0}, 3, radius)
        band = shapes_at(r, {"bend90": 90.0}, None, radius)
        p = {
            "lbs": evaluate(r, pose_anim(90), "lbs", [0])[0],
            "psd6": evaluate(six, pose_anim(90), "psd", [0])[0],
            "psd": evaluate(band, pose_anim(90), "psd", [0])[0],
            "ccm": evaluate(r, pose_anim(90), "ccm", [0])[0],
            "ideal": ideal(r, 90, radius),
        }
        bind = area(bind_points(r))
        rows.append([name] + [area(p[k]) / bind for k in ("lbs", "psd6", "psd", "ccm", "ideal")])
    show(
        "4c. outline area / bind area at 90° (PSD: 6 or all band vertices at bend90)",
        table(["rig", "LBS", "PSD, 6", "PSD, band", "CCM", "ideal"], rows),
    )


PARAMS = ("uniform", "centripetal", "chord")
LINEAR_RADIUS = 15.0
"""Fillet radius of the ideal (and of the bend90 sample) on the linear-weight
cylinders of section 5c."""
LINEAR_BANDS = ((0.0, 200.0), (25.0, 175.0))


def linear_path(band: tuple[float, float]) -> Path:
    lo, hi = (MC._num(b) for b in band)
    return INPUTS / f"rig_linear_{lo}_{hi}.json"


def free_ratio(rig: dict, angles, extra: str, radius: float) -> list[dict]:
    """Per angle: mean and max distance of the free vertices to the ideal bend
    of fillet ``radius``, for ``ccm`` and ``ccm:free_parameter=lbs`` (both
    with ``extra`` settings)."""
    b = sweep(rig, "ccm" + extra, angles, radius=radius)
    lb = sweep(rig, "ccm:free_parameter=lbs" + extra, angles, radius=radius)
    return [
        {
            "bind": b[a]["mean_free"],
            "lbs": lb[a]["mean_free"],
            "bind_max": b[a]["max_free"],
            "lbs_max": lb[a]["max_free"],
        }
        for a in angles
    ]


def section_parameterization(rig: dict, linear: dict[tuple[float, float], dict]) -> None:
    rows = []
    measured = {p: sweep(rig, f"ccm:parameterization={p}", TABLE_ANGLES) for p in PARAMS}
    for a in TABLE_ANGLES:
        for p in PARAMS:
            m = measured[p][a]
            rows.append(
                [f"{a}°", p, m["area_bind"], m["mean_d"], m["max_d"], m["turn_out"]]
                + [m["turn_in"], m["reverse"], m["simple"]]
            )
    header = ["angle", "knots", "area/bind", "mean d", "max d", "turn out", "turn in"]
    show("5a. parameterization", table(header + ["reverse", "simple"], rows))
    firsts = [[p, first_not_simple(rig, f"ccm:parameterization={p}")] for p in PARAMS]
    show("5b. first non-simple frame (5° steps)", table(["knots", "first not simple"], firsts))

    angles = (30, 60, 90, 120, 135)
    rows = []
    radius = MC.FILLET_RADIUS
    full, part = linear[(0.0, 200.0)], linear[(25.0, 175.0)]
    cases = (
        ("shipped rig", rig, "", radius),
        ("shipped rig, detail=false", rig, ":detail=false", radius),
        ("linear [50, 150]", linear_weight_variant(rig), "", radius),
        ("linear [25, 175], r = 15", part, "", LINEAR_RADIUS),
        ("linear [0, 200], r = 15", full, "", LINEAR_RADIUS),
        ("linear [0, 200], r = 15, detail=false", full, ":detail=false", LINEAR_RADIUS),
    )
    for name, r, extra, rad in cases:
        for a, m in zip(angles, free_ratio(r, angles, extra, rad), strict=True):
            rows.append([name, f"{a}°", m["bind"], m["lbs"], m["lbs"] / m["bind"]])
            rows[-1] += [m["bind_max"], m["lbs_max"], m["lbs_max"] / m["bind_max"]]
    rest = evaluate(rig, pose_anim(0), "ccm:detail=false", [0])[0]
    moved = np.hypot(*(rest - bind_points(rig))[free_mask(rig)].T)
    print(
        f"\ndetail=false at rest: free vertices moved by mean {fmt(float(moved.mean()))}, "
        f"max {fmt(float(moved.max()))}"
    )
    counts = [int(free_mask(r).sum()) for r in (rig, part, full)]
    print(
        "\nfree vertices: shipped rig {}, linear [25, 175] {}, linear [0, 200] {}".format(*counts)
    )
    show(
        "5c. free_parameter: distance of the free vertices to the ideal, mean and max",
        table(
            ["rig", "angle", "bind", "lbs", "lbs / bind", "max bind", "max lbs", "max lbs / bind"],
            rows,
        ),
    )
    others = (
        ("vertices every 5, r = 20", linear_cylinder(rig, (0.0, 200.0), radius), radius),
        (
            "the shipped stations, r = 15",
            linear_cylinder(rig, (0.0, 200.0), LINEAR_RADIUS, MC.stations()),
            LINEAR_RADIUS,
        ),
    )
    text = []
    for name, r, rad in others:
        m = free_ratio(r, (90, 120), "", rad)
        text.append(f"{name}: {' / '.join(fmt(x['lbs'] / x['bind']) for x in m)}")
    print(f"\nlinear [0, 200], mean lbs / bind at 90° / 120°: {'; '.join(text)}")
    both = (
        ("shipped: smoothstep over [50, 150], r = 20", rig, radius),
        ("linear over [0, 200], every 5, r = 20", others[0][1], radius),
        ("linear over [0, 200], every 5, r = 15", full, LINEAR_RADIUS),
    )
    rows = []
    for name, r, rad in both:
        for extra in ("", ":detail=false"):
            m = free_ratio(r, (90, 120), extra, rad)
            rows.append(
                [name, "false" if extra else "true"]
                + [x["lbs"] / x["bind"] for x in m]
                + [x["lbs_max"] / x["bind_max"] for x in m]
            )
    show(
        "5d. free_parameter: lbs / bind distance ratio by the mean and by the max, both rigs",
        table(["rig", "detail", "mean 90°", "mean 120°", "max 90°", "max 120°"], rows),
    )


# -- 7. the pose-space options ----------------------------------------------------

LIMB_Y = 40.0
"""Limb a hangs from the torso at y = +40 and bends up, limb b at y = -40 and bends down."""
LIMBS = (("a", LIMB_Y, 90.0), ("b", -LIMB_Y, -90.0))


def two_limb_rig(rig: dict) -> dict:
    """Two shipped cylinders hung from one root bone (``torso``, with a rigid
    torso part): limb a at y = +40 sampled at ``a90`` (``a_lower`` +90), limb
    b at y = -40 at ``b90`` (``b_lower`` -90). Each limb has the shipped
    cluster, sampled at its own pose, and PSD shapes naming all 38 band
    vertices there, from the ideal bend."""
    outline = bind_points(rig)
    band = np.nonzero(band_mask(rig))[0].tolist()
    top, bottom = cluster(rig)
    out = {
        "format": "ccm-rig",
        "version": 1,
        "name": "two-limbs",
        "note": (
            "Written by docs/paper.py: two samples/cylinder limbs on one root bone, each "
            "sampled at its own bend (cluster and every band vertex, from ideal_bend)."
        ),
        "bones": [{"name": "torso", "parent": None, "x": 0, "y": 0, "length": 0}],
        "parts": [
            {
                "name": "torso",
                "outline": [[-40, -55], [-40, 55], [0, 55], [0, -55]],
                "weights": [{"torso": 1}] * 4,
            }
        ],
        "poses": {},
        "cluster_samples": [],
        "psd_shapes": [],
    }
    for limb, y, angle in LIMBS:
        upper, lower = f"{limb}_upper", f"{limb}_lower"
        out["bones"] += [
            {"name": upper, "parent": "torso", "x": 0, "y": y, "length": 100},
            {"name": lower, "parent": upper, "x": 100, "y": 0, "length": 100},
        ]
        names = {"upper": upper, "lower": lower}
        out["parts"].append(
            {
                "name": f"arm_{limb}",
                "outline": [[MC._num(px), MC._num(py + y)] for px, py in outline],
                "weights": [
                    {names[b]: v for b, v in w.items()} for w in rig["parts"][0]["weights"]
                ],
                "clusters": [{"name": f"elbow_{limb}", "vertices": [top, bottom]}],
            }
        )
        pose = f"{limb}90"
        out["poses"][pose] = {lower: {"rotation": angle}}
        for field, vertices in (("cluster_samples", [top, bottom]), ("psd_shapes", band)):
            points = MC.ideal_bend(outline[vertices], angle) + [0.0, y]
            positions = {
                str(i): [MC._num(px), MC._num(py)]
                for i, (px, py) in zip(vertices, points, strict=True)
            }
            out[field].append({"pose": pose, "part": f"arm_{limb}", "positions": positions})
    return out


def limbs_anim(a: float, b: float) -> dict:
    """One frame with ``a_lower`` at ``a`` and ``b_lower`` at ``b`` degrees."""
    anim = pose_anim(a)
    anim["tracks"] = {
        "a_lower": {"rotation": [{"t": 0, "value": a}]},
        "b_lower": {"rotation": [{"t": 0, "value": b}]},
    }
    return anim


def sample_weight(rig: dict, spec: str, group: int, pose: str, poses) -> np.ndarray:
    """The weight of sample ``pose`` for group ``group`` (a cluster of CCM, a
    part's shapes of PSD) of ``spec``, at ``poses`` (`Poses`), (F,)."""
    data = RigData.from_rig(formats.parse_rig(rig))
    weights = pipeline.parse_spec(spec).build(data).pose_weights
    scope = weights.scopes[weights.group_scope[group]]
    k = weights.names.index(pose)
    if k not in scope.poses:
        return np.zeros(len(poses))
    column = list(scope.poses).index(k)
    return weights.weights(poses)[weights.group_scope[group]][:, column]


def rotations(rig: dict, **angles) -> Poses:
    """Poses of ``rig`` with bone rotations given as arrays of degrees."""
    data = RigData.from_rig(formats.parse_rig(rig))
    count = len(next(iter(angles.values())))
    poses = Poses.rest(count, data.skeleton.n)
    for bone, values in angles.items():
        poses.rotation[:, data.bone_index[bone]] = values
    return poses


def limb_error(rig: dict, points: np.ndarray, angle: float) -> tuple[float, float]:
    """Mean and max distance of limb a's band vertices to its ideal bend."""
    start = len(rig["parts"][0]["outline"])
    limb = np.array(rig["parts"][1]["outline"], dtype=float)
    mixed = np.array([len(w) == 2 for w in rig["parts"][1]["weights"]])
    ref = MC.ideal_bend(limb - [0.0, LIMB_Y], angle) + [0.0, LIMB_Y]
    d = np.hypot(*(points[start : start + len(limb)] - ref)[mixed].T)
    return float(d.mean()), float(d.max())


SCOPES = ("ccm:pose_space=global", "ccm", "psd:pose_space=global", "psd")


def section_scope(rig: dict, limbs: dict) -> None:
    """7a-b: per_cluster against global on the two-limb rig and the figure."""
    rows = []
    for a, b in ((90, 0), (90, -45), (90, -90), (90, -135), (45, 0), (45, -90), (120, -90)):
        row = [f"{a}°", f"{b}°"]
        for spec in SCOPES:
            group = 0  # limb a's cluster (CCM) or shapes (PSD)
            c = sample_weight(limbs, spec, group, "a90", rotations(limbs, a_lower=[a], b_lower=[b]))
            p = evaluate(limbs, limbs_anim(a, b), spec, [0])[0]
            mean, worst = limb_error(limbs, p, a)
            row.append(f"{fmt(float(c[0]))}: {fmt(mean)} / {fmt(worst)}")
        rows.append(row)
    show(
        "7a. two limbs: limb a's weight of its sample a90, and its distance to the ideal "
        "(band mean / max)",
        table(["a", "b", *SCOPES], rows),
    )
    figure = json.loads((ROOT / "samples" / "figure" / "rig.json").read_text(encoding="utf-8"))
    anim = json.loads((ROOT / "samples" / "figure" / "anim.json").read_text(encoding="utf-8"))
    frames = [12, 30, 36, 42, 48, 60]
    parts = [p["name"] for p in figure["parts"]]
    start = sum(len(p["outline"]) for p in figure["parts"][: parts.index("r_arm")])
    groups = [p["name"] for p in figure["parts"] if p.get("clusters")]
    data = RigData.from_rig(formats.parse_rig(figure))
    poses = pipeline.Animator(data, formats.parse_anim(anim, rig=formats.parse_rig(figure)))
    poses = poses.poses(np.array(frames))
    rows = []
    for spec in ("ccm:pose_space=global", "ccm"):
        c = sample_weight(figure, spec, groups.index("r_arm"), "r_elbow90", poses)
        p = evaluate(figure, anim, spec, frames)
        width = np.hypot(*(p[:, start + 7] - p[:, start + 29]).T)
        rows.append([spec, "weight"] + [float(x) for x in c])
        rows.append([spec, "width"] + [float(x) for x in width])
    r_forearm = [float(x) for x in poses.rotation[:, data.bone_index["r_forearm"]]]
    rows.append(["", "r_forearm"] + [f"{fmt(x)}°" for x in r_forearm])
    show(
        "7b. figure sample: the right elbow's weight of r_elbow90 and cluster width "
        "(sample 9.5, LBS at 90° 6.7)",
        table(["spec", "", *[f"frame {f}" for f in frames]], rows),
    )


INTERP_ANGLES = (30, 45, 60, 75, 90, 105, 120, 135, 150)


def section_interpolation(rig: dict) -> dict:
    """7c: Gaussian against linear with samples at 90 and 135 degrees."""
    two_ccm = ccm_variant(rig, LATE_POSES)
    two_psd = psd_variant(rig, LATE_POSES, None)
    poses = rotations(rig, lower=np.array(INTERP_ANGLES, dtype=float))
    rows = []
    weights = {}
    for interpolation in ("gaussian", "linear"):
        spec = f"ccm:interpolation={interpolation}"
        weights[interpolation] = [
            sample_weight(two_ccm, spec, 0, pose, poses) for pose in ("bend90", "bend135")
        ]
    for i, a in enumerate(INTERP_ANGLES):
        rows.append([f"{a}°"] + [weights[n][k][i] for n in ("gaussian", "linear") for k in (0, 1)])
    show(
        "7c. weights of the samples at 90° and 135° (CCM's cluster; PSD's are the same)",
        table(["angle", "gaussian c90", "gaussian c135", "linear c90", "linear c135"], rows),
    )
    cases = (
        ("CCM, bend90", rig, "ccm"),
        ("CCM, bend90, bend135", two_ccm, "ccm"),
        ("PSD, band at bend90, bend135", two_psd, "psd"),
    )
    rows, curves = [], {}
    for name, r, method in cases:
        for interpolation in ("gaussian", "linear"):
            spec = f"{method}:interpolation={interpolation}"
            m = sweep(r, spec, list(range(0, LAST + 1, STEP)))
            curves[(name, interpolation)] = m
            rows.append(
                [name, interpolation]
                + [f"{fmt(m[a]['mean_d'])} / {fmt(m[a]['max_d'])}" for a in INTERP_ANGLES]
            )
    show(
        "7d. distance to the ideal (band mean / max), gaussian and linear",
        table(["samples", "interpolation", *[f"{a}°" for a in INTERP_ANGLES]], rows),
    )
    fine = np.arange(0.0, 150.5, 1.0)
    dense = rotations(rig, lower=fine)
    fine_weights = {
        n: [sample_weight(two_ccm, f"ccm:interpolation={n}", 0, p, dense) for p in LATE_POSES]
        for n in ("gaussian", "linear")
    }
    return {"curves": curves, "weights": (fine, fine_weights)}


def figure_interpolation(result: dict) -> None:
    """Sample weights over the angle, and CCM's and PSD's distance to the ideal,
    for the Gaussian and the linear interpolation (samples at 90° and 135°)."""
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.1), layout="constrained")
    fine, weights = result["weights"]
    ax = axes[0]
    for n, ls in (("gaussian", "--"), ("linear", "-")):
        for (pose, angle), color in zip(LATE_POSES.items(), ("#2471a3", "#c0392b"), strict=True):
            c = weights[n][list(LATE_POSES).index(pose)]
            ax.plot(fine, c, color=color, ls=ls, lw=1.3, label=f"{n}: sample at {angle:.0f}°")
    ax.axhline(0, color="#999999", lw=0.8)
    ax.set_title("weight of each sample", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[1]
    styles = {
        ("CCM, bend90, bend135", "gaussian"): ("#2471a3", "--"),
        ("CCM, bend90, bend135", "linear"): ("#2471a3", "-"),
        ("PSD, band at bend90, bend135", "gaussian"): ("#e67e22", "--"),
        ("PSD, band at bend90, bend135", "linear"): ("#e67e22", "-"),
    }
    for key, (color, ls) in styles.items():
        m = result["curves"][key]
        angles = [a for a in sorted(m) if a <= CURVE_LAST]
        label = f"{key[0].split(',')[0]}, {key[1]}"
        ax.plot(angles, [m[a]["mean_d"] for a in angles], color=color, ls=ls, lw=1.3, label=label)
    ax.set_title("mean distance to the ideal (band)", fontsize=9)
    ax.legend(fontsize=7)
    for ax, last in zip(axes, (150, CURVE_LAST), strict=True):
        for a in LATE_POSES.values():
            ax.axvline(a, color="#bbbbbb", lw=0.8, zorder=0)
        ax.set_xlim(0, last)
        ax.set_xlabel("rotation of lower (°)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xticks(range(0, last + 1, 15))
    save(fig, "fig7_interpolation.png")


CLUSTER_TENSIONS = (-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0)
FOLD_LAST = 175


def with_cluster_tension(rig: dict, q: float) -> dict:
    out = copy.deepcopy(rig)
    out["parts"][0]["clusters"][0]["tension"] = q
    return out


def section_cluster_tension(rig: dict) -> None:
    """7e: the cluster's own tension against the first fold of the shipped cylinder."""
    rows = []
    for q in CLUSTER_TENSIONS:
        r = with_cluster_tension(rig, q)
        m = sweep(r, "ccm", (30, 90, 120, 135))
        rows.append(
            [
                fmt(q) + (" (the method's)" if q == -0.5 else ""),
                first_not_simple(r, "ccm", FOLD_LAST),
            ]
            + [f"{fmt(m[a]['mean_d'])} / {fmt(m[a]['max_d'])}" for a in (30, 90, 120, 135)]
        )
    for spec in ("ccm:tension=0", "ccm:tension=0.5"):
        m = sweep(rig, spec, (30, 90, 120, 135))
        rows.append(
            [f"{spec} (every fixed vertex)", first_not_simple(rig, spec, FOLD_LAST)]
            + [f"{fmt(m[a]['mean_d'])} / {fmt(m[a]['max_d'])}" for a in (30, 90, 120, 135)]
        )
    show(
        "7e. cluster tension (the method's q = −0.5 elsewhere): first non-simple angle "
        f"(5° steps to {FOLD_LAST}°) and distance to the ideal, band mean / max",
        table(["cluster q", "first fold", "30°", "90°", "120°", "135°"], rows),
    )


def figure_cluster_tension(rig: dict) -> None:
    """The elbow at 140° and 155° with the cluster's tension -0.5 (the
    method's) and 0: whole (left) and around the inner cluster vertex (right),
    where the outline folds."""
    angles = (140, 155)
    fig, axes = plt.subplots(2, 2, figsize=(9.6, 6.4), layout="constrained")
    for row, a in zip(axes, angles, strict=True):
        outlines = {}
        for q in (-0.5, 0.0):
            outlines[q] = evaluate(with_cluster_tension(rig, q), pose_anim(a), "ccm", [0])[0]
        inner = outlines[-0.5][CLUSTER[0]]
        for ax, zoom in zip(row, (False, True), strict=True):
            for q, color in ((-0.5, "#2471a3"), (0.0, "#c0392b")):
                p = outlines[q]
                simple = shapely.is_simple(shapely.linearrings(p))
                label = f"cluster q = {fmt(q)}" + ("" if simple else " (not simple)")
                ax.plot(
                    *np.vstack([p, p[:1]]).T, color=color, lw=1.2, marker=".", ms=3, label=label
                )
                ax.scatter(*p[list(CLUSTER)].T, marker="s", s=24, color=color, zorder=4)
            c, s_ = np.cos(np.radians(a)), np.sin(np.radians(a))
            ax.plot([0, 100, 100 + 100 * c], [0, 0, 100 * s_], color="#7b5e3b", lw=1, alpha=0.6)
            if zoom:
                ax.set_xlim(inner[0] - 9, inner[0] + 6)
                ax.set_ylim(inner[1] - 5, inner[1] + 5)
                ax.set_title(f"{a}°, around the inner cluster vertex", fontsize=9)
            else:
                ax.set_xlim(40, 120)
                ax.set_ylim(-20, 45)
                ax.set_title(f"{a}°", fontsize=9)
                ax.legend(fontsize=7, loc="upper left")
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
    save(fig, "fig7_cluster_tension.png")


def crosscheck(rig: dict, series: dict, tmp: Path) -> None:
    """The area ratios and simplicity measured here equal ``ccm compare``'s metrics.csv."""
    out = compare(
        RIG, INPUTS / "sweep.anim.json", ",".join(METHODS), tmp / "sweep", "--format", "csv"
    )
    worst = 0.0
    with open(out / "metrics.csv", newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            m = series[row["method"]][int(row["frame"]) * STEP]
            worst = max(worst, abs(float(row["area_ratio"]) - m["area_bind"]))
            if (row["simple"] == "true") != m["simple"]:
                raise SystemExit(f"simple differs from metrics.csv: {row}")
    if worst > 1e-9:
        raise SystemExit(f"area ratio differs from metrics.csv by {worst}")
    print(
        f"\ncross-check with ccm compare metrics.csv: area ratio within {worst:.1e}, simple equal"
    )


def main() -> int:
    rig = base_rig()
    psd1_rig = copy.deepcopy(rig)
    psd1_rig["psd_shapes"] = [s for s in rig["psd_shapes"] if s["pose"] == "bend90"]
    psd1_rig["name"] = "cylinder-psd-one-shape"
    psd1_rig["note"] = (
        "Written by docs/paper.py: samples/cylinder/rig.json with its PSD shape at "
        "bend90 only (6 positions)."
    )
    write_json(INPUTS / "sweep.anim.json", sweep_anim())
    for a in (30, 45, 90, 120, 135):
        write_json(INPUTS / f"pose_{a:03d}.anim.json", pose_anim(a))
    write_json(INPUTS / "rig_psd_one_shape.json", psd1_rig)
    linear = {band: linear_cylinder(rig, band, LINEAR_RADIUS) for band in LINEAR_BANDS}
    for band, linear_rig in linear.items():
        write_json(linear_path(band), linear_rig)
    psd1_path = INPUTS / "rig_psd_one_shape.json"

    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        tension = "ccm:tension=0.5,ccm,ccm:tension=-1"
        for a in (30, 90):
            compare_image(RIG, a, tension, f"fig2_{a}", tmp)
        for a in (45, 90, 135):
            compare_image(RIG, a, "lbs,psd,ccm,dqs", f"fig3_{a}", tmp)
        compare_image(psd1_path, 120, "lbs,psd,ccm", "fig4_psd_one_shape_120", tmp)
        figure_model(rig)
        figure_elbow(rig)
        section_model(rig)
        section_notes(rig)
        section_tension(rig)
        result = section_methods(rig, psd1_rig)
        figure_curves(rig, result["series"], result["psd1"])
        crosscheck(rig, result["series"], tmp)
        section_claims(rig, psd1_rig, result["series"], result["psd1"])
        section_parameterization(rig, linear)
        limbs = two_limb_rig(rig)
        write_json(INPUTS / "rig_two_limbs.json", limbs)
        write_json(INPUTS / "two_limbs_090_090.anim.json", limbs_anim(90, -90))
        compare_limbs(tmp)
        section_scope(rig, limbs)
        figure_interpolation(section_interpolation(rig))
        section_cluster_tension(rig)
        figure_cluster_tension(rig)
    return 0


def compare_limbs(tmp: Path) -> None:
    """Fig. 7a: the two-limb rig with both limbs bent, both scopes."""
    rig, anim = INPUTS / "rig_two_limbs.json", INPUTS / "two_limbs_090_090.anim.json"
    methods = ",".join(SCOPES)
    out = compare(rig, anim, methods, tmp / "limbs", "--size", str(SIZE), "--format", "png")
    shutil.copyfile(out / "compare" / "frame_00000.png", IMAGES / "fig7_two_limbs.png")
    print(
        f"image fig7_two_limbs.png: ccm compare {_rel(rig)} {_rel(anim)} --methods {methods} "
        f"-o OUT --size {SIZE} --format png"
    )


if __name__ == "__main__":
    sys.exit(main())
