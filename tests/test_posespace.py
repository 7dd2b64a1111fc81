"""Pose-space scope, interpolation and cluster tension (docs/method.md, "Pose
space" and "Cluster tension"): per-cluster pose spaces, the linear
interpolation with hold, each cluster's own tension, their input errors, and
the warning for parts without clusters; against tests/reference.py."""

from __future__ import annotations

import copy
import importlib.util
import json

import numpy as np
import pytest
import reference
from conftest import BEND_ANIM, ROOT, SAMPLES, anim_for, at_pose, rig_data, strip_rig, write_json
from test_cli import run

from ccm_cli import formats
from ccm_cli.methods import REGISTRY, Chunk
from ccm_cli.pipeline import evaluate_positions, parse_spec
from ccm_cli.posespace import Linear, PoseSpace, drivers, interpolations
from ccm_cli.skeleton import Poses


def _make_cylinder():
    spec = importlib.util.spec_from_file_location("mc", ROOT / "samples" / "make_cylinder.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MC = _make_cylinder()
LIMB_Y = {"a": 40.0, "b": -40.0}
LIMB_POSES = {"a45": ("a", 45.0), "a90": ("a", 90.0), "b90": ("b", -90.0)}


def two_limb_rig() -> dict:
    """Two cylinders (samples/make_cylinder.py) hung from one root, ``torso``:
    limb a (``a_upper`` -> ``a_lower``) at y = 40, sampled at 45 and 90
    degrees, limb b at y = -40, sampled at -90; cluster samples and PSD
    shapes (6 vertices) from the ideal bend."""
    xs = MC.stations()
    local = MC.bind_outline(xs)
    top, bottom = MC.cluster_indices(xs)
    psd = MC.psd_indices(xs)
    bones = [{"name": "torso", "parent": None, "length": 50}]
    parts, poses, cluster_samples, psd_shapes = [], {}, [], []
    for limb, y in LIMB_Y.items():
        upper, lower = f"{limb}_upper", f"{limb}_lower"
        bones += [
            {"name": upper, "parent": "torso", "x": 0, "y": y, "length": 100},
            {"name": lower, "parent": upper, "x": 100, "y": 0, "length": 100},
        ]
        weights = [
            {{"upper": upper, "lower": lower}[k]: v for k, v in MC.weight_map(float(x)).items()}
            for x, _ in local
        ]
        outline = local + [0.0, y]
        parts.append(
            {
                "name": f"arm_{limb}",
                "outline": outline.tolist(),
                "weights": weights,
                "clusters": [{"name": f"elbow_{limb}", "vertices": [top, bottom]}],
            }
        )
        for pose, (which, angle) in LIMB_POSES.items():
            if which != limb:
                continue
            poses[pose] = {lower: {"rotation": angle}}

            def at(indices, angle=angle, y=y):
                ideal = MC.ideal_bend(local[indices], angle) + [0.0, y]
                return {str(i): p.tolist() for i, p in zip(indices, ideal, strict=True)}

            cluster_samples.append(
                {"pose": pose, "part": f"arm_{limb}", "positions": at([top, bottom])}
            )
            psd_shapes.append({"pose": pose, "part": f"arm_{limb}", "positions": at(psd)})
    return {
        "format": "ccm-rig",
        "version": 1,
        "name": "two-limbs",
        "bones": bones,
        "parts": parts,
        "poses": poses,
        "cluster_samples": cluster_samples,
        "psd_shapes": psd_shapes,
    }


def cylinder_dict() -> dict:
    return json.loads((SAMPLES / "cylinder" / "rig.json").read_text())


def figure_dict() -> dict:
    return json.loads((SAMPLES / "figure" / "rig.json").read_text())


def sweep(bone: str, angles, *, fps: float = 1.0) -> dict:
    """An animation with ``bone`` at ``angles`` (degrees), one a frame."""
    keys = [{"t": i / fps, "value": float(a)} for i, a in enumerate(angles)]
    return anim_for({bone: {"rotation": keys}}, fps=fps, duration=(len(angles) - 1) / fps)


def positions(rig: dict, anim: dict, spec: str) -> np.ndarray:
    return evaluate_positions(formats.parse_rig(rig), formats.parse_anim(anim), spec)


# -- drivers ------------------------------------------------------------------------


def test_drivers_are_the_paths_below_the_lowest_common_ancestor():
    #   0 -> 1 -> 2 -> 3      4 -> 5
    #        1 -> 6
    parent = np.array([-1, 0, 1, 2, -1, 4, 1])
    assert drivers(parent, [1, 2]).tolist() == [2]  # LCA 1 excluded
    assert drivers(parent, [1, 3]).tolist() == [2, 3]  # the path down to 3
    assert drivers(parent, [3, 6]).tolist() == [2, 3, 6]  # LCA 1: both branches
    assert drivers(parent, [2]).tolist() == [2]  # one bone: itself
    assert drivers(parent, [0, 1, 2]).tolist() == [1, 2]
    assert drivers(parent, [3, 5]).tolist() == [0, 1, 2, 3, 4, 5]  # two trees: from the roots


def test_the_figures_clusters_are_driven_by_their_own_joint():
    rig = rig_data(figure_dict())
    ccm = parse_spec("ccm").build(rig)
    spaces = [scope.interpolation.space for scope in ccm.pose_weights.scopes]
    names = sorted(rig.skeleton.names[b] for space in spaces for b, _ in space.channels)
    assert names == ["l_forearm", "l_shin", "r_forearm", "r_shin"]
    assert all(len(space.channels) == 1 for space in spaces)


# -- per-cluster and global ---------------------------------------------------------


@pytest.mark.parametrize("method", ["ccm", "psd"])
def test_per_cluster_equals_global_on_a_one_joint_rig(method):
    """The cylinder with a second cluster and every sample naming both."""
    rig = cylinder_dict()
    part = rig["parts"][0]
    part["clusters"].append({"name": "near", "vertices": [10, 39]})
    for sample in rig["cluster_samples"]:
        sample["positions"].update({"10": part["outline"][10], "39": part["outline"][39]})
    rig["cluster_samples"].append(
        {
            "pose": "bend45",
            "part": "arm",
            "positions": {k: part["outline"][int(k)] for k in ("10", "39", "12", "37")},
        }
    )
    anim = sweep("lower", range(0, 151, 10))
    ours = positions(rig, anim, method)
    other = positions(rig, anim, f"{method}:pose_space=global")
    assert np.abs(ours - other).max() < 1e-12
    data = rig_data(rig)
    assert len(parse_spec(method).build(data).pose_weights.scopes) == 1


@pytest.mark.parametrize("method", ["ccm", "psd"])
def test_the_shipped_cylinder_is_the_same_in_both_scopes(method):
    rig = cylinder_dict()
    anim = formats.load_anim(SAMPLES / "cylinder" / "anim.json").model_dump()
    ours = positions(rig, anim, method)
    assert np.array_equal(ours, positions(rig, anim, f"{method}:pose_space=global"))


@pytest.mark.parametrize("method", ["ccm", "psd", "ccm:interpolation=linear"])
def test_a_limb_does_not_see_an_unrelated_limb(method):
    """Limb a's vertices are bit-identical whatever limb b does under
    per_cluster; under global, bending b moves them."""
    rig = two_limb_rig()
    data = rig_data(rig)
    arm_a = data.parts[0].vertices
    b_angles = [0, -30, -90, -135, 170, 45]
    for a in (30, 45, 70, 90, 120):
        seen = [
            at_pose(rig, {"a_lower": {"rotation": a}, "b_lower": {"rotation": b}}, method)[arm_a]
            for b in b_angles
        ]
        assert all(np.array_equal(seen[0], s) for s in seen[1:]), a
    if "linear" not in method:
        glob = method + ":pose_space=global"
        seen = [
            at_pose(rig, {"a_lower": {"rotation": 70}, "b_lower": {"rotation": b}}, glob)[arm_a]
            for b in (0, -90)
        ]
        assert np.abs(seen[0] - seen[1]).max() > 0.1


def test_limb_a_keeps_its_correction_weight_when_limb_b_bends():
    """The measurement of the issue: one pose space drops a's weight."""
    data = rig_data(two_limb_rig())
    poses = Poses.rest(2, data.skeleton.n)
    poses.rotation[:, data.bone_index["a_lower"]] = 90
    poses.rotation[1, data.bone_index["b_lower"]] = -90
    for scope, drop in (("per_cluster", False), ("global", True)):
        ccm = parse_spec(f"ccm:pose_space={scope}").build(data)
        weights = ccm.pose_weights
        k = weights.names.index("a90")
        scope_a = weights.scopes[weights.group_scope[0]]
        col = list(scope_a.poses).index(k)
        c = weights.weights(poses)[weights.group_scope[0]][:, col]
        assert c[0] == pytest.approx(1, abs=1e-12)
        assert (c[1] < 0.9) == drop, (scope, c)


@pytest.mark.parametrize("scope", ["per_cluster", "global"])
@pytest.mark.parametrize("interpolation", ["gaussian", "linear"])
def test_samples_are_reproduced_at_their_poses(scope, interpolation):
    for rig in (two_limb_rig(), figure_dict()):
        if interpolation == "linear" and scope == "global":
            continue  # several joints in one space: refused (below)
        spec = f":pose_space={scope}:interpolation={interpolation}"
        for field, method in (("cluster_samples", "ccm"), ("psd_shapes", "psd")):
            for sample in rig[field]:
                part = next(p for p in rig_data(rig).parts if p.name == sample["part"])
                out = at_pose(rig, rig["poses"][sample["pose"]], method + spec)
                for key, target in sample["positions"].items():
                    assert np.linalg.norm(out[part.start + int(key)] - target) < 1e-9


POSES = [
    {"a_lower": {"rotation": 60}, "b_lower": {"rotation": -120}},
    {"a_lower": {"rotation": 135}, "b_lower": {"rotation": 20}},
    {"a_lower": {"rotation": -30}, "torso": {"rotation": 25, "translation": [3, -2]}},
    {"a_lower": {"rotation": 200}, "b_lower": {"rotation": -45}, "a_upper": {"rotation": 10}},
]
SETTINGS = [
    {},
    {"pose_space": "global"},
    {"interpolation": "linear"},
    {"interpolation": "linear", "tension": 0.3},
    {"rbf_width": 0.7, "pose_space": "global"},
]


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("settings", SETTINGS)
def test_two_limbs_match_reference(pose, settings):
    rig = two_limb_rig()
    rig["parts"][1]["clusters"][0]["tension"] = 0.25
    for method in ("ccm", "psd"):
        keys = REGISTRY[method].settings_keys
        own = {k: v for k, v in settings.items() if k in keys}
        ours = at_pose(rig, pose, method + "".join(f":{k}={v}" for k, v in own.items()))
        theirs = getattr(reference, method)(rig, pose, own)
        assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig), method


