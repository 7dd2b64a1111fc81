"""`ccm suggest` and `ccm import --suggest`: control clusters and samples
proposed for rigs that arrive without them (SPEC §3.2)."""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLES, anim_for, at_pose, strip_rig, write_json
from test_cli import run

from ccm_cli import formats
from ccm_cli.errors import InputError, UsageError
from ccm_cli.suggest import cluster_vertices, joint_direction, round_bend, suggest
from ccm_cli.transforms import rotation

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
SIMPLESKIN = REALDATA / "gltf-simpleskin" / "SimpleSkin.gltf"
GBOT = REALDATA / "godot-gbot" / "player.tscn"


def real(path: Path) -> Path:
    """``path``, skipping the test when it is missing outside CI; in CI
    (``CI`` set) a missing file fails it."""
    if path.exists():
        return path
    if os.environ.get("CI", "").lower() not in ("", "0", "false"):
        pytest.fail(f"real data missing in CI: {path}")
    pytest.skip(f"real data not present ({path})")


def bare(rig: dict) -> dict:
    """The rig without clusters, poses, cluster samples or PSD shapes."""
    out = copy.deepcopy(rig)
    for part in out["parts"]:
        part.pop("clusters", None)
    for key in ("poses", "cluster_samples", "psd_shapes"):
        out.pop(key, None)
    return out


def cylinder() -> dict:
    return json.loads((SAMPLES / "cylinder" / "rig.json").read_text())


def figure() -> dict:
    return json.loads((SAMPLES / "figure" / "rig.json").read_text())


# -- the geometry ------------------------------------------------------------------


def test_at_zero_bend_the_sample_positions_are_the_bind_positions():
    rng = np.random.default_rng(3)
    for _ in range(20):
        points = rng.uniform(-50, 50, (5, 2))
        joint = rng.uniform(-20, 20, 2)
        u = joint_direction(rng.uniform(-20, 20, 2), joint, (1.0, 0.0))
        # Any rigid motion of both bones together is zero bend.
        turn = rotation(rng.uniform(-np.pi, np.pi))
        shift = rng.uniform(-5, 5, 2)
        bent = round_bend(
            points,
            joint=joint,
            direction=u,
            moved_joint=turn @ joint + shift,
            parent_linear=turn,
            child_linear=turn,
        )
        expected = points @ turn.T + shift
        np.testing.assert_allclose(bent, expected, rtol=0, atol=1e-12)
    identity = np.eye(2)
    points = rng.uniform(-50, 50, (4, 2))
    same = round_bend(
        points,
        joint=np.zeros(2),
        direction=np.array([0.6, 0.8]),
        moved_joint=np.zeros(2),
        parent_linear=identity,
        child_linear=identity,
    )
    np.testing.assert_allclose(same, points, rtol=0, atol=1e-12)


@pytest.mark.parametrize("angle", [30.0, 90.0, -120.0, 150.0])
def test_the_round_bend_keeps_the_cross_section(angle):
    # A limb along +x, half-width 10, joint at (100, 0): the pair across the
    # joint lands 2w apart across the bisector, its inner vertex at the centre
    # of the fillet of radius w, its midpoint where that fillet crosses the bisector.
    w, phi = 10.0, math.radians(angle)
    points = np.array([[100.0, w], [100.0, -w]])
    bent = round_bend(
        points,
        joint=np.array([100.0, 0.0]),
        direction=np.array([1.0, 0.0]),
        moved_joint=np.array([100.0, 0.0]),
        parent_linear=np.eye(2),
        child_linear=rotation(phi),
    )
    assert np.hypot(*(bent[0] - bent[1])) == pytest.approx(2 * w)
    half = phi / 2
    bisector = np.array([-math.sin(half), math.cos(half)])  # n of the mean direction
    centre = np.array([100.0, 0.0]) + math.copysign(w / math.cos(half), phi) * bisector
    inner = bent[0] if phi > 0 else bent[1]
    np.testing.assert_allclose(inner, centre, atol=1e-12)
    mid = bent.mean(axis=0)
    crossing = np.array([100.0, 0.0]) + math.copysign(w / math.cos(half) - w, phi) * bisector
    np.testing.assert_allclose(mid, crossing, atol=1e-12)


