"""The engine's properties from SPEC §2-3, and agreement with a slow
loop-per-vertex implementation of the same formulas (tests/reference.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference
from conftest import BEND_ANIM, SAMPLES, anim_for, at_pose, rig_data, strip_rig

from ccm_cli import formats, splines, transforms
from ccm_cli.geometry import mean_value_coordinates
from ccm_cli.keyframes import Channel, cubic_bezier_ease
from ccm_cli.methods import Chunk
from ccm_cli.model import RigData
from ccm_cli.pipeline import Animator, evaluate_positions, parse_spec
from ccm_cli.posespace import wrap_angle
from ccm_cli.skeleton import Poses

METHODS = ["lbs", "psd", "ccm", "ccm:free_parameter=lbs", "ccm:parameterization=centripetal"]


# -- the rest pose and the samples ---------------------------------------------


@pytest.mark.parametrize("spec", METHODS + ["ccm:tension=0.5", "ccm:parameterization=uniform"])
def test_rest_pose_is_reproduced(spec):
    for rig in (strip_rig(), strip_rig(13, seed=3, interior=True)):
        out = at_pose(rig, {}, spec)
        assert np.abs(out - rig_data(rig).rest).max() < 1e-9


@pytest.mark.parametrize("spec", ["ccm", "ccm:tension=0.5:free_parameter=lbs", "ccm:detail=false"])
def test_ccm_reproduces_cluster_samples_at_their_poses(spec):
    rig = strip_rig()
    for sample in rig["cluster_samples"]:
        out = at_pose(rig, rig["poses"][sample["pose"]], spec)
        for key, target in sample["positions"].items():
            assert np.linalg.norm(out[int(key)] - target) < 1e-9


def test_psd_reproduces_its_shapes_at_their_poses():
    rig = strip_rig()
    for shape in rig["psd_shapes"]:
        out = at_pose(rig, rig["poses"][shape["pose"]], "psd")
        for key, target in shape["positions"].items():
            assert np.linalg.norm(out[int(key)] - target) < 1e-9


def test_samples_on_the_shipped_cylinder():
    rig = formats.load_rig(SAMPLES / "cylinder" / "rig.json")
    anim = formats.load_anim(SAMPLES / "cylinder" / "anim.json", rig=rig)
    data = RigData.from_rig(rig)
    frame = next(
        n
        for n in range(Animator(data, anim).count)
        if abs(Animator(data, anim).poses(np.array([n])).rotation[0, 1] - 90) < 1e-9
    )
    ccm = evaluate_positions(rig, anim, "ccm", [frame])[0]
    psd = evaluate_positions(rig, anim, "psd", [frame])[0]
    lbs = evaluate_positions(rig, anim, "lbs", [frame])[0]
    for samples, out in ((data.cluster_samples, ccm), (data.psd_shapes, psd)):
        at = np.array(samples.pose) == "bend90"
        err = np.linalg.norm(out[samples.vertex[at]] - samples.position[at], axis=1)
        assert err.max() < 1e-9
        # LBS misses the artist's positions: the correction is doing real work.
        assert np.linalg.norm(lbs[samples.vertex[at]] - samples.position[at], axis=1).max() > 1


def test_corrections_vanish_at_rest_with_regularization():
    rig = strip_rig()
    rig["settings"] = {"rbf_regularization": 0.5}
    for spec in ("psd", "ccm"):
        assert np.abs(at_pose(rig, {}, spec) - rig_data(rig).rest).max() < 1e-9
    # ... while a sample is no longer reproduced exactly.
    sample = rig["cluster_samples"][0]
    out = at_pose(rig, rig["poses"][sample["pose"]], "ccm")
    key, target = next(iter(sample["positions"].items()))
    assert np.linalg.norm(out[int(key)] - target) > 1e-6


# -- agreement with the reference implementation ---------------------------------

POSES = [
    {"lower": {"rotation": 45}},
    {"lower": {"rotation": 100}, "hand": {"rotation": -30}},
    {"upper": {"rotation": 20, "translation": [4, -7]}, "lower": {"rotation": 60}},
    {"lower": {"rotation": 170, "scale": [1.2, 0.8]}, "hand": {"translation": [3, 3]}},
    {"lower": {"rotation": -185}},
]


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"tension": 0.5},
        {"tension": -1, "parameterization": "uniform"},
        {"tension": 0, "parameterization": "centripetal", "free_parameter": "lbs"},
        {"detail": False},
        {"rbf_width": 0.8, "rbf_regularization": 0.1},
        {"pose_space": "global"},
        {"pose_space": "global", "tension": 0.5, "rbf_width": 0.8},
    ],
)
def test_ccm_matches_reference(pose, settings):
    rig = strip_rig(11, seed=5, interior=True)
    spec = "ccm" + "".join(f":{k}={str(v).lower()}" for k, v in settings.items())
    ours = at_pose(rig, pose, spec)
    theirs = reference.ccm(rig, pose, settings)
    assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig)


@pytest.mark.parametrize("pose", POSES)
def test_lbs_and_psd_match_reference(pose):
    rig = strip_rig(11, seed=7, interior=True)
    assert np.abs(at_pose(rig, pose, "lbs") - reference.lbs(rig, pose)).max() < 1e-9
    assert np.abs(at_pose(rig, pose, "psd") - reference.psd(rig, pose)).max() < 1e-9
    ours = at_pose(rig, pose, "psd:rbf_width=0.5")
    assert np.abs(ours - reference.psd(rig, pose, {"rbf_width": 0.5})).max() < 1e-9
    ours = at_pose(rig, pose, "psd:pose_space=global")
    assert np.abs(ours - reference.psd(rig, pose, {"pose_space": "global"})).max() < 1e-9


# -- skeleton and transforms ----------------------------------------------------


def test_hierarchy_with_rotated_scaled_translated_parents():
    rig = strip_rig()
    rig["bones"][0].update({"x": 7, "y": -3, "rotation": 30, "scale": [2, 0.5]})
    data = rig_data(rig)
    pose = {"upper": {"rotation": 10, "translation": [1, 2], "scale": [1.5, 1]}}
    poses = Poses.rest(1, 3)
    poses.rotation[0, 0] = 10
    poses.translation[0, 0] = [1, 2]
    poses.scale[0, 0] = [1.5, 1]
    ours = data.skeleton.world(poses)[0]
    theirs = reference.world_matrices(rig, pose)
    for name, i in data.bone_index.items():
        assert np.allclose(ours[i], theirs[name], atol=1e-12)
    # The hand's world matrix is the product down the chain.
    upper = transforms.trs(8, -1, 40, 3, 0.5)
    lower = transforms.trs(100, 0, -5, 1, 1)
    hand = transforms.trs(100, 0, 0, 1.1, 0.9)
    assert np.allclose(ours[data.bone_index["hand"]], upper @ lower @ hand)


def test_bones_listed_children_first():
    rig = strip_rig()
    rig["bones"] = rig["bones"][::-1]
    data = rig_data(rig)
    assert data.skeleton.names == ["upper", "lower", "hand"]
    pose = POSES[1]
    assert np.abs(at_pose(rig, pose, "ccm") - reference.ccm(rig, pose)).max() < 1e-9


def test_rigid_vertices_move_rigidly():
    rig = strip_rig()
    data = rig_data(rig)
    pose = {"upper": {"rotation": 33, "translation": [5, 1]}, "lower": {"rotation": 70}}
    world = reference.world_matrices(rig, pose)
    bind = reference.world_matrices(rig, {})
    shaped = {int(k) for shape in rig["psd_shapes"] for k in shape["positions"]}
    for spec in ("lbs", "ccm", "psd"):
        out = at_pose(rig, pose, spec)
        for i, w in enumerate(rig["parts"][0]["weights"]):
            # (A PSD shape may sculpt a rigid vertex: those are PSD's to move.)
            if list(w.values()) == [1] and not (spec == "psd" and i in shaped):
                (bone,) = w
                rigid = world[bone] @ np.linalg.inv(bind[bone]) @ [*data.rest[i], 1]
                assert np.allclose(out[i], rigid[:2], atol=1e-9)
    # Rigid motion keeps distances between two vertices of one bone.
    out = at_pose(rig, pose, "ccm")
    assert math.isclose(
        np.linalg.norm(out[0] - out[1]), np.linalg.norm(data.rest[0] - data.rest[1])
    )


def test_inverse_affine():
    m = transforms.trs(3, -2, 37, 2, 0.25)
    assert np.allclose(transforms.inverse_affine(m) @ m, np.eye(3))
    assert transforms.is_singular(transforms.trs(0, 0, 10, 0, 1))
    assert not transforms.is_singular(transforms.trs(0, 0, 10, 1e-3, 1e-3))


# -- splines ----------------------------------------------------------------------


def _loop_windows(pts):
    """Every segment's window of a closed spline through ``pts`` (F, m, 2), as
    the engine builds them: planes (2, F, m, 4)."""
    m = pts.shape[1]
    return pts.transpose(2, 0, 1)[:, :, splines.window_indices(np.arange(m), m)]


def _segment_points(ends, u, *, derivative=False):
    """The segments of ``ends`` (2, F, S, 4) at ``u`` (every segment at every
    u) both ways the engine evaluates them: by the basis matrices at fixed u,
    and by the power-basis cubics; each (2, F, S, len(u))."""
    _, f, n_seg, _ = ends.shape
    segment = np.repeat(np.arange(n_seg), len(u))
    fractions = np.tile(u, n_seg)
    matrix = splines.basis_matrix(segment, fractions, n_seg, derivative=derivative)
    by_matrix = (ends.reshape(2 * f, 4 * n_seg) @ matrix).reshape(2, f, n_seg, len(u))
    coefficients = splines.power_coefficients(ends)
    u_frames = np.broadcast_to(fractions, (f, len(fractions)))
    points, slope = splines.evaluate(coefficients, segment, u_frames, derivative=derivative)
    by_cubic = (slope if derivative else points).reshape(2, f, n_seg, len(u))
    return by_matrix, by_cubic


def test_hermite_interpolates_its_ends_and_tangents():
    ends = np.random.default_rng(1).normal(size=(2, 3, 5, 4))  # P_a, P_b, h m_a, h m_b
    u = np.array([0.0, 1.0])
    for form in _segment_points(ends, u):
        assert np.allclose(form[..., 0], ends[..., 0]) and np.allclose(form[..., 1], ends[..., 1])
    for form in _segment_points(ends, u, derivative=True):
        assert np.allclose(form[..., 0], ends[..., 2]) and np.allclose(form[..., 1], ends[..., 3])


def test_basis_matrices_and_cubics_agree():
    ends = np.random.default_rng(4).normal(size=(2, 3, 5, 4))
    u = np.linspace(0, 1, 9)
    for derivative in (False, True):
        by_matrix, by_cubic = _segment_points(ends, u, derivative=derivative)
        assert np.allclose(by_matrix, by_cubic, rtol=0, atol=1e-12)


def test_uniform_knots_with_zero_tension_is_catmull_rom():
    pts = np.random.default_rng(2).normal(size=(1, 7, 2))
    windows = _loop_windows(pts)
    spacing = splines.window_spacings(windows, alpha=splines.ALPHA["uniform"])
    assert np.allclose(spacing, 1.0)
    assert np.allclose(splines.knot_spacings(pts, alpha=splines.ALPHA["uniform"]), 1.0)
    m = splines.tangents(windows, spacing, tension=0.0)  # (2, F, S, 2)
    assert np.allclose(m[..., 0].transpose(1, 2, 0), (np.roll(pts, -1, 1) - np.roll(pts, 1, 1)) / 2)
    # The classic Catmull-Rom matrix form of the segment from P1 to P2.
    p0, p1, p2, p3 = pts[0, :4]
    u = np.array([0.25, 0.5, 0.8])
    ends = splines.hermite_ends(windows, spacing, tension=0.0)
    for form in _segment_points(ends, u):
        for k, t in enumerate(u):
            classic = 0.5 * (
                2 * p1
                + (-p0 + p2) * t
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3
            )
            assert np.allclose(form[:, 0, 1, k], classic)


def test_chord_and_centripetal_knots():
    pts = np.array([[[0.0, 0], [3, 4], [3, 0], [3, 0]]])
    chord = splines.knot_spacings(pts, alpha=1.0)
    centripetal = splines.knot_spacings(pts, alpha=0.5)
    # |P1-P0| = 5, |P2-P1| = 4, |P3-P2| = 0 (replaced by the mean of the rest), |P0-P3| = 3.
    assert np.allclose(chord, [[5, 4, 4, 3]])
    mean = (5**0.5 + 2 + 3**0.5) / 3
    assert np.allclose(centripetal, [[5**0.5, 2, mean, 3**0.5]])
    assert np.allclose(splines.knot_spacings(np.zeros((1, 4, 2)), alpha=1.0), 1.0)
    # Within the windows the zero stays, for the engine to replace.
    windows = _loop_windows(pts)
    assert np.allclose(splines.window_spacings(windows, alpha=1.0)[0, 0], [3, 5, 4])
    assert np.allclose(splines.window_spacings(windows, alpha=1.0)[0, 2], [4, 0, 3])
    assert np.allclose(splines.window_spacings(windows, alpha=0.5)[0, 1], [5**0.5, 2, 0])


def test_paper_tangent_not_barry_goldman():
    pts = np.array([[[0.0, 0], [1, 0], [1, 5], [0, 5]]])
    windows = _loop_windows(pts)
    spacing = splines.window_spacings(windows, alpha=1.0)
    m = splines.tangents(windows, spacing, tension=-0.5)
    # m_1 = 1.5 (P2 - P0) / (t2 - t0) with t2 - t0 = 1 + 5: segment 1 starts at P1.
    assert np.allclose(m[:, 0, 1, 0], 1.5 * (np.array([1, 5]) - [0, 0]) / 6)
    assert np.allclose(m[:, 0, 0, 1], m[:, 0, 1, 0])  # and segment 0 ends there


def test_tension_per_fixed_point():
    pts = np.random.default_rng(5).normal(size=(3, 6, 2))
    windows = _loop_windows(pts)
    spacing = splines.window_spacings(windows, alpha=1.0)
    scalar = splines.hermite_ends(windows, spacing, tension=-0.5)
    # An array of the same q is the scalar, bit for bit.
    same = splines.hermite_ends(windows, spacing, tension=np.full((6, 2), -0.5))
    assert same.tobytes() == scalar.tobytes()
    # q at point 2 alone (the end of segment 1, the start of segment 2) moves
    # only the tangents there.
    q = np.full((6, 2), -0.5)
    q[1, 1] = q[2, 0] = 0.5
    ends = splines.hermite_ends(windows, spacing, tension=q)
    changed = np.any(ends != scalar, axis=(0, 1))  # (S, 4)
    expected = np.zeros((6, 4), dtype=bool)
    expected[1, 3] = expected[2, 2] = True
    assert np.array_equal(changed, expected)
    assert np.allclose(ends[..., 2, 2], scalar[..., 2, 2] * (1 - 0.5) / (1 + 0.5))


def _cylinder_run(spec: str) -> np.ndarray:
    rig = formats.load_rig(SAMPLES / "cylinder" / "rig.json")
    anim = formats.load_anim(SAMPLES / "cylinder" / "anim.json", rig=rig)
    return evaluate_positions(rig, anim, spec)


def _scaled(function, factor):
    return lambda *args, **kwargs: function(*args, **kwargs) * factor


@pytest.mark.parametrize(
    ("name", "spec", "perturb"),
    [
        ("tangents", "ccm", lambda f: _scaled(f, 1.5)),
        ("tangents", "ccm:free_parameter=lbs", lambda f: _scaled(f, 1.5)),
        ("tangents", "ccm", lambda f: lambda w, s, *, tension: f(w, s, tension=-tension)),
        ("hermite_ends", "ccm", lambda f: _scaled(f, 1.01)),
        (
            "window_spacings",
            "ccm:parameterization=centripetal",
            lambda f: lambda w, *, alpha: f(w, alpha=alpha / 2),
        ),
        ("hermite_basis", "ccm", lambda f: _scaled(f, 1.01)),
        ("hermite_basis_derivative", "ccm", lambda f: lambda u: f(u)[:, ::-1]),
        ("power_coefficients", "ccm:free_parameter=lbs", lambda f: _scaled(f, 1.01)),
        (
            "evaluate",
            "ccm:free_parameter=lbs",
            lambda f: lambda *a, **k: tuple(x * 1.01 for x in f(*a, **k)),
        ),
    ],
)
def test_the_engine_runs_the_spline_functions_the_tests_test(monkeypatch, name, spec, perturb):
    """Perturbing a function of `splines` changes CCM on the shipped cylinder
    and leaves LBS alone: the property tests above test the engine's spline."""
    ccm, lbs = _cylinder_run(spec), _cylinder_run("lbs")
    monkeypatch.setattr(splines, name, perturb(getattr(splines, name)))
    assert np.abs(_cylinder_run(spec) - ccm).max() > 1e-3
    assert _cylinder_run("lbs").tobytes() == lbs.tobytes()