# -- linear ---------------------------------------------------------------------


def _linear(angles_deg):
    space = PoseSpace([(0, "rotation")], 1.0, ["j"])
    points = np.radians(np.asarray(angles_deg, dtype=float))[:, None]
    return Linear.build(space, points, [f"s{i}" for i in range(len(angles_deg))])


def _at(angles_deg) -> Poses:
    poses = Poses.rest(len(angles_deg), 1)
    poses.rotation[:, 0] = angles_deg
    return poses


def test_linear_weights_are_a_partition_of_unity_that_holds():
    lin = _linear([90, 135, -60])
    x = np.linspace(-179.5, 180, 1440)
    c = lin.weights(_at(x))
    assert c.min() >= 0 and c.max() <= 1
    assert np.abs(c.sum(axis=1) - 1).max() < 1e-15
    # Exact at each point (column 0 is rest).
    c_points = lin.weights(_at([0, 90, 135, -60]))
    assert np.array_equal(c_points, np.eye(4))
    # Past the last sample on either side the outermost holds.
    assert np.array_equal(lin.weights(_at([140, 170, 180])), np.tile([0, 0, 1.0, 0], (3, 1)))
    assert np.array_equal(lin.weights(_at([-61, -120, -179])), np.tile([0, 0, 0, 1.0], (3, 1)))
    # Between rest and 90 only those two, linearly.
    assert lin.weights(_at([30]))[0] == pytest.approx([2 / 3, 1 / 3, 0, 0])
    # Rotations wrap: 450 is 90.
    assert np.array_equal(lin.weights(_at([450])), lin.weights(_at([90])))