def test_cluster_vertices_are_nearest_half_weight_on_each_side_ties_nearest_the_joint():
    points = np.array([[90.0, 5], [100, 5], [110, 5], [105, -5], [95, -5], [100, 0]])
    weights = np.array([0.4, 0.5, 0.6, 0.55, 0.45, 0.5])
    joint, u = np.array([100.0, 0]), np.array([1.0, 0])
    # Top: 0.5 at index 1. Bottom: 0.55 and 0.45 tie at 0.05 and at distance;
    # the first wins. Index 5 lies on the bone line, on neither side.
    assert cluster_vertices(points, weights, joint, u) == [1, 3]
    points[4] = [99.0, -5]  # now nearer the joint than index 3
    assert cluster_vertices(points, weights, joint, u) == [1, 4]


# -- the rig -------------------------------------------------------------------------


def test_the_straight_cylinder_gets_exactly_its_two_half_weight_vertices():
    rig = bare(cylinder())
    half = [
        i for i, w in enumerate(rig["parts"][0]["weights"]) if w == {"upper": 0.5, "lower": 0.5}
    ]
    assert half == [12, 37]
    out, report = suggest(rig)
    assert out["parts"][0]["clusters"] == [{"name": "lower", "vertices": [12, 37]}]
    assert out["poses"] == {
        "lower+90": {"lower": {"rotation": 90}},
        "lower-90": {"lower": {"rotation": -90}},
    }
    assert [s["pose"] for s in out["cluster_samples"]] == ["lower+90", "lower-90"]
    # +90 bends counter-clockwise: the top edge is inside, at the fillet centre.
    top, bottom = (out["cluster_samples"][0]["positions"][k] for k in ("12", "37"))
    assert top == pytest.approx([90, 10])
    assert bottom == pytest.approx([100 + 10 * (math.sqrt(2) - 1), -10 * (math.sqrt(2) - 1)])
    assert [s.line() for s in report.suggested] == [
        "arm: joint upper -> lower: cluster 'lower' of vertices 12, 37; "
        "samples at lower+90, lower-90"
    ]
    assert rig == bare(cylinder()), "the input document is not modified"


def test_ccm_reproduces_the_suggested_samples_at_their_poses():
    out, _ = suggest(bare(figure()))
    starts = np.cumsum([0] + [len(p["outline"]) for p in out["parts"]])
    index = {p["name"]: i for i, p in enumerate(out["parts"])}
    for sample in out["cluster_samples"]:
        pose = out["poses"][sample["pose"]]
        positions = at_pose(out, pose, "ccm")
        for vertex, target in sample["positions"].items():
            got = positions[starts[index[sample["part"]]] + int(vertex)]
            np.testing.assert_allclose(got, target, atol=1e-9)


def test_existing_clusters_and_samples_are_kept_and_joints_with_one_left_alone():
    rig = strip_rig()
    out, report = suggest(rig)
    assert out == rig
    assert report.suggested == []
    assert [(p, j) for p, j, _ in report.kept] == [("arm", "lower"), ("arm", "hand")]
    # Without the wrist cluster (and its sample), only the wrist is suggested.
    rig["parts"][0]["clusters"] = rig["parts"][0]["clusters"][:1]
    rig["cluster_samples"] = rig["cluster_samples"][:1]
    out, report = suggest(rig)
    assert [(s.part, s.joint) for s in report.suggested] == [("arm", "hand")]
    clusters = out["parts"][0]["clusters"]
    assert clusters[0] == rig["parts"][0]["clusters"][0]
    assert clusters[1]["name"] == "hand"
    assert out["cluster_samples"][0] == rig["cluster_samples"][0]
    assert {k: out["poses"][k] for k in rig["poses"]} == rig["poses"]
    assert out["psd_shapes"] == rig["psd_shapes"]
    formats.parse_rig(out)


def test_an_existing_pose_equal_to_a_suggested_one_is_reused():
    rig = bare(cylinder())
    rig["poses"] = {"bend90": {"lower": {"rotation": 90}}}
    out, report = suggest(rig)
    assert list(out["poses"]) == ["bend90", "lower-90"]
    assert report.new_poses == ["lower-90"]
    assert [s["pose"] for s in out["cluster_samples"]] == ["bend90", "lower-90"]