def _cylinder_bulge(spec: str) -> float:
    """How far the free vertices of the bent cylinder stand off the chords
    between the fixed vertices around them: larger is rounder."""
    rig = formats.load_rig(SAMPLES / "cylinder" / "rig.json")
    data = RigData.from_rig(rig)
    poses = Poses.rest(1, data.skeleton.n)
    poses.rotation[0, data.bone_index["lower"]] = 60
    out = parse_spec(spec).build(data).evaluate(Chunk(data, poses, np.array([0])))[0]
    fixed = np.nonzero(data.kinds != 1)[0]
    total = 0.0
    for v in np.nonzero(data.kinds == 1)[0]:
        a = fixed[fixed < v].max() if np.any(fixed < v) else fixed.max()
        b = fixed[fixed > v].min() if np.any(fixed > v) else fixed.min()
        chord = out[b] - out[a]
        rel = out[v] - out[a]
        total += abs(chord[0] * rel[1] - chord[1] * rel[0]) / np.linalg.norm(chord)
    return total


def test_rounder_elbows_as_tension_decreases():
    bulge = [_cylinder_bulge(f"ccm:detail=false:tension={q}") for q in (0.5, 0, -0.5, -1)]
    assert bulge == sorted(bulge)
    assert bulge[-1] > bulge[0] * 1.5


