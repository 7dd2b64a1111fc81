"""Measure `ccm suggest` (SPEC §3.2) against hand-made clusters and against LBS
and DQS: the numbers and the picture of ``docs/suggest.md``::

    .venv/bin/python docs/suggest.py

Every rig is suggested by the command itself (``ccm suggest``, ``ccm import
--suggest``) and every position and metric comes from ``ccm compare --methods
lbs,ccm,dqs --format csv`` (the vertex CSVs and ``metrics.csv``), so the page
measures what a user runs.

- The shipped cylinder and figure, with their clusters, poses and samples
  removed (``docs/suggest/*_bare.rig.json``) and then suggested
  (``*_suggested.rig.json``), against the shipped hand-made rigs: the largest
  vertex distance to the ideal bend at 30, 60, 90 and 120 degrees. The ideal is
  ``ideal_bend`` of ``samples/make_cylinder.py``, through ``docs/paper.py``
  (fillet radius 20 on the cylinder; on the figure each limb's own radius in
  its own frame, as ``samples/make_figure.py`` makes its samples).
- The imported glTF SimpleSkin and Godot gBot (``/work/shared/realdata``),
  suggested on import and, for the gBot walk, also with ``--anim``: the
  worst area ratio and the frames whose outlines are simple, over the
  animation. Imported files stay in a temporary folder.

Deterministic: the same code gives the same tables and the same image bytes.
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

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))

import paper  # noqa: E402  (docs/paper.py: the ideal bend and its measures)

from ccm_cli import formats  # noqa: E402

INPUTS = ROOT / "docs" / "suggest"
IMAGES = ROOT / "docs" / "images"
REALDATA = ROOT.parent / "shared" / "realdata"
SIMPLESKIN = REALDATA / "gltf-simpleskin" / "SimpleSkin.gltf"
GBOT = REALDATA / "godot-gbot" / "player.tscn"
ANGLES = (30, 60, 90, 120)
METHODS = "lbs,ccm,dqs"
TARGET = 1.3  # suggested CCM at least this much closer to the ideal than LBS at 90 and 120
IMAGE_FRAME = 24  # SimpleSkin at t = 1 s: joint1 at +90 degrees


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MF = _load("make_figure", ROOT / "samples" / "make_figure.py")


# -- running ccm ------------------------------------------------------------------


def ccm(*args: str) -> str:
    """Run ``ccm`` from the repository root; its stdout and stderr."""
    done = subprocess.run(
        paper.ccm_command() + [str(a) for a in args],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    )
    return done.stdout + done.stderr


def rel(path: Path) -> str:
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def compare(rig: Path, anim: Path, out: Path, *extra: str) -> Path:
    ccm("compare", rel(rig), rel(anim), "--methods", METHODS, "-o", out, "--format", "csv", *extra)
    return out


def positions(out: Path, method: str, frame: int) -> np.ndarray:
    """One frame's vertex CSV as (n, 2), in CSV order."""
    with open(out / method / f"frame_{frame:05d}.csv", newline="") as fh:
        return np.array([[float(r["x"]), float(r["y"])] for r in csv.DictReader(fh)])


