"""docs/images/export.png: frames of `ccm export` files as three.js plays them.

For each rig: export it with ``--method ccm`` and with ``--method lbs``, play
both .glb files in three.js under node (tests/gltf_node.mjs: GLTFLoader,
AnimationMixer, SkinnedMesh.getVertexPosition), and draw one frame from the
vertices three.js returns — the CCM file's triangles filled, the LBS file's
outline dashed — with ccm deform's own CCM outline on top.

    CCM_NPM_PREFIX=DIR .venv/bin/python docs/export_figure.py

DIR holds node_modules/three and node_modules/gltf-validator (as .ci/run
installs them). The gBot panel needs the real engine files in
../shared/realdata (it is left out when they are absent).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CCM = [sys.executable, "-m", "ccm_cli.cli"]
NODE_SCRIPT = ROOT / "tests" / "gltf_node.mjs"
GBOT = ROOT.parent / "shared" / "realdata" / "godot-gbot" / "player.tscn"


def ccm(*args) -> str:
    result = subprocess.run(
        [*CCM, *map(str, args)], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return result.stderr


def three(path: Path) -> np.ndarray:
    out = subprocess.run(
        ["node", str(NODE_SCRIPT), "evaluate", str(path)], capture_output=True, check=True
    ).stdout
    return np.array(json.loads(out)["positions"])[..., :2]


def deform(rig, anim, work: Path) -> np.ndarray:
    ccm("deform", rig, anim, "--method", "ccm", "--format", "csv", "-o", work / "deform")
    files = sorted((work / "deform" / "ccm").glob("frame_*.csv"))
    return np.array([np.loadtxt(f, delimiter=",", skiprows=1, usecols=(2, 3)) for f in files])


def panel(ax, rig_path, anim_path, frame: int, title: str, work: Path) -> str:
    rig = json.loads(Path(rig_path).read_text())
    ccm_glb, lbs_glb = work / "ccm.glb", work / "lbs.glb"
    report = ccm("export", rig_path, anim_path, "--method", "ccm", "-o", ccm_glb)
    ccm("export", rig_path, anim_path, "--method", "lbs", "-o", lbs_glb)
    played, plain = three(ccm_glb)[frame], three(lbs_glb)[frame]
    expected = deform(rig_path, anim_path, work)[frame]
    doc = _glb_json(ccm_glb)
    start = 0
    colours = plt.cm.tab10.colors
    for k, (part, prim) in enumerate(
        zip(rig["parts"], doc["meshes"][0]["primitives"], strict=True)
    ):
        n = len(part["outline"]) + len(part.get("interior", []))
        tris = _indices(ccm_glb, doc, prim["indices"]).reshape(-1, 3)
        sl = slice(start, start + n)
        faces = PolyCollection(
            played[sl][tris], facecolors=(*colours[k % 10], 0.35),
            edgecolors=(0, 0, 0, 0.2), linewidths=0.3,
        )  # fmt: skip
        ax.add_collection(faces)
        ring = list(range(start, start + len(part["outline"]))) + [start]
        ax.plot(*plain[ring].T, ls="--", lw=0.9, color="0.45")
        ax.plot(*expected[ring].T, lw=0.9, color="k")
        start += n
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)
    error = np.abs(played - expected).max()
    return f"{title}: {report.strip()}; three.js vs ccm deform: {error:.3g}"


def _glb_json(path: Path) -> dict:
    raw = path.read_bytes()
    size = int.from_bytes(raw[12:16], "little")
    return json.loads(raw[20 : 20 + size])


def _indices(path: Path, doc: dict, index: int) -> np.ndarray:
    raw = path.read_bytes()
    size = int.from_bytes(raw[12:16], "little")
    blob = raw[28 + size :]
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5123: "<u2", 5125: "<u4"}[acc["componentType"]]
    return np.frombuffer(blob, dtype=dtype, count=acc["count"], offset=view["byteOffset"])


def main() -> None:
    if not os.environ.get("CCM_NPM_PREFIX"):
        sys.exit("set CCM_NPM_PREFIX to a folder with node_modules/three (see .ci/run)")
    plt.rcParams.update({"font.family": "DejaVu Sans", "svg.hashsalt": "ccm"})
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        jobs = [
            (
                ROOT / "samples" / "cylinder" / "rig.json",
                ROOT / "samples" / "cylinder" / "anim.json",
                36,
                "cylinder, frame 36 (elbow at 90°)",
            )
        ]
        if GBOT.exists():
            ccm("import", GBOT, "-o", work / "gbot")
            jobs.append(
                (
                    work / "gbot" / "player.rig.json",
                    work / "gbot" / "player.run.anim.json",
                    9,
                    "Godot gBot, run, frame 9",
                )
            )
        fig, axes = plt.subplots(1, len(jobs), figsize=(4.2 * len(jobs), 4.2), dpi=110)
        axes = np.atleast_1d(axes)
        for ax, (rig, anim, frame, title) in zip(axes, jobs, strict=True):
            sub = work / title.split(",")[0].replace(" ", "_")
            sub.mkdir()
            print(panel(ax, rig, anim, frame, title, sub))
        fig.suptitle(
            "ccm export --method ccm, played by three.js (filled); ccm deform's CCM outline "
            "(black); the LBS export (dashed)",
            fontsize=8.5,
        )
        fig.tight_layout()
        out = ROOT / "docs" / "images" / "export.png"
        fig.savefig(out, metadata={"Software": None})
        print(out)


if __name__ == "__main__":
    main()