# -- keyframes ---------------------------------------------------------------------


class _Key:
    def __init__(self, t, value, curve="linear"):
        self.t, self.value, self.curve = t, value, curve


def test_linear_step_and_hold():
    ch = Channel.from_keys([_Key(0, 0), _Key(1, 10, "step"), _Key(2, 20), _Key(3, 0)])
    got = ch.sample(np.array([-1, 0, 0.5, 1, 1.5, 1.999, 2, 2.5, 3, 9]))[:, 0]
    assert np.allclose(got, [0, 0, 5, 10, 10, 10, 20, 10, 0, 0])


def test_bezier_easing():
    x = np.linspace(0, 1, 11)
    # cubic-bezier(0, 0, 1, 1) is the identity; (1/3, 1/3, 2/3, 2/3) too.
    assert np.allclose(cubic_bezier_ease(x, np.tile([0, 0, 1, 1], (11, 1))), x)
    assert np.allclose(cubic_bezier_ease(x, np.tile([1 / 3, 1 / 3, 2 / 3, 2 / 3], (11, 1))), x)
    # CSS ease-in-out is symmetric about the middle and slow at both ends.
    ease = cubic_bezier_ease(x, np.tile([0.42, 0, 0.58, 1], (11, 1)))
    assert np.allclose(ease + ease[::-1], 1)
    assert ease[1] < 0.1 and ease[5] == pytest.approx(0.5)
    ch = Channel.from_keys([_Key(0, 0, [0.42, 0, 0.58, 1]), _Key(2, 100)])
    assert ch.sample(np.array([1.0]))[0, 0] == pytest.approx(50)
    assert ch.sample(np.array([0.2]))[0, 0] < 10


