"""`ccm export`: a method's frames as a glTF 2.0 skin with morph targets.

What is checked, and against what:

- the arithmetic (`ccm_cli.exporters.bake`): four influences, rest-space
  corrections whose skinning gives the method's positions, the SVD basis and
  ``--targets auto``;
- the file read back three ways, none of them the exporter's own code:
  the Khronos glTF-Validator (no errors); three.js under node (GLTFLoader,
  AnimationMixer, SkinnedMesh.getVertexPosition: the morph targets at their
  animated influences, then the bones) against ``ccm deform --format csv``;
  and ccm's own importer: ``ccm import OUT.glb`` gives the skin and the bone
  animation but ignores morph targets (ccm rigs have none), so the morphs are
  decoded here from the file (`Glb`) and added through the imported rig's own
  LBS: LBS is affine in the rest point, ``LBS(v0 + δ) = LBS(v0) + M δ``, and
  ``ccm deform --method lbs`` of the imported rig and of two copies with every
  vertex shifted by ``s·e_x`` and ``s·e_y`` gives ``LBS(v0)`` and the columns
  of ``M``;
- the real engine files (glTF SimpleSkin, Godot gBot) imported, exported with
  ``--method ccm``, validated and evaluated;
- bad input: a singular blend, an existing OUT, wrong suffixes.

The node checks need node and the npm packages ``three`` and
``gltf-validator`` in the folder ``CCM_NPM_PREFIX`` names (.ci/run installs
them). Outside CI they are skipped when missing; with CI=true they fail.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import BEND_ANIM, SAMPLES, anim_for, rig_data, strip_rig, write_json

from ccm_cli.cli import main
from ccm_cli.errors import InputError, UsageError
from ccm_cli.exporters import bake, export, mesh
from ccm_cli.methods import Chunk
from ccm_cli.pipeline import Animator, parse_spec

TESTS = Path(__file__).resolve().parent
NODE_SCRIPT = TESTS / "gltf_node.mjs"
REALDATA = TESTS.parents[1] / "shared" / "realdata"
SIMPLESKIN = REALDATA / "gltf-simpleskin" / "SimpleSkin.gltf"
GBOT = REALDATA / "godot-gbot" / "player.tscn"
CYLINDER = SAMPLES / "cylinder"
#: What the file may differ from ccm's frames by, relative to the rig's size.
TOL = 1e-4

needs_realdata = pytest.mark.skipif(
    not (SIMPLESKIN.exists() and GBOT.exists()), reason=f"real engine files not in {REALDATA}"
)


# ---------------------------------------------------------------------------
# Running ccm and node.


def run(args) -> tuple[int, str, str]:
    """``ccm ARGS`` as the console script runs it: (status, stdout, stderr)."""

    class _Main:
        name = "ccm"

        def main(self, args=None, prog_name=None, **extra):
            main(list(args))

    result = CliRunner().invoke(_Main(), [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def ccm(*args) -> str:
    status, out, err = run(args)
    assert status == 0, err
    return err


@pytest.fixture(scope="session")
def npm():
    """The folder holding node_modules/three and node_modules/gltf-validator."""
    prefix = os.environ.get("CCM_NPM_PREFIX")
    missing = []
    if shutil.which("node") is None:
        missing.append("node")
    for package in ("three", "gltf-validator"):
        if not prefix or not (Path(prefix) / "node_modules" / package).is_dir():
            missing.append(f"npm package {package} in CCM_NPM_PREFIX ({prefix or 'not set'})")
    if missing:
        message = "glTF checks need " + ", ".join(missing) + " (see .ci/run)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return prefix


def node(npm, command: str, path: Path) -> dict:
    result = subprocess.run(
        ["node", str(NODE_SCRIPT), command, str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, "CCM_NPM_PREFIX": npm},
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def assert_valid(npm, path: Path) -> dict:
    report = node(npm, "validate", path)
    assert report["numErrors"] == 0, report["messages"]
    assert report["numWarnings"] == 0, report["messages"]
    return report


def three_positions(npm, path: Path) -> np.ndarray:
    """three.js's playback, (frames, vertices, 2), checked to stay in z = 0."""
    result = node(npm, "evaluate", path)
    positions = np.array(result["positions"], dtype=np.float64)
    assert np.abs(positions[..., 2]).max() < 1e-9
    return positions[..., :2]