def test_a_part_without_a_joint_band_gets_nothing_and_is_named():
    rig = bare(figure())
    out, report = suggest(rig)
    assert report.no_band == ["torso", "head"]
    assert "no joint band in torso, head" in report.summary()
    assert [s.part for s in report.suggested] == ["l_leg", "r_leg", "l_arm", "r_arm"]
    torso = next(p for p in out["parts"] if p["name"] == "torso")
    assert "clusters" not in torso
    # The shipped figure's hand-made clusters are the same vertices.
    made = {p["name"]: p["clusters"][0]["vertices"] for p in figure()["parts"] if "clusters" in p}
    assert {s.part: list(s.vertices) for s in report.suggested} == made


def test_only_the_parts_asked_for():
    out, report = suggest(bare(figure()), parts=["l_arm", "torso"])
    assert [s.part for s in report.suggested] == ["l_arm"]
    assert report.no_band == ["torso"]
    with pytest.raises(UsageError, match="--part 'nope'"):
        suggest(bare(figure()), parts=["nope"])


def test_samples_at_the_bends_an_animation_reaches():
    rig = bare(cylinder())
    anim = anim_for(
        {"lower": {"rotation": [{"t": 0, "value": -12}, {"t": 0.5, "value": 38.6}]}}, fps=10
    )
    model = formats.parse_anim(anim, rig=formats.parse_rig(rig))
    out, report = suggest(rig, anim=model)
    assert list(out["poses"]) == ["lower+39"], "whole degrees; the -12 side is skipped"
    assert report.suggested[0].bends == (39,)
    still = anim_for({"lower": {"rotation": [{"t": 0, "value": 10}]}})
    out, report = suggest(rig, anim=formats.parse_anim(still, rig=formats.parse_rig(rig)))
    assert report.suggested == [] and report.unbent == [("arm", "lower")]
    assert "not bent 15 degrees by the animation: arm/lower" in report.summary()