def test_a_sample_beyond_the_last_leaves_earlier_poses_unchanged():
    old, new = _linear([45, 90]), _linear([45, 90, 135])
    below = np.linspace(-90, 90, 181)
    assert np.array_equal(new.weights(_at(below))[:, :3], old.weights(_at(below)))
    assert not new.weights(_at(below))[:, 3].any()
    assert not np.array_equal(new.weights(_at([100])), old.weights(_at([100])))


def test_linear_holds_the_cylinders_sample_past_it():
    """Past bend90 the cylinder's sample keeps weight 1 under linear; under the
    Gaussian its weight fades."""
    data = rig_data(cylinder_dict())
    poses = Poses.rest(4, data.skeleton.n)
    poses.rotation[:, data.bone_index["lower"]] = [90, 110, 135, 150]
    for interpolation in ("linear", "gaussian"):
        (c,) = (
            parse_spec(f"ccm:interpolation={interpolation}").build(data).pose_weights.weights(poses)
        )
        if interpolation == "linear":
            assert np.array_equal(c[:, 0], [1, 1, 1, 1])
        else:
            assert c[0, 0] == pytest.approx(1) and c[2, 0] < 0.9 and c[3, 0] < 0.75


def test_linear_beats_the_gaussian_between_two_samples():
    """Samples at 90 and 135: the Gaussian gives the 135 sample a negative
    weight at 60; the linear weights stay in [0, 1]."""
    rig = two_limb_rig()
    rig["poses"]["a45"] = {"a_lower": {"rotation": 135}}  # samples at 90 and 135
    data = rig_data(rig)
    poses = Poses.rest(1, data.skeleton.n)
    poses.rotation[0, data.bone_index["a_lower"]] = 60
    for interpolation, negative in (("gaussian", True), ("linear", False)):
        ccm = parse_spec(f"ccm:interpolation={interpolation}").build(data)
        weights = ccm.pose_weights
        c = weights.weights(poses)[weights.group_scope[0]][0]
        assert (c.min() < -0.1) == negative, (interpolation, c)