def test_frame_count_and_rotation_without_wrapping():
    anim = formats.parse_anim(
        anim_for(
            {"lower": {"rotation": [{"t": 0, "value": 350}, {"t": 1, "value": 10}]}},
            fps=24,
            duration=1.0,
        )
    )
    data = rig_data(strip_rig())
    animator = Animator(data, anim)
    assert animator.count == 25
    mid = animator.poses(np.array([12])).rotation[0, data.bone_index["lower"]]
    assert mid == pytest.approx(180)
    odd = formats.parse_anim(anim_for({}, fps=10, duration=0.25))
    assert Animator(data, odd).count == 4  # floor(2.5 + 0.5) + 1


# -- pose space -------------------------------------------------------------------


def test_wrapped_angles_and_distance_continuity():
    assert wrap_angle(np.array(math.pi)) == pytest.approx(math.pi)
    assert wrap_angle(np.array(-math.pi)) == pytest.approx(math.pi)
    assert wrap_angle(np.array(3 * math.pi / 2)) == pytest.approx(-math.pi / 2)
    rig = strip_rig()
    a = at_pose(rig, {"lower": {"rotation": 179.999}}, "ccm")
    b = at_pose(rig, {"lower": {"rotation": -179.999}}, "ccm")
    assert np.abs(a - b).max() < 1e-2