def deform_csv(tmp_path: Path, rig, anim, spec: str) -> np.ndarray:
    """``ccm deform --format csv`` frames, (frames, vertices, 2)."""
    out = tmp_path / f"deform-{spec.replace(':', '_')}-{Path(rig).stem}"
    ccm("deform", rig, anim, "--method", spec, "--format", "csv", "-o", out)
    label = parse_spec(spec).label
    frames = sorted((out / label).glob("frame_*.csv"))
    return np.array(
        [np.loadtxt(f, delimiter=",", skiprows=1, usecols=(2, 3), ndmin=2) for f in frames]
    )


def rig_size(rig_path) -> float:
    return rig_data(json.loads(Path(rig_path).read_text())).size


# ---------------------------------------------------------------------------
# Our own reading of a .glb (for the import round trip and layout checks).


class Glb:
    """A binary glTF's JSON and accessors, read with struct and numpy."""

    def __init__(self, path: Path):
        raw = path.read_bytes()
        magic, version, length = struct.unpack_from("<4sII", raw)
        assert (magic, version, length) == (b"glTF", 2, len(raw))
        size, kind = struct.unpack_from("<I4s", raw, 12)
        assert kind == b"JSON"
        self.json = json.loads(raw[20 : 20 + size])
        bsize, bkind = struct.unpack_from("<I4s", raw, 20 + size)
        assert bkind == b"BIN\0"
        self.bin = raw[28 + size : 28 + size + bsize]

    def accessor(self, index: int) -> np.ndarray:
        acc = self.json["accessors"][index]
        view = self.json["bufferViews"][acc["bufferView"]]
        dtype = {5126: "<f4", 5121: "u1", 5123: "<u2", 5125: "<u4"}[acc["componentType"]]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        data = np.frombuffer(self.bin, dtype=dtype, count=acc["count"] * width, offset=start)
        return data.reshape(acc["count"], width).astype(np.float64)

    def primitives(self) -> list:
        return self.json["meshes"][0]["primitives"]

    def rest(self) -> list:
        """Per primitive, its bind positions (n, 2)."""
        return [self.accessor(p["attributes"]["POSITION"])[:, :2] for p in self.primitives()]

    def morph_deltas(self) -> list:
        """Per primitive, its rest-space displacement at every key of the
        weights channel, (frames, n, 2): Σ_t a_t(frame) T_t."""
        animation = self.json["animations"][0]
        (channel,) = [c for c in animation["channels"] if c["target"]["path"] == "weights"]
        sampler = animation["samplers"][channel["sampler"]]
        times = self.accessor(sampler["input"])[:, 0]
        out = []
        for prim in self.primitives():
            targets = np.array([self.accessor(t["POSITION"])[:, :2] for t in prim["targets"]])
            weights = self.accessor(sampler["output"]).reshape(len(times), len(targets))
            out.append(np.einsum("ft,tvc->fvc", weights, targets))
        return out


# ---------------------------------------------------------------------------
# Small rigs.


def elbow_rig(*, weights_at_joint=(0.5, 0.5)) -> dict:
    """A two-bone rectangle whose joint vertices blend ``weights_at_joint``."""
    xs = [0, 50, 100, 150, 200]
    outline = [[x, 10] for x in xs] + [[x, -10] for x in xs[::-1]]

    def w(x):
        if x < 100:
            return {"upper": 1}
        if x > 100:
            return {"lower": 1}
        return {"upper": weights_at_joint[0], "lower": weights_at_joint[1]}

    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "elbow",
        "bones": [
            {"name": "upper", "parent": None, "length": 100},
            {"name": "lower", "parent": "upper", "x": 100, "length": 100},
        ],
        "parts": [{"name": "arm", "outline": outline, "weights": [w(x) for x, _ in outline]}],
    }