# -- cluster tension ------------------------------------------------------------------


@pytest.mark.parametrize("spec", ["ccm", "ccm:tension=0.5", "ccm:free_parameter=lbs:tension=-1"])
def test_a_cluster_tension_equal_to_the_methods_changes_nothing(spec):
    rig = cylinder_dict()
    anim = sweep("lower", range(0, 151, 15))
    plain = positions(rig, anim, spec)
    q = parse_spec(spec).settings(rig_data(rig))["tension"]
    rig["parts"][0]["clusters"][0]["tension"] = q
    assert np.array_equal(positions(rig, anim, spec), plain)
    rig["parts"][0]["clusters"][0]["tension"] = 0.0 if q != 0 else 0.5
    assert np.abs(positions(rig, anim, spec) - plain).max() > 0.01


@pytest.mark.parametrize("pose", [{"lower": {"rotation": 100}, "hand": {"rotation": -30}}])
@pytest.mark.parametrize("tensions", [(0.0, None), (0.8, -1.0)])
def test_cluster_tension_matches_reference(pose, tensions):
    rig = strip_rig(11, seed=5, interior=True)
    for cluster, q in zip(rig["parts"][0]["clusters"], tensions, strict=True):
        if q is not None:
            cluster["tension"] = q
    for spec, settings in (
        ("ccm", {}),
        (
            "ccm:detail=false:parameterization=uniform",
            {"detail": False, "parameterization": "uniform"},
        ),
    ):
        ours = at_pose(rig, pose, spec)
        assert np.abs(ours - reference.ccm(rig, pose, settings)).max() < 1e-9 * reference.diag(rig)