def test_mean_value_coordinates_reproduce_linear_functions():
    # A non-convex (L-shaped, not star-shaped from every point) polygon.
    poly = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]], float)
    pts = np.array([[0.5, 0.5], [3.5, 0.5], [0.5, 3.5], [0.9, 0.9]])
    lam = mean_value_coordinates(poly, pts)
    assert np.allclose(lam.sum(1), 1)
    assert np.allclose(lam @ poly, pts)
    on_edge = mean_value_coordinates(poly, np.array([[2.0, 0.0], [4.0, 1.0]]))
    assert np.allclose(on_edge[0], [0.5, 0.5, 0, 0, 0, 0])
    assert np.allclose(on_edge[1], [0, 0, 1, 0, 0, 0])


def test_interior_follows_outline_corrections():
    rig = strip_rig(11, seed=4, interior=True)
    pose = {"lower": {"rotation": 80}}
    out = at_pose(rig, pose, "ccm")
    lbs = at_pose(rig, pose, "lbs")
    n_out = len(rig["parts"][0]["outline"])
    # The interior point at the elbow is moved off LBS, by no more than the
    # outline moves (mean value coordinates of a convex outline are positive).
    moved = np.linalg.norm(out - lbs, axis=1)
    assert moved[n_out + 1] > 1e-3
    assert moved[n_out:].max() <= moved[:n_out].max()