def test_a_bend_beyond_150_degrees_is_an_error_naming_the_joint():
    rig = bare(cylinder())
    anim = anim_for({"lower": {"rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 160}]}})
    model = formats.parse_anim(anim, rig=formats.parse_rig(rig))
    with pytest.raises(InputError, match=r"parts\[0\]: part 'arm', joint 'lower': .*160"):
        suggest(rig, anim=model)
    with pytest.raises(InputError, match="joint 'lower'"):
        suggest(rig, angle=170)
    # A parent's non-uniform scale turns a rotation of 140 into a bend beyond 150.
    squashed = bare(cylinder())
    squashed["bones"][0]["scale"] = [3, 1]
    with pytest.raises(InputError, match="bends the limb by"):
        suggest(squashed, angle=140)


def test_the_suggestion_is_deterministic():
    first = json.dumps(suggest(bare(figure()))[0])
    assert json.dumps(suggest(bare(figure()))[0]) == first


# -- the command line -------------------------------------------------------------


@pytest.fixture
def bare_cylinder(tmp_path) -> Path:
    return write_json(tmp_path / "bare.rig.json", bare(cylinder()))


def test_suggest_writes_a_rig_that_validates_byte_identically(bare_cylinder, tmp_path):
    a, b = tmp_path / "a.rig.json", tmp_path / "sub" / "b.rig.json"
    status, out, err = run(["suggest", str(bare_cylinder), "-o", str(a)])
    assert status == 0, err
    assert out.splitlines() == [
        "arm: joint upper -> lower: cluster 'lower' of vertices 12, 37; "
        "samples at lower+90, lower-90",
        "suggested 1 cluster in 1 part, 2 samples at 2 new poses",
        f"wrote {a}",
    ]
    assert run(["suggest", str(bare_cylinder), "-o", str(b)])[0] == 0
    assert a.read_bytes() == b.read_bytes()
    status, out, err = run(["validate", str(a)])
    assert (status, out.strip()) == (0, f"{a}: ok"), err


def test_suggest_refuses_to_overwrite(bare_cylinder, tmp_path):
    out = tmp_path / "out.rig.json"
    out.write_text("keep")
    status, stdout, err = run(["suggest", str(bare_cylinder), "-o", str(out)])
    assert status == 2 and stdout == "" and "--force" in err
    assert out.read_text() == "keep"
    assert run(["suggest", str(bare_cylinder), "-o", str(out), "--force"])[0] == 0
    assert formats.load_rig(out).parts[0].clusters[0].vertices == [12, 37]
    before = bare_cylinder.read_bytes()
    status, _, err = run(["suggest", str(bare_cylinder), "-o", str(bare_cylinder), "--force"])
    assert status == 2 and "is the input rig" in err
    assert bare_cylinder.read_bytes() == before


def test_dry_run_writes_nothing(bare_cylinder, tmp_path):
    status, out, err = run(["suggest", str(bare_cylinder), "--dry-run"])
    assert status == 0, err
    assert out.splitlines()[-1] == "suggested 1 cluster in 1 part, 2 samples at 2 new poses"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.rig.json"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--part", "nope"], "--part 'nope': the rig has no such part (it has: arm)"),
        (["--angle", "170"], "--angle 170: expected a bend in degrees, > 0 and at most 150"),
        (["--angle", "-5"], "--angle -5"),
        (["--angle", "nan"], "--angle nan"),
        (["--anim", "OTHER"], 'tracks.joint1: unknown bone "joint1"'),
        (["--angle", "45", "--anim", "OTHER"], "--angle and --anim both set the sample bends"),
        ([], "missing -o"),
    ],
)
def test_bad_input_exits_2_with_one_line(bare_cylinder, tmp_path, extra, message):
    other = write_json(
        tmp_path / "other.anim.json",
        anim_for({"joint1": {"rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 90}]}}),
    )
    extra = [str(other) if a == "OTHER" else a for a in extra]
    target = [] if not extra else ["-o", str(tmp_path / "out.rig.json")]
    status, out, err = run(["suggest", str(bare_cylinder), *target, *extra])
    assert status == 2
    assert out == ""
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "out.rig.json").exists()


def test_suggest_with_an_animation(bare_cylinder, tmp_path):
    anim = write_json(
        tmp_path / "anim.json", json.loads((SAMPLES / "cylinder/anim.json").read_text())
    )
    out = tmp_path / "out.rig.json"
    status, stdout, err = run(["suggest", str(bare_cylinder), "--anim", str(anim), "-o", str(out)])
    assert status == 0, err
    assert "samples at lower+135\n" in stdout, "the sample anim never bends below 0"
    assert list(json.loads(out.read_text())["poses"]) == ["lower+135"]


# -- real data -----------------------------------------------------------------------


def test_import_suggest_gives_simpleskin_clusters(tmp_path):
    source = real(SIMPLESKIN)
    status, out, err = run(["import", str(source), "-o", str(tmp_path), "--suggest"])
    assert status == 0, err
    rig = formats.load_rig(tmp_path / "SimpleSkin.rig.json")
    assert [c.vertices for c in rig.parts[0].clusters] == [[3, 8]]
    assert sorted(rig.poses) == ["joint1+90", "joint1-90"]
    assert len(rig.cluster_samples) == 2
    assert "ccm: suggest: suggested 1 cluster in 1 part" in err
    assert out.splitlines()[0] == str(tmp_path / "SimpleSkin.rig.json")


def test_suggested_simpleskin_keeps_more_area_than_lbs():
    from ccm_cli.importers import import_file
    from ccm_cli.pipeline import evaluate_positions

    result = import_file(real(SIMPLESKIN))
    rig, _ = suggest(result.rig)
    model = formats.parse_rig(rig)
    (anim,) = result.animations.values()
    anim = formats.parse_anim(anim, rig=model)

    def worst_area(spec):
        positions = evaluate_positions(model, anim, spec)
        x, y = positions[..., 0], positions[..., 1]
        area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, 1) - y * np.roll(x, -1, 1), axis=1))
        return float((area / area[0]).min())

    assert worst_area("ccm") >= worst_area("lbs")


def test_gbot_clusters_and_parts_without_a_band(tmp_path):
    source = real(GBOT)
    status, _, err = run(["import", str(source), "-o", str(tmp_path), "--suggest"])
    assert status == 0, err
    assert "no joint band in LeftLeg, Head, Chin" in err
    rig = formats.load_rig(tmp_path / "player.rig.json")
    clusters = {p.name: [c.vertices for c in p.clusters] for p in rig.parts if p.clusters}
    assert clusters == {
        "RightArm": [[5, 15], [8, 12]],
        "RightLeg": [[3, 12]],
        "Body": [[7, 15]],
        "LeftArm": [[16], [9, 13]],
    }