def test_cluster_tension_moves_the_first_fold_of_the_cylinder():
    """q = 0 at the cluster alone: the shipped cylinder first folds later."""
    import shapely

    rig = cylinder_dict()
    angles = list(range(100, 181, 5))

    def first_fold(r):
        out = positions(r, sweep("lower", angles), "ccm")
        bad = [
            a
            for a, p in zip(angles, out, strict=True)
            if not shapely.is_simple(shapely.linearrings(p))
        ]
        return bad[0]

    plain = first_fold(rig)
    rig["parts"][0]["clusters"][0]["tension"] = 0.0
    assert plain == 135 and first_fold(rig) == 155


# -- bad input ---------------------------------------------------------------------


def refused(tmp_path, rig: dict, spec: str, anim: dict | None = None) -> str:
    """``ccm deform`` exits 2 with one line and writes nothing; the line."""
    out = tmp_path / "out"
    args = [
        str(write_json(tmp_path / "rig.json", rig)),
        str(write_json(tmp_path / "anim.json", anim or anim_for(BEND_ANIM))),
    ]
    status, _, err = run(["deform", *args, "-o", str(out), "--method", spec])
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert not out.exists()
    return lines[0]


def test_a_sample_that_is_the_rest_pose_for_its_cluster_is_refused(tmp_path):
    """The strip's twist names the wrist's joint (hand); made to move only
    lower, it is the rest pose of the wrist's own pose space."""
    rig = strip_rig()
    rig["poses"]["twist"] = {"lower": {"rotation": 30}}
    line = refused(tmp_path, rig, "ccm")
    assert "rig.json: cluster_samples[1]: cluster 'wrist' of part 'arm':" in line
    assert "the rest pose and pose 'twist' are the same point in its pose space" in line
    assert "bones 'hand'" in line
    # The same rig under one pose space for the whole rig is fine.
    assert np.isfinite(positions(rig, anim_for(BEND_ANIM), "ccm:pose_space=global")).all()


def test_two_samples_at_one_point_of_a_clusters_space_are_refused(tmp_path):
    """Two poses that differ only in the other limb are one point for limb a."""
    rig = two_limb_rig()
    rig["poses"]["a90_b45"] = {"a_lower": {"rotation": 90}, "b_lower": {"rotation": 45}}
    extra = copy.deepcopy(rig["cluster_samples"][1])
    extra["pose"] = "a90_b45"
    rig["cluster_samples"].append(extra)
    shape = copy.deepcopy(rig["psd_shapes"][1])
    shape["pose"] = "a90_b45"
    rig["psd_shapes"].append(shape)
    anim = anim_for({"a_lower": BEND_ANIM["lower"]})
    line = refused(tmp_path, rig, "ccm", anim)
    assert "rig.json: cluster_samples[3]: cluster 'elbow_a' of part 'arm_a':" in line
    assert "pose 'a90' and pose 'a90_b45' are the same point in its pose space" in line
    line = refused(tmp_path, rig, "psd", anim)
    assert "rig.json: psd_shapes[3]: the PSD shapes of part 'arm_a':" in line
    assert "pose 'a90' and pose 'a90_b45'" in line


@pytest.mark.parametrize(
    "spec, path, group",
    [
        ("ccm:interpolation=linear", "parts[0].clusters[1]", "cluster 'wrist' of part 'arm'"),
        ("psd:interpolation=linear", "psd_shapes[0]", "the PSD shapes of part 'arm'"),
        (
            "ccm:interpolation=linear:pose_space=global",
            "cluster_samples",
            "the rig's one pose space of cluster_samples",
        ),
    ],
)
def test_linear_on_more_than_one_component_is_refused(tmp_path, spec, path, group):
    line = refused(tmp_path, strip_rig(), spec)
    assert f"rig.json: {path}: {group}: interpolation 'linear' needs a pose space of one" in line
    assert "bone 'hand' rotation" in line and "bone 'hand' translation" in line