def test_fewer_than_three_fixed_vertices_warns_and_keeps_lbs():
    rig = strip_rig()
    part = rig["parts"][0]
    part["weights"] = [{"upper": 0.5, "lower": 0.5} for _ in part["outline"]]
    part["clusters"] = [{"name": "elbow", "vertices": [4, 13]}]
    rig["cluster_samples"] = [rig["cluster_samples"][0]]
    rig["cluster_samples"][0]["positions"] = {"4": [100, 12]}
    rig["psd_shapes"] = []
    data = rig_data(rig)
    method = parse_spec("ccm").build(data)
    assert any("fewer than 3" in w for w in method.warnings)
    out = at_pose(rig, {"lower": {"rotation": 80}}, "ccm")
    lbs = at_pose(rig, {"lower": {"rotation": 80}}, "lbs")
    free = [i for i in range(len(part["outline"])) if i not in (4, 13)]
    assert np.allclose(out[free], lbs[free])
    assert np.allclose(out[4], [100, 12])


def test_chunked_evaluation_is_bitwise_stable():
    rig = formats.parse_rig(strip_rig())
    anim = formats.parse_anim(anim_for(BEND_ANIM, fps=100, duration=6))
    full = evaluate_positions(rig, anim, "ccm")
    assert full.shape == (601, 18, 2)
    part = evaluate_positions(rig, anim, "ccm", np.arange(300, 420))
    assert np.array_equal(part, full[300:420])


@pytest.mark.parametrize(
    "spec, settings",
    [("ccm", {}), ("ccm:parameterization=centripetal", {"parameterization": "centripetal"})],
)
def test_coincident_fixed_vertices_match_reference(spec, settings):
    # Two coincident rigid vertices give a zero knot spacing, replaced by the
    # mean of the others (SPEC §3).
    rig = strip_rig(11, seed=5)
    outline = rig["parts"][0]["outline"]
    outline[1] = list(outline[0])
    for pose in ({}, {"lower": {"rotation": 60}}):
        ours = at_pose(rig, pose, spec)
        assert np.abs(ours - reference.ccm(rig, pose, settings)).max() < 1e-9 * reference.diag(rig)