def metrics(out: Path) -> dict:
    """method -> (area ratio per frame, simple per frame) from ``metrics.csv``."""
    rows: dict = {}
    with open(out / "metrics.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            area, simple = rows.setdefault(r["method"], ([], []))
            area.append(float(r["area_ratio"]))
            simple.append(r["simple"] == "true")
    return {m: (np.array(a), np.array(s)) for m, (a, s) in rows.items()}


# -- inputs ----------------------------------------------------------------------


def bare(rig: dict, what: str) -> dict:
    """``rig`` without clusters, poses, cluster samples or PSD shapes."""
    out = copy.deepcopy(rig)
    for part in out["parts"]:
        part.pop("clusters", None)
    for key in ("poses", "cluster_samples", "psd_shapes"):
        out.pop(key, None)
    out["note"] = (
        f"Written by docs/suggest.py: {what} without its clusters, poses, cluster "
        "samples and PSD shapes, for ccm suggest."
    )
    return out


def figure_anim() -> dict:
    """Frame 0 at rest, then each limb in turn bent outward (its sample's
    direction) by 30, 60, 90 and 120 degrees at frames 1-4, 5-8, ...: a key on
    every frame at 1 fps, so each frame is exact."""
    frames = 1 + len(MF.LIMBS) * len(ANGLES)
    tracks = {}
    for k, (part, _upper, lower, _shape, _side) in enumerate(MF.LIMBS):
        sign = 1 if part.startswith("l_") else -1
        values = [0] * frames
        for i, a in enumerate(ANGLES):
            values[1 + k * len(ANGLES) + i] = sign * a
        tracks[lower] = {"rotation": [{"t": t, "value": v} for t, v in enumerate(values)]}
    return {"format": "ccm-anim", "version": 1, "fps": 1, "duration": frames - 1, "tracks": tracks}


def suggested(bare_path: Path, out_path: Path) -> str:
    out_path.unlink(missing_ok=True)
    return ccm("suggest", rel(bare_path), "-o", rel(out_path))


# -- the ideal bend ------------------------------------------------------------------


def cylinder_distances(out: Path, rig: dict) -> dict:
    """method -> angle -> largest vertex distance to the ideal bend."""
    result = {}
    for method in METHODS.split(","):
        result[method] = {}
        for i, a in enumerate(ANGLES):
            d = np.hypot(*(positions(out, method, i + 1) - paper.ideal(rig, a)).T)
            result[method][a] = float(d.max())
    return result


def figure_distances(out: Path, rig: dict) -> dict:
    """method -> limb -> angle -> largest distance to the ideal over the limb's vertices."""
    names = [p["name"] for p in rig["parts"]]
    starts = np.cumsum([0] + [len(p["outline"]) for p in rig["parts"]])
    limbs = {limb[0]: limb for limb in MF._limbs()}
    result = {}
    for method in METHODS.split(","):
        result[method] = {}
        for k, (part, *_rest) in enumerate(MF.LIMBS):
            _, _, _, shape, bind, _, _, frame = limbs[part]
            i = names.index(part)
            sign = 1 if part.startswith("l_") else -1
            local = MF._unapply(frame, bind)
            row = {}
            for j, a in enumerate(ANGLES):
                bent = paper.MC.ideal_bend(
                    local, sign * a, joint_x=shape["upper_length"], radius=shape["radius"]
                )
                got = positions(out, method, 1 + k * len(ANGLES) + j)[starts[i] : starts[i + 1]]
                row[a] = float(np.hypot(*(got - MF._apply(frame, bent)).T).max())
            result[method][part] = row
    return result


# -- output -------------------------------------------------------------------------


def distance_table(rows: list[tuple[str, dict]]) -> str:
    header = ["rig, method", *(f"{a}°" for a in ANGLES), "LBS / this at 90°", "at 120°"]
    lbs = rows[0][1]
    body = []
    for label, d in rows:
        body.append(
            [label, *(d[a] for a in ANGLES), lbs[90] / d[90], lbs[120] / d[120]]  # ratios
        )
    return paper.table(header, body)


def area_table(runs: list[tuple[str, dict]]) -> str:
    header = ["rig", "method", "worst area ratio", "mean area ratio", "simple frames"]
    body = []
    for label, m in runs:
        for method in METHODS.split(","):
            area, simple = m[method]
            body.append([label, method, area.min(), area.mean(), f"{simple.sum()}/{len(simple)}"])
    return paper.table(header, body)


def simple_where_lbs(m: dict) -> str:
    lbs, ccm_ = m["lbs"][1], m["ccm"][1]
    bad = np.nonzero(lbs & ~ccm_)[0]
    return "yes" if not len(bad) else f"no (frames {', '.join(map(str, bad))})"


def check(name: str, ok: bool, text: str) -> None:
    print(f"- {name}: {'met' if ok else 'MISSED'} ({text})")


# -- the experiments -------------------------------------------------------------------


def shipped(tmp: Path) -> None:
    INPUTS.mkdir(parents=True, exist_ok=True)
    sweep = INPUTS / "sweep.anim.json"
    paper.write_json(sweep, paper.sweep_anim(step=30, last=ANGLES[-1]))
    walk = INPUTS / "figure_bends.anim.json"
    paper.write_json(walk, figure_anim())

    cyl = paper.base_rig()
    cyl_bare, cyl_sugg = INPUTS / "cylinder_bare.rig.json", INPUTS / "cylinder_suggested.rig.json"
    paper.write_json(cyl_bare, bare(cyl, "samples/cylinder/rig.json"))
    print(
        "```\n$ ccm suggest "
        + f"{rel(cyl_bare)} -o {rel(cyl_sugg)}\n{suggested(cyl_bare, cyl_sugg)}```"
    )
    hand = cylinder_distances(compare(paper.RIG, sweep, tmp / "cyl_hand"), cyl)
    sugg = cylinder_distances(compare(cyl_sugg, sweep, tmp / "cyl_sugg"), cyl)
    rows = [
        ("cylinder, LBS", hand["lbs"]),
        ("cylinder, DQS", hand["dqs"]),
        ("cylinder, CCM hand-made", hand["ccm"]),
        ("cylinder, CCM suggested", sugg["ccm"]),
    ]
    assert sugg["lbs"] == hand["lbs"] and sugg["dqs"] == hand["dqs"]

    fig = json.loads((ROOT / "samples" / "figure" / "rig.json").read_text())
    fig_bare, fig_sugg = INPUTS / "figure_bare.rig.json", INPUTS / "figure_suggested.rig.json"
    paper.write_json(fig_bare, bare(fig, "samples/figure/rig.json"))
    print(
        "```\n$ ccm suggest "
        + f"{rel(fig_bare)} -o {rel(fig_sugg)}\n{suggested(fig_bare, fig_sugg)}```"
    )
    figure = ROOT / "samples" / "figure" / "rig.json"
    fhand = figure_distances(compare(figure, walk, tmp / "fig_hand"), fig)
    fsugg = figure_distances(compare(fig_sugg, walk, tmp / "fig_sugg"), fig)
    for part in ("l_arm", "l_leg"):  # the r_ limbs mirror them to rounding
        rows += [
            (f"figure {part}, LBS", fhand["lbs"][part]),
            (f"figure {part}, DQS", fhand["dqs"][part]),
            (f"figure {part}, CCM hand-made", fhand["ccm"][part]),
            (f"figure {part}, CCM suggested", fsugg["ccm"][part]),
        ]
    mirror = max(
        abs(fsugg["ccm"][f"l_{limb}"][a] - fsugg["ccm"][f"r_{limb}"][a])
        for limb in ("arm", "leg")
        for a in ANGLES
    )
    print("\n### Distance to the ideal bend (largest over the vertices)\n")
    print(distance_table(rows[:4]))
    print()
    print(distance_table(rows[4:8]))
    print()
    print(distance_table(rows[8:]))
    print(f"\n(r_arm and r_leg: within {mirror:.1e} of l_arm and l_leg for suggested CCM.)\n")
    for label, lbs, d in (
        ("cylinder", hand["lbs"], sugg["ccm"]),
        *((f"figure {p}", fhand["lbs"][p], fsugg["ccm"][p]) for p in ("l_arm", "l_leg")),
    ):
        r90, r120 = lbs[90] / d[90], lbs[120] / d[120]
        check(label, min(r90, r120) >= TARGET, f"{r90:.2f}x at 90°, {r120:.2f}x at 120°")


def part_metrics(out: Path, rig: Path, frames: int) -> dict:
    """method -> part -> (area ratio per frame, simple per frame), from the
    vertex CSVs: ``metrics.csv`` sums the area over the parts, and on gBot the
    rigid head and body hide what happens at the joints."""
    model = formats.load_rig(rig)
    sizes = [len(p.outline) + len(p.interior) for p in model.parts]
    starts = np.cumsum([0, *sizes])
    result = {}
    for method in METHODS.split(","):
        per = {p.name: ([], []) for p in model.parts}
        for f in range(frames):
            points = positions(out, method, f)
            for k, part in enumerate(model.parts):
                ring = points[starts[k] : starts[k] + len(part.outline)]
                per[part.name][0].append(paper.area(ring))
                per[part.name][1].append(bool(shapely.is_simple(shapely.linearrings(ring))))
        result[method] = {
            name: (np.array(a) / a[0], np.array(simple)) for name, (a, simple) in per.items()
        }
    return result


def shown(text: str, tmp: Path) -> str:
    """Command output with the temporary folder written as DIR."""
    return text.replace(str(tmp), "DIR").strip()


def imported(tmp: Path) -> None:
    if not (SIMPLESKIN.exists() and GBOT.exists()):
        print(f"\n(real data not found under {REALDATA}; imported rigs not measured)")
        return
    runs, parts = [], []
    for label, source, stem, anim_name in (
        ("SimpleSkin", SIMPLESKIN, "SimpleSkin", "animation0"),
        ("gBot", GBOT, "player", "walk"),
    ):
        plain, sugg = tmp / "plain", tmp / "suggested"
        print(f"\n```\n$ ccm import {rel(source)} -o DIR/plain")
        print(shown(ccm("import", source, "-o", plain), tmp))
        print(f"$ ccm import {rel(source)} -o DIR/suggested --suggest")
        print(shown(ccm("import", source, "-o", sugg, "--suggest"), tmp))
        anim = plain / f"{stem}.{anim_name}.anim.json"
        rigs = [
            ("as imported", plain / f"{stem}.rig.json"),
            ("suggested", sugg / f"{stem}.rig.json"),
        ]
        if label == "gBot":
            by_anim = tmp / "player_walk.rig.json"
            walk = shown(str(anim), tmp)
            print(f"$ ccm suggest DIR/plain/{stem}.rig.json --anim {walk} -o DIR/{by_anim.name}")
            print(shown(ccm("suggest", rigs[0][1], "--anim", anim, "-o", by_anim), tmp))
            rigs.append(("suggested --anim walk", by_anim))
        print("```")
        for k, (what, rig) in enumerate(rigs):
            out = compare(rig, anim, tmp / f"{stem}_{k}")
            m = metrics(out)
            runs.append((f"{label}, {what}", m))
            if label == "gBot":
                parts.append((what, part_metrics(out, rig, len(m["lbs"][0]))))
        if label == "SimpleSkin":
            image(rigs[1][1], anim, tmp)
        shutil.rmtree(plain)
        shutil.rmtree(sugg)
    print("\n### Area and simplicity over the animation (`metrics.csv`)\n")
    print(area_table(runs))
    print("\n### gBot walk, part by part (from the vertex CSVs)\n")
    header = [
        "part",
        "rig",
        *(f"{m} worst area" for m in METHODS.split(",")),
        "simple frames lbs / ccm / dqs",
    ]
    body = []
    for name in ("RightArm", "LeftArm", "RightLeg", "Body", "LeftLeg"):
        for what, per in parts:
            areas = [per[m][name][0].min() for m in METHODS.split(",")]
            simple = " / ".join(str(int(per[m][name][1].sum())) for m in METHODS.split(","))
            body.append([name, what, *areas, simple])
    print(paper.table(header, body))
    print()
    for label, m in runs:
        if label.startswith("SimpleSkin, suggested"):
            ccm_, lbs = m["ccm"][0].min(), m["lbs"][0].min()
            where = simple_where_lbs(m)
            check(
                label,
                ccm_ >= lbs and where == "yes",
                f"worst area {ccm_:.4f} against LBS {lbs:.4f}; simple wherever LBS is: {where}",
            )


def image(rig: Path, anim: Path, tmp: Path) -> None:
    out = tmp / "image"
    frames = f"{IMAGE_FRAME}:{IMAGE_FRAME + 1}"
    ccm("compare", rig, anim, "--methods", "lbs,ccm", "-o", out, "--frames", frames,
        "--size", "360", "--format", "png")  # fmt: skip
    target = IMAGES / "suggest_simpleskin.png"
    shutil.copyfile(out / "compare" / f"frame_{IMAGE_FRAME:05d}.png", target)
    print(
        f"\nimage {rel(target)}: ccm compare SUGGESTED.rig.json SimpleSkin.animation0.anim.json "
        f"--methods lbs,ccm --frames {frames} --size 360 --format png"
    )


def main() -> int:
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        shipped(tmp)
        imported(tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