def test_linear_in_the_rig_settings_is_refused_the_same_way(tmp_path):
    rig = strip_rig()
    rig["settings"] = {"interpolation": "linear"}
    line = refused(tmp_path, rig, "ccm")
    assert "rig.json: parts[0].clusters[1]: cluster 'wrist'" in line


@pytest.mark.parametrize(
    "edit, path, words",
    [
        (lambda p: p["clusters"][0].update(tension=1.5), "parts[0].clusters[0].tension", "tension"),
        (lambda p: p["clusters"][0].update(tension="0"), "parts[0].clusters[0].tension", "number"),
        (
            lambda p: (
                p["clusters"].append(
                    {"name": "both", "vertices": [p["clusters"][0]["vertices"][0]], "tension": 0.5}
                ),
                p["clusters"][0].update(tension=0),
            ),
            "parts[0].clusters[2].tension",
            'is also in cluster "elbow" (tension 0)',
        ),
    ],
)
def test_bad_cluster_tensions_are_refused(tmp_path, edit, path, words):
    rig = strip_rig()
    edit(rig["parts"][0])
    line = refused(tmp_path, rig, "lbs")
    assert f"rig.json: {path}:" in line and words in line


def test_clusters_that_share_a_vertex_with_one_tension_are_one_group():
    rig = strip_rig()
    clusters = rig["parts"][0]["clusters"]
    clusters.append({"name": "both", "vertices": [clusters[0]["vertices"][0]], "tension": 0.2})
    clusters[0]["tension"] = 0.2
    data = rig_data(rig)
    ccm = parse_spec("ccm").build(data)
    assert len(ccm.pose_weights.scopes) == 2
    pose = {"lower": {"rotation": 100}, "hand": {"rotation": -30}}
    assert np.abs(
        at_pose(rig, pose, "ccm") - reference.ccm(rig, pose)
    ).max() < 1e-9 * reference.diag(rig)


# -- the warning for parts without clusters --------------------------------------------


def test_deform_and_compare_warn_once_per_part_without_clusters(tmp_path):
    rig = two_limb_rig()
    rig["parts"][1]["clusters"] = []
    rig["cluster_samples"] = [s for s in rig["cluster_samples"] if s["part"] == "arm_a"]
    rig["parts"].append(
        {"name": "stiff", "outline": [[0, 0], [5, 0], [0, 5]], "weights": [{"torso": 1}] * 3}
    )
    rig_path = write_json(tmp_path / "rig.json", rig)
    anim = write_json(tmp_path / "anim.json", anim_for({"b_lower": BEND_ANIM["lower"]}))
    for command, methods in (
        ("deform", ["--method", "ccm"]),
        ("compare", ["--methods", "ccm,ccm:tension=0,lbs"]),
    ):
        status, _, err = run(
            [
                command,
                str(rig_path),
                str(anim),
                "-o",
                str(tmp_path / command),
                *methods,
                "--format",
                "csv",
            ]
        )
        assert status == 0, err
        warnings = [line for line in err.splitlines() if "no control cluster" in line]
        assert len(warnings) == 1, err
        assert warnings[0].startswith("ccm: warning: part 'arm_b' has free outline vertices")
        assert "ccm suggest" in warnings[0]
    status, _, err = run(
        [
            "deform",
            str(rig_path),
            str(anim),
            "-o",
            str(tmp_path / "lbs"),
            "--method",
            "lbs",
            "--format",
            "csv",
        ]
    )
    assert status == 0 and "no control cluster" not in err


def test_interpolations_without_samples():
    data = rig_data(cylinder_dict())
    empty = type(data.cluster_samples)([], np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    weights = interpolations(data, empty, [], {"pose_space": "per_cluster"})
    assert weights.names == [] and weights.scopes == [] and weights.space is None
    chunk = Chunk(data, Poses.rest(2, data.skeleton.n), np.arange(2))
    assert weights.weights(chunk.poses) == []