def meshed_elbow_rig() -> dict:
    """The elbow rig with interior vertices on its axis and triangles between
    them, a cluster at the joint and a sample for it."""
    rig = elbow_rig()
    part = rig["parts"][0]
    # Outline 0-4 along the top (x = 0..200), 5-9 back along the bottom.
    part["interior"] = [[50, 0], [100, 0], [150, 0]]
    part["interior_weights"] = [{"upper": 1}, {"upper": 0.5, "lower": 0.5}, {"lower": 1}]
    part["triangles"] = [
        [0, 9, 10], [0, 10, 1], [1, 10, 11], [1, 11, 2], [2, 11, 12], [2, 12, 3], [3, 12, 4],
        [9, 8, 10], [8, 11, 10], [8, 7, 11], [7, 12, 11], [7, 6, 12], [6, 5, 12], [4, 12, 5],
    ]  # fmt: skip
    part["clusters"] = [{"name": "elbow", "vertices": [2, 7]}]
    rig["poses"] = {"bend90": {"lower": {"rotation": 90}}}
    rig["cluster_samples"] = [
        {"pose": "bend90", "part": "arm", "positions": {"2": [92, 18], "7": [107, -7]}}
    ]
    return rig


ELBOW_ANIM = {
    "lower": {
        "rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 90, "curve": [0.4, 0, 0.6, 1]},
                     {"t": 1.5, "value": 120}],
    },
    "upper": {"translation": [{"t": 0, "value": [0, 0]}, {"t": 1.5, "value": [30, 10]}]},
}  # fmt: skip


def many_bones_rig() -> dict:
    """A fan of six root bones (a forest: glTF needs one common root added),
    every vertex weighted on five or six of them."""
    rng = np.random.default_rng(3)
    bones = [
        {"name": f"b{i}", "parent": None, "x": 20.0 * i, "y": 0, "rotation": 10 * i, "length": 20}
        for i in range(6)
    ]
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    outline = [[60 + 50 * np.cos(a), 50 * np.sin(a)] for a in angles]
    weights = []
    for _ in outline:
        w = rng.uniform(0.05, 1.0, 6)
        w[rng.integers(6)] *= rng.integers(0, 2)  # some with 5 influences
        w /= w.sum()
        weights.append({f"b{i}": float(w[i]) for i in range(6) if w[i] > 0})
    # Sums exact to rounding: the largest takes the remainder.
    for m in weights:
        top = max(m, key=m.get)
        m[top] = 1.0 - sum(v for k, v in m.items() if k != top)
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "fan",
        "bones": bones,
        "parts": [{"name": "disc", "outline": outline, "weights": weights}],
    }


FAN_ANIM = {
    "b1": {"rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 70}]},
    "b3": {"translation": [{"t": 0, "value": [0, 0]}, {"t": 1, "value": [15, -5]}]},
    "b4": {"scale": [{"t": 0, "value": [1, 1]}, {"t": 1, "value": [1.4, 0.7]}]},
    "b5": {"rotation": [{"t": 0, "value": 0, "curve": "step"}, {"t": 0.5, "value": -40}]},
}


@pytest.fixture
def strip_interior(tmp_path):
    """The strip rig with interior vertices (a scaled, rotated bone hierarchy)
    and a bending animation, as files."""
    rig = write_json(tmp_path / "strip.rig.json", strip_rig(interior=True))
    anim = write_json(tmp_path / "strip.bend.anim.json", anim_for(BEND_ANIM))
    return rig, anim


# ---------------------------------------------------------------------------
# The arithmetic.


def test_four_influences_keep_the_largest_renormalized():
    w = np.array([[0.1, 0.3, 0.05, 0.25, 0.2, 0.1], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
    infl = bake.Influences.from_weights(w)
    assert infl.joints[0].tolist() == [1, 3, 4, 0]  # ties broken by bone order
    kept = np.array([0.3, 0.25, 0.2, 0.1])
    assert np.allclose(infl.weights[0], kept / kept.sum(), atol=1e-7)
    assert infl.dropped.tolist() == pytest.approx([0.15, 0.0])
    # glTF's padding: weight 0 on joint 0.
    assert infl.joints[1].tolist() == [2, 0, 0, 0] and infl.weights[1].tolist() == [1, 0, 0, 0]
    assert np.all(np.abs(infl.weights.astype(np.float32).sum(axis=1, dtype=np.float32) - 1) < 1e-7)


def test_corrections_skin_back_to_the_method(strip_interior):
    """δ = M⁻¹ p − v0: skinning v0 + δ with the four exported weights gives p."""
    rig_path, anim_path = strip_interior
    rig = rig_data(json.loads(rig_path.read_text()))
    from ccm_cli import formats

    animator = Animator(rig, formats.load_anim(anim_path, rig=formats.load_rig(rig_path)))
    triangles, _ = mesh.part_triangles(rig)
    play = bake.Playback.from_rig(rig, animator, triangles)
    frames = np.arange(animator.count)
    chunk = Chunk(rig, animator.poses(frames), frames)
    positions = parse_spec("ccm").build(rig).evaluate(chunk)
    skin = play.skin(frames)
    delta = bake.rest_corrections(
        skin, play.influences, play.rest, positions, size=rig.size, frames=frames, rig=rig,
        label="ccm",
    )  # fmt: skip
    again = bake.skin_apply(skin, play.influences, play.rest + delta)
    assert np.abs(again - positions).max() < 1e-9 * rig.size
    # Rest pose: no correction but for the float32 rounding of the bind
    # matrices, which δ absorbs too.
    assert np.abs(delta[0]).max() < 1e-6 * rig.size
    # The SVD at full rank is the per-frame basis; at rank 0 nothing is left.
    svd = bake.SVD(delta)
    full = svd.basis(svd.rank)
    assert np.abs(full.deltas() - delta).max() < 1e-9 * rig.size
    assert svd.basis(0).count == 0


def test_playback_matches_the_skeleton(strip_interior):
    """The joints' node values as a runtime composes them (quaternions about
    z, float32 samples) give ccm's world matrices times B⁻¹."""
    rig_path, anim_path = strip_interior
    from ccm_cli import formats

    rig = rig_data(json.loads(rig_path.read_text()))
    animator = Animator(rig, formats.load_anim(anim_path, rig=formats.load_rig(rig_path)))
    play = bake.Playback.from_rig(rig, animator, mesh.part_triangles(rig)[0])
    frames = np.arange(animator.count)
    chunk = Chunk(rig, animator.poses(frames), frames)
    skin = play.skin(frames)
    assert np.abs(skin[..., :2, :2] - chunk.skin[..., :2, :2]).max() < 1e-6
    assert np.abs(skin[..., :2, 2] - chunk.skin[..., :2, 2]).max() < 1e-6 * rig.size


def test_outline_triangulation_keeps_collinear_vertices():
    rig = rig_data(json.loads((CYLINDER / "rig.json").read_text()))
    (tris,), notes = mesh.part_triangles(rig)
    assert notes == []
    n = rig.parts[0].n
    assert sorted(np.unique(tris)) == list(range(n))  # every vertex, straight runs too
    pts = rig.rest[tris]
    u, w = pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0]
    cross = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    assert np.all(cross > 0)  # counter-clockwise: the mesh faces +z
    from shapely import Polygon

    assert cross.sum() / 2 == pytest.approx(Polygon(rig.rest[:n]).area)


def test_a_self_intersecting_outline_without_triangles_is_an_error(tmp_path):
    rig = elbow_rig()
    part = rig["parts"][0]
    part["outline"] = [[0, 0], [100, 100], [100, 0], [0, 100]]
    part["weights"] = [{"upper": 1}] * 4
    rig_path = write_json(tmp_path / "bow.json", rig)
    anim = write_json(tmp_path / "a.json", anim_for({}))
    with pytest.raises(InputError, match="part 'arm' has no triangles"):
        export(rig_path, anim, tmp_path / "bow.glb", warn=lambda m: None)
    assert not (tmp_path / "bow.glb").exists()


# ---------------------------------------------------------------------------
# The command: files, report, determinism.


def test_export_reports_and_is_byte_identical(tmp_path):
    out = tmp_path / "a.glb"
    err = ccm("export", CYLINDER / "rig.json", CYLINDER / "anim.json", "-o", out)
    size = out.stat().st_size
    assert f"wrote {out} ({size:,} bytes)" in err
    assert "85 morph targets (one per frame)" in err
    assert "of the rig's size" in err and "worst error" in err
    again = tmp_path / "b.glb"
    ccm("export", CYLINDER / "rig.json", CYLINDER / "anim.json", "-o", again)
    assert again.read_bytes() == out.read_bytes()
    # The .gltf form: the same document, its buffer beside it.
    gltf = tmp_path / "c.gltf"
    err = ccm("export", CYLINDER / "rig.json", CYLINDER / "anim.json", "-o", gltf, "--gltf")
    assert "with c.bin" in err
    doc = json.loads(gltf.read_text())
    assert doc["buffers"] == [{"uri": "c.bin", "byteLength": (tmp_path / "c.bin").stat().st_size}]
    glb = Glb(out)
    assert (tmp_path / "c.bin").read_bytes() == glb.bin
    assert {k: v for k, v in doc.items() if k != "buffers"} == {
        k: v for k, v in glb.json.items() if k != "buffers"
    }
    ccm(
        "export", CYLINDER / "rig.json", CYLINDER / "anim.json", "-o", tmp_path / "d.gltf", "--gltf"
    )
    assert (tmp_path / "d.bin").read_bytes() == (tmp_path / "c.bin").read_bytes()


def test_layout_of_the_file(tmp_path, strip_interior):
    rig_path, anim_path = strip_interior
    out = tmp_path / "strip.glb"
    ccm("export", rig_path, anim_path, "-o", out)
    doc = Glb(out).json
    rig = json.loads(rig_path.read_text())
    names = [n["name"] for n in doc["nodes"]]
    assert names[:3] == ["upper", "lower", "hand"] and names[3] == "strip"
    assert doc["skins"][0]["joints"] == [0, 1, 2] and doc["skins"][0]["skeleton"] == 0
    hand = doc["nodes"][2]
    assert hand["scale"] == [1.1, 0.9, 1.0] and hand["translation"] == [100, 0, 0.0]
    (prim,) = doc["meshes"][0]["primitives"]
    assert prim["extras"] == {"name": "arm"}
    assert doc["accessors"][prim["attributes"]["POSITION"]]["count"] == len(
        rig["parts"][0]["outline"]
    ) + len(rig["parts"][0]["interior"])
    frames = 11
    assert len(prim["targets"]) == frames
    assert doc["meshes"][0]["extras"]["targetNames"][:2] == ["frame_00", "frame_01"]
    animation = doc["animations"][0]
    assert animation["name"] == "bend"
    assert animation["extras"]["ccm"]["method"] == "ccm"
    paths = sorted((c["target"]["node"], c["target"]["path"]) for c in animation["channels"])
    assert paths == [(1, "rotation"), (2, "rotation"), (3, "weights")]
    assert {s["interpolation"] for s in animation["samplers"]} == {"LINEAR"}


def test_lbs_has_no_morph_targets(tmp_path):
    out = tmp_path / "lbs.glb"
    err = ccm("export", CYLINDER / "rig.json", CYLINDER / "anim.json", "--method", "lbs", "-o", out)
    assert "no morph targets" in err
    doc = Glb(out).json
    assert "targets" not in doc["meshes"][0]["primitives"][0]
    assert all(c["target"]["path"] != "weights" for c in doc["animations"][0]["channels"])
    status, _, err = run(
        ["export", CYLINDER / "rig.json", CYLINDER / "anim.json", "--method", "lbs",
         "--targets", "4", "-o", tmp_path / "x.glb"]
    )  # fmt: skip
    assert status == 2 and "lbs has no correction" in err


def test_svd_targets_and_auto(tmp_path):
    rig, anim = CYLINDER / "rig.json", CYLINDER / "anim.json"
    size = rig_size(rig)
    err = ccm("export", rig, anim, "-o", tmp_path / "auto.glb", "--targets", "auto")
    n = int(err.split(" morph targets (truncated SVD)")[0].rsplit(" ", 1)[-1])
    assert 1 <= n < 85
    worst = float(err.split("worst error ")[1].split(" ")[0])
    assert worst <= 1e-4 * size
    # One target fewer does not reach the tolerance: auto took the fewest.
    err = ccm("export", rig, anim, "-o", tmp_path / "fewer.glb", "--targets", str(n - 1))
    assert float(err.split("worst error ")[1].split(" ")[0]) > 1e-4 * size
    # A looser tolerance takes fewer targets and says its error.
    err = ccm("export", rig, anim, "-o", tmp_path / "loose.glb", "--targets", "auto", "--tol", "1")
    loose = int(err.split(" morph targets (truncated SVD)")[0].rsplit(" ", 1)[-1])
    assert loose < n and float(err.split("worst error ")[1].split(" ")[0]) <= 1
    assert (tmp_path / "loose.glb").stat().st_size < (tmp_path / "auto.glb").stat().st_size
    doc = Glb(tmp_path / "auto.glb").json
    assert doc["meshes"][0]["extras"]["targetNames"][0] == "basis_0"
    err = ccm("export", rig, anim, "-o", tmp_path / "f.glb", "--tol", "1")
    assert "--tol 1 is for --targets auto; ignored" in err


def test_step_keys_are_step_samplers_and_forests_get_a_root(tmp_path):
    rig = write_json(tmp_path / "fan.json", many_bones_rig())
    anim = write_json(tmp_path / "fan.anim.json", anim_for(FAN_ANIM))
    out = tmp_path / "fan.glb"
    ccm("export", rig, anim, "-o", out, "--method", "lbs")
    doc = Glb(out).json
    animation = doc["animations"][0]
    kinds = {
        doc["nodes"][c["target"]["node"]]["name"]: animation["samplers"][c["sampler"]][
            "interpolation"
        ]
        for c in animation["channels"]
    }
    assert kinds == {"b1": "LINEAR", "b3": "LINEAR", "b4": "LINEAR", "b5": "STEP"}
    root = doc["nodes"][doc["skins"][0]["skeleton"]]
    assert root["name"] == "fan_skeleton" and root["children"] == list(range(6))


def test_more_than_four_influences_warn_and_are_corrected(tmp_path):
    """With LBS the four kept weights are what the file plays (and the
    warning says how far from ccm's LBS); a corrective method's morph targets
    make up the difference, computed against the four weights."""
    rig = write_json(tmp_path / "fan.json", many_bones_rig())
    anim = write_json(tmp_path / "fan.anim.json", anim_for(FAN_ANIM))
    err = ccm("export", rig, anim, "-o", tmp_path / "lbs.glb", "--method", "lbs")
    assert "16 vertices have more than 4 bone influences: kept the 4 largest" in err
    assert "the file's skinning differs from ccm's LBS by that much" in err
    moved = float(err.split("moves a vertex up to ")[1].split(" ")[0])
    worst = float(err.split("worst error ")[1].split(" ")[0])
    assert moved > 0.1 and worst == pytest.approx(moved, rel=1e-3)
    # PSD without shapes is LBS with every influence: all of it is correction.
    err = ccm("export", rig, anim, "-o", tmp_path / "psd.glb", "--method", "psd")
    assert "the morph targets carry the difference" in err
    assert float(err.split("worst error ")[1].split(" ")[0]) < 1e-6 * rig_size(rig)


# ---------------------------------------------------------------------------
# Bad input.


def singular_files(tmp_path):
    """The elbow rig bent to 180° at frame 10: the joint vertices' blend
    ½ (I + R(180°)) is singular there, and CCM moves them off LBS."""
    rig = write_json(tmp_path / "elbow.json", elbow_rig())
    anim = write_json(
        tmp_path / "fold.json",
        anim_for({"lower": {"rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 180}]}}),
    )
    return rig, anim


def test_a_singular_blend_is_an_error_naming_part_vertex_and_frame(tmp_path):
    rig, anim = singular_files(tmp_path)
    out = tmp_path / "fold.glb"
    status, stdout, err = run(["export", rig, anim, "-o", out])
    assert status == 2
    # The rig has no cluster, so CCM warns first; the error is one line.
    errors = [line for line in err.splitlines() if not line.startswith("ccm: warning:")]
    assert len(errors) == 1 and errors[0].startswith("ccm: ")
    assert "frame 10: part 'arm' vertex 2: the blend matrix M(W)" in err
    assert "is singular" in err
    assert not out.exists() and list(tmp_path.glob(".ccm-tmp-*")) == []
    # LBS needs no inverse: it exports.
    assert run(["export", rig, anim, "-o", out, "--method", "lbs"])[0] == 0


def test_an_existing_out_is_refused_unless_force(tmp_path):
    out = tmp_path / "o.glb"
    out.write_bytes(b"mine")
    args = ["export", CYLINDER / "rig.json", CYLINDER / "anim.json", "-o", out]
    status, _, err = run(args)
    assert status == 2 and err.count("\n") == 1
    assert "exists; use --force to replace it" in err
    assert out.read_bytes() == b"mine"
    assert run([*args, "--force"])[0] == 0
    assert out.read_bytes()[:4] == b"glTF"
    # --gltf refuses an existing .bin too.
    (tmp_path / "g.bin").write_bytes(b"mine")
    status, _, err = run([*args[:-1], tmp_path / "g.gltf", "--gltf"])
    assert status == 2 and "g.bin: exists" in err and not (tmp_path / "g.gltf").exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["-o", "x.gltf"], "expected a .glb file without --gltf"),
        (["-o", "x.glb", "--gltf"], "expected a .gltf file with --gltf"),
        (["-o", "x.glb", "--targets", "many"], "expected a number of morph targets >= 0"),
        (["-o", "x.glb", "--targets", "86"], "expected at most 85"),
        (["-o", "x.glb", "--tol", "0", "--targets", "auto"], "expected a tolerance > 0"),
        (["-o", "x.glb", "--method", "ccm:nope=1"], "unknown setting 'nope'"),
    ],
)
def test_usage_errors(tmp_path, extra, message):
    extra = [str(tmp_path / e) if e.startswith("x.") else e for e in extra]
    status, _, err = run(["export", CYLINDER / "rig.json", CYLINDER / "anim.json", *extra])
    assert status == 2 and message in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_unreachable_tolerance_is_an_error(tmp_path):
    with pytest.raises(UsageError, match="not reached even with"):
        export(
            CYLINDER / "rig.json", CYLINDER / "anim.json", tmp_path / "t.glb",
            targets="auto", tol=1e-12, warn=lambda m: None,
        )  # fmt: skip
    assert not (tmp_path / "t.glb").exists()


# ---------------------------------------------------------------------------
# ccm's own importer reads the export back.


def shifted_rig(rig_path: Path, shift, out: Path) -> Path:
    rig = json.loads(rig_path.read_text())
    for part in rig["parts"]:
        for key in ("outline", "interior"):
            part[key] = [[x + shift[0], y + shift[1]] for x, y in part.get(key, [])]
        if not part.get("interior"):
            part.pop("interior", None)
    return write_json(out, rig)


def roundtrip(tmp_path, rig_path, anim_path, spec="ccm") -> float:
    """Export, ``ccm import`` the file, and compare the imported rig's LBS plus
    the decoded morph targets with the method's frames; returns the worst
    error relative to the rig's size."""
    out = tmp_path / "rt.glb"
    ccm("export", rig_path, anim_path, "--method", spec, "-o", out, "--force")
    imported = tmp_path / "imported"
    # The frame rate as ccm had it (the importer's guess from key times may
    # be a multiple of it).
    fps = json.loads(Path(anim_path).read_text())["fps"]
    ccm("import", out, "-o", imported, "--fps", fps)
    (rig2,) = imported.glob("*.rig.json")
    (anim2,) = imported.glob("*.anim.json")
    size = rig_size(rig_path)
    expected = deform_csv(tmp_path, rig_path, anim_path, spec)

    s = size
    base = deform_csv(tmp_path, rig2, anim2, "lbs")
    ex = deform_csv(tmp_path, shifted_rig(rig2, (s, 0), tmp_path / "x.rig.json"), anim2, "lbs")
    ey = deform_csv(tmp_path, shifted_rig(rig2, (0, s), tmp_path / "y.rig.json"), anim2, "lbs")
    assert len(base) == len(expected)  # the importer recovers the frames
    m_x, m_y = (ex - base) / s, (ey - base) / s  # columns of M(W), (F, n, 2)

    # Imported vertices are the file's, reordered into outlines and interiors:
    # match them by bind position (each file vertex used once).
    glb = Glb(out)
    rest = np.concatenate(glb.rest())
    deltas = np.concatenate(glb.morph_deltas(), axis=1) if spec != "lbs" else 0 * expected
    imported_rig = rig_data(json.loads(rig2.read_text()))
    order, used = [], set()
    for v in imported_rig.rest:
        (candidates,) = np.nonzero(np.hypot(*(rest - v).T) <= 1e-6 * size)
        free = [int(c) for c in candidates if int(c) not in used]
        assert free, f"imported vertex {v} is not in the file"
        order.append(free[0])
        used.add(free[0])
    assert len(order) == len(rest)  # every vertex came back
    order = np.array(order)
    d = deltas[:, order]
    played = base + m_x * d[..., :1] + m_y * d[..., 1:]
    return float(np.abs(played - expected[:, order]).max() / size)


def test_import_roundtrip_cylinder(tmp_path):
    assert roundtrip(tmp_path, CYLINDER / "rig.json", CYLINDER / "anim.json") < TOL


def test_import_roundtrip_mesh_with_interior(tmp_path):
    rig = write_json(tmp_path / "elbow.rig.json", meshed_elbow_rig())
    anim = write_json(tmp_path / "elbow.bend.anim.json", anim_for(ELBOW_ANIM, duration=1.5))
    assert roundtrip(tmp_path, rig, anim) < TOL


def test_interior_vertices_without_triangles_warn(tmp_path, strip_interior):
    err = ccm("export", *strip_interior, "-o", tmp_path / "s.glb")
    assert "part 'arm': 4 of its 22 vertices are in no triangle" in err


# ---------------------------------------------------------------------------
# The Khronos validator and three.js.


def check_in_three(npm, tmp_path, rig, anim, spec="ccm", *extra) -> tuple[float, Path]:
    """Export, validate, play in three.js; the worst error relative to size."""
    suffix = ".gltf" if "--gltf" in extra else ".glb"
    out = tmp_path / f"{Path(rig).stem}-{parse_spec(spec).label}{suffix}"
    ccm("export", rig, anim, "--method", spec, "-o", out, *extra)
    assert_valid(npm, out)
    played = three_positions(npm, out)
    expected = deform_csv(tmp_path, rig, anim, spec)
    assert played.shape == expected.shape
    return float(np.abs(played - expected).max() / rig_size(rig)), out


@pytest.mark.parametrize(
    "spec, extra",
    [("ccm", ()), ("ccm", ("--targets", "auto")), ("psd", ("--gltf",)), ("lbs", ()),
     ("dqs", ("--targets", "8"))],
)  # fmt: skip
def test_three_plays_the_cylinder(npm, tmp_path, spec, extra):
    error, _ = check_in_three(
        npm, tmp_path, CYLINDER / "rig.json", CYLINDER / "anim.json", spec, *extra
    )
    if "--targets" in extra and extra[-1] != "auto":
        assert error < 1e-2  # eight targets: close, not exact
    else:
        assert error < TOL


def test_three_plays_a_scaled_hierarchy_with_interior(npm, tmp_path, strip_interior):
    error, _ = check_in_three(npm, tmp_path, *strip_interior, "ccm")
    assert error < TOL
    rig = write_json(tmp_path / "elbow.rig.json", meshed_elbow_rig())
    anim = write_json(tmp_path / "elbow.bend.anim.json", anim_for(ELBOW_ANIM, duration=1.5))
    error, _ = check_in_three(npm, tmp_path, rig, anim, "ccm", "--targets", "auto")
    assert error < TOL


def test_three_plays_five_influences_and_a_forest(npm, tmp_path):
    rig = write_json(tmp_path / "fan.json", many_bones_rig())
    anim = write_json(tmp_path / "fan.anim.json", anim_for(FAN_ANIM))
    error, _ = check_in_three(npm, tmp_path, rig, anim, "psd")
    assert error < TOL


@needs_realdata
@pytest.mark.parametrize("source", [SIMPLESKIN, GBOT], ids=["simpleskin", "gbot"])
def test_real_engine_files_roundtrip(npm, tmp_path, source):
    """Import the engine's file, export it with CCM, validate, play in three.js;
    and read the export back with ccm's importer."""
    imported = tmp_path / "imported"
    ccm("import", source, "-o", imported)
    (rig,) = imported.glob("*.rig.json")
    anims = sorted(imported.glob("*.anim.json"))
    anim = next((a for a in anims if ".run." in a.name), anims[0])
    error, out = check_in_three(npm, tmp_path, rig, anim, "ccm")
    assert error < TOL
    error, _ = check_in_three(npm, tmp_path, rig, anim, "ccm", "--targets", "auto", "--gltf")
    assert error < TOL
    back = tmp_path / "back"
    back.mkdir()
    assert roundtrip(back, rig, anim) < TOL


def test_the_node_helper_refuses_without_packages(tmp_path):
    if shutil.which("node") is None:
        pytest.skip("node not installed")
    result = subprocess.run(
        ["node", str(NODE_SCRIPT), "validate", str(tmp_path / "x.glb")],
        capture_output=True,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "CCM_NPM_PREFIX"},
        check=False,
    )
    assert result.returncode == 2 and "CCM_NPM_PREFIX" in result.stderr
