"""Numerical robustness and input limits.

Degenerate geometry and poses (180-degree bends, zero-length bones, zero
scales, coincident vertices and fixed points, a singular PSD blend at a sample
pose, sample poses at one point of pose space) are either computed, finite, as
SPEC §3 defines, or refused with one line naming the bone, vertex or pose. No
NaN reaches an output file. Inputs beyond sane sizes are refused with the limit
and the environment variable that raises it (`ccm_cli.limits`).
"""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
from conftest import BEND_ANIM, anim_for, strip_rig, write_json
from test_cli import read_csv, run

from ccm_cli import formats, limits, pipeline
from ccm_cli.errors import AnimError, RigError, UsageError

METHODS = ("lbs", "psd", "ccm", "dqs")


def positions(rig: dict, anim: dict, spec: str) -> np.ndarray:
    return pipeline.evaluate_positions(formats.parse_rig(rig), formats.parse_anim(anim), spec)


def deform(tmp_path, rig: dict, anim: dict, spec: str, fmt: str = "csv"):
    """Run ``ccm deform``; (status, one-line stderr, output folder)."""
    out = tmp_path / "out"
    args = [
        str(write_json(tmp_path / "rig.json", rig)),
        str(write_json(tmp_path / "anim.json", anim)),
    ]
    status, _, err = run(["deform", *args, "-o", str(out), "--method", spec, "--format", fmt])
    return status, err, out


def refused(tmp_path, rig, anim, spec) -> str:
    """Assert the clean refusal (exit 2, one line, no output); return the line."""
    status, err, out = deform(tmp_path, rig, anim, spec)
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and lines[0].startswith("ccm: "), err
    assert not out.exists()
    return lines[0]


def rotation(bone: str, *values, duration: float = 1.0) -> dict:
    step = duration / (len(values) - 1)
    keys = [{"t": i * step, "value": v} for i, v in enumerate(values)]
    return {bone: {"rotation": keys}}


def scale(bone: str, value) -> dict:
    return {bone: {"scale": [{"t": 0, "value": [1, 1]}, {"t": 1, "value": list(value)}]}}


# -- computed: finite, as SPEC defines --------------------------------------


@pytest.mark.parametrize("spec", METHODS)
def test_bends_through_180_degrees_are_finite(spec):
    anim = anim_for(rotation("lower", 0, 180, -180, 540), fps=12)
    out = positions(strip_rig(), anim, spec)
    assert np.isfinite(out).all()


def test_pose_space_is_continuous_through_180_degrees():
    rig = strip_rig()
    rig["poses"]["bend"] = {"lower": {"rotation": 179}}
    near = [
        positions(rig, anim_for(rotation("lower", v, v)), "ccm")[0] for v in (179.999, -180.001)
    ]
    assert np.abs(near[0] - near[1]).max() < 1e-2


@pytest.mark.parametrize("spec", METHODS)
def test_zero_length_bones_are_finite(spec):
    rig = strip_rig()
    for bone in rig["bones"]:
        bone["length"] = 0
    rig["bones"][2]["x"] = 0  # the hand starts where the lower bone does
    out = positions(rig, anim_for(BEND_ANIM), spec)
    assert np.isfinite(out).all()


@pytest.mark.parametrize("spec", ["lbs", "psd", "ccm"])
@pytest.mark.parametrize("bone", ["upper", "lower"])
def test_animated_zero_scale_collapses_finitely(spec, bone):
    """Scale 0 on a channel outside pose space is allowed: the part collapses,
    every fixed vertex of the spline at one point (zero knot spacings)."""
    out = positions(strip_rig(), anim_for(scale(bone, [0, 0])), spec)
    assert np.isfinite(out).all()
    if bone == "upper":
        assert np.abs(out[-1] - out[-1, 0]).max() < 1e-9


def test_dqs_refuses_zero_scale_naming_bone_and_frame(tmp_path):
    line = refused(tmp_path, strip_rig(), anim_for(scale("lower", [0, 0])), "dqs")
    assert "anim.json" in line and "frame 1:" in line and "'lower'" in line


def test_zero_scale_on_a_pose_space_channel_is_refused_naming_frame_and_bone(tmp_path):
    rig = strip_rig()
    rig["poses"]["twist"]["hand"]["scale"] = [1.2, 0.8]
    line = refused(tmp_path, rig, anim_for(scale("hand", [0, 1])), "ccm")
    assert "anim.json" in line and re.search(r"frame \d+: bone 'hand'", line), line


def test_zero_bind_scale_on_a_weighted_bone_is_refused(tmp_path):
    rig = strip_rig()
    rig["bones"][1]["scale"] = [0, 1]
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), "lbs")
    assert "rig.json: bones[1]:" in line and "'lower'" in line and "[0, 1]" in line


def test_zero_bind_scale_of_an_ancestor_is_named(tmp_path):
    rig = strip_rig()
    rig["bones"].append({"name": "tip", "parent": "hand", "x": 10})
    rig["bones"][2]["scale"] = [1, 0]
    for w in rig["parts"][0]["weights"]:
        if "hand" in w:
            w["tip"] = w.pop("hand")
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), "lbs")
    assert "bones[3]" in line and "'tip'" in line and "ancestor 'hand'" in line


@pytest.mark.parametrize("spec", METHODS)
def test_zero_bind_scale_on_a_helper_bone_without_weight_is_computed(spec):
    """Found by fuzzing: its NaN inverse times a zero weight made every vertex NaN."""
    rig = strip_rig()
    rig["bones"].append({"name": "helper", "parent": None, "scale": [0, 0]})
    out = positions(rig, anim_for(BEND_ANIM), spec)
    assert np.isfinite(out).all()
    assert np.array_equal(out, positions(strip_rig(), anim_for(BEND_ANIM), spec))


@pytest.mark.parametrize("spec", METHODS)
def test_coincident_vertices_are_finite(spec):
    rig = strip_rig()
    outline = rig["parts"][0]["outline"]
    outline[1] = list(outline[0])  # two rigid (fixed) vertices at one point
    outline[3] = list(outline[2])  # a free vertex on top of its neighbour
    out = positions(rig, anim_for(BEND_ANIM), spec)
    assert np.isfinite(out).all()


@pytest.mark.parametrize("spec", ["ccm", "ccm:free_parameter=lbs", "ccm:parameterization=uniform"])
def test_ccm_rest_pose_survives_coincident_fixed_points(spec):
    rig = strip_rig()
    outline = rig["parts"][0]["outline"]
    outline[1] = list(outline[0])
    rest = np.array(outline)
    out = positions(rig, anim_for({}, duration=0), spec)
    assert np.abs(out[0, : len(rest)] - rest).max() < 1e-9


def test_every_bind_vertex_at_one_point_is_refused(tmp_path):
    rig = strip_rig()
    part = rig["parts"][0]
    part["outline"] = [[5, 5]] * len(part["outline"])
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), "lbs")
    assert "rig.json: parts:" in line and "same point" in line


# -- refused: sample poses --------------------------------------------------


@pytest.mark.parametrize(
    "twist, names",
    [
        ({"lower": {"rotation": 80}}, "pose 'bend' and pose 'twist'"),
        ({"lower": {"rotation": 440}}, "pose 'bend' and pose 'twist'"),  # 440 wraps to 80
        ({"lower": {"rotation": 0}}, "the rest pose and pose 'twist'"),
    ],
)
@pytest.mark.parametrize("spec", ["psd:pose_space=global", "ccm:pose_space=global"])
def test_sample_poses_at_one_point_are_refused_naming_both(tmp_path, spec, twist, names):
    rig = strip_rig()
    rig["poses"]["twist"] = twist
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), spec)
    assert "rig.json" in line and names in line and "same point in pose space" in line


@pytest.mark.parametrize("spec", ["psd", "psd:pose_space=global", "ccm:pose_space=global"])
def test_nearly_coincident_sample_poses_are_refused_naming_them(tmp_path, spec):
    """Distinct, but so close that Phi is singular to working precision: its
    inverse turned the samples into weights of 1e8 before this was checked."""
    rig = strip_rig()
    rig["poses"]["twist"] = {"lower": {"rotation": 80 + 1e-7}}
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), spec)
    assert "rig.json" in line and "pose 'bend' and pose 'twist'" in line
    assert "singular" in line and "rbf_width" in line


@pytest.mark.parametrize("spec", ["psd:rbf_width=1e8", "ccm:rbf_width=1e8"])
def test_an_rbf_width_that_makes_phi_singular_is_refused(tmp_path, spec):
    """Found by probing: a huge width made every phi 1 and numpy.linalg.inv
    raised LinAlgError (a traceback)."""
    line = refused(tmp_path, strip_rig(), anim_for(BEND_ANIM), spec)
    assert "rig.json" in line and "singular" in line and "rbf_width" in line


@pytest.mark.parametrize("spec", ["psd", "psd:pose_space=global", "ccm:pose_space=global"])
def test_regularization_makes_close_poses_computable(spec):
    rig = strip_rig()
    rig["poses"]["twist"] = {"lower": {"rotation": 80 + 1e-7}}
    rig["settings"] = {"rbf_regularization": 0.1}
    out = positions(rig, anim_for(BEND_ANIM), spec)
    assert np.isfinite(out).all() and np.abs(out).max() < 1e3


def _psd_half_turn_rig() -> dict:
    """A PSD shape at a pose where a ½/½ vertex's blend M(X_k) = ½ I + ½ R(180°)
    vanishes: SPEC §3 makes it an input error naming vertex and pose."""
    rig = strip_rig()
    rig["bones"][0]["rotation"] = rig["bones"][1]["rotation"] = 0
    rig["poses"]["bend"] = {"lower": {"rotation": 180}}
    weights = rig["parts"][0]["weights"]
    half = next(i for i, w in enumerate(weights) if w == {"upper": 0.5, "lower": 0.5})
    rig["psd_shapes"][0]["positions"] = {str(half): [100.0, 30.0]}
    return rig, half


def test_psd_refuses_a_blend_matrix_singular_at_its_sample_pose(tmp_path):
    rig, half = _psd_half_turn_rig()
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), "psd")
    assert f"vertex {half}" in line and "'bend'" in line


# -- no NaN or overflow reaches an output file ------------------------------


@pytest.mark.parametrize("spec", ["lbs", "psd", "ccm"])
def test_non_finite_frames_are_refused_before_anything_is_written(tmp_path, monkeypatch, spec):
    monkeypatch.setenv("CCM_MAX_MAGNITUDE", "1e308")
    anim = anim_for({**scale("upper", [1e200, 1e200]), **scale("lower", [1e200, 1e200])})
    line = refused(tmp_path, strip_rig(), anim, spec)
    assert "anim.json: frame" in line and "non-finite" in line


@pytest.mark.parametrize(
    "where, value",
    [
        (("parts", 0, "outline", 0, 0), 1e308),
        (("bones", 0, "x"), -1e10),
        (("settings", "rbf_width"), 1e300),
        (("poses", "bend", "lower", "rotation"), 1e300),
    ],
)
def test_numbers_beyond_the_magnitude_limit_are_refused(tmp_path, where, value):
    rig = strip_rig()
    rig["settings"] = {}
    node = rig
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    line = refused(tmp_path, rig, anim_for(BEND_ANIM), "ccm")
    assert "over the limit of 1000000000; set CCM_MAX_MAGNITUDE to raise it" in line
    assert "rig.json: " + re.sub(r"\.(\d+)", r"[\1]", ".".join(map(str, where))) in line


def test_finite_positions_spanning_the_float_range_are_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("CCM_MAX_MAGNITUDE", "1e308")
    rig = strip_rig()
    rig["parts"][0]["outline"][0] = [-1e308, -1e308]
    rig["parts"][0]["outline"][3] = [1e308, 1e308]
    refused(tmp_path, rig, anim_for(BEND_ANIM), "lbs")


def test_written_csvs_are_finite_at_the_edges_of_the_limits(tmp_path):
    rig = strip_rig()
    rig["parts"][0]["outline"][0] = [-1e9, 1e9]
    anim = anim_for({**rotation("lower", 0, 180, -1e9), **scale("hand", [1e-300, 1e9])})
    status, err, out = deform(tmp_path, rig, anim, "lbs")
    assert status == 0, err
    for path in sorted((out / "lbs").glob("*.csv")):
        assert np.isfinite(read_csv(path)).all(), path.name


# -- limits -----------------------------------------------------------------


def test_limit_defaults_and_variables():
    assert {(lim.env, lim.default) for lim in limits.ALL} == {
        ("CCM_MAX_FILE_MB", 256),
        ("CCM_MAX_VERTICES", 1_000_000),
        ("CCM_MAX_BONES", 10_000),
        ("CCM_MAX_WEIGHTS", 50_000_000),
        ("CCM_MAX_POSES", 1_000),
        ("CCM_MAX_FRAMES", 1_000_000),
        ("CCM_MAX_MAGNITUDE", 1e9),
        ("CCM_MAX_PIXELS", 100_000_000),
    }


def test_too_many_frames_is_refused_with_the_limit_and_variable(tmp_path, monkeypatch):
    anim = anim_for(BEND_ANIM, fps=24, duration=20_000_000 / 24)
    line = refused(tmp_path, strip_rig(), anim, "ccm")
    assert line.endswith(
        "anim.json: duration: 20000001 frames (duration 833333.3333 s at 24 fps), "
        "over the limit of 1000000; set CCM_MAX_FRAMES to raise it"
    ), line
    monkeypatch.setenv("CCM_MAX_FRAMES", "30000000")
    assert formats.parse_anim(anim).fps == 24


@pytest.mark.parametrize("fps, duration", [(1e300, 1e300), (10, 1e308), (1e9, 1e9)])
def test_frame_counts_that_overflow_are_refused(fps, duration):
    with pytest.raises(AnimError, match=r"duration: .* frames .*set CCM_MAX_FRAMES"):
        formats.parse_anim(anim_for({}, fps=fps, duration=duration), file="a.json")


def test_the_frame_limit_counts_as_the_spec_does(monkeypatch):
    monkeypatch.setenv("CCM_MAX_FRAMES", "11")
    formats.parse_anim(anim_for({}, fps=10, duration=1.0))  # floor(10 + 0.5) + 1 = 11
    with pytest.raises(AnimError, match="12 frames"):
        formats.parse_anim(anim_for({}, fps=10, duration=1.05))


def test_ten_million_vertices_are_refused_before_the_models_are_built():
    rig = strip_rig()
    point = [0.0, 0.0]
    rig["parts"][0]["outline"] = [point] * 10_000_000  # one list, many references
    with pytest.raises(RigError) as info:
        formats.parse_rig(rig, file="rig.json")
    assert str(info.value) == (
        "rig.json: parts: 10000000 vertices, over the limit of 1000000; "
        "set CCM_MAX_VERTICES to raise it"
    )


@pytest.mark.parametrize(
    "env, value, message",
    [
        ("CCM_MAX_VERTICES", "10", "parts: 22 vertices, over the limit of 10"),
        ("CCM_MAX_BONES", "2", "bones: 3 bones, over the limit of 2"),
        (
            "CCM_MAX_WEIGHTS",
            "50",
            "parts: 22 vertices × 3 bones = 66 weight entries, over the limit of 50",
        ),
        ("CCM_MAX_POSES", "1", "poses: 2 named poses, over the limit of 1"),
        ("CCM_MAX_MAGNITUDE", "100", "bones[2].x: a number of size 100.5, over the limit of 100"),
    ],
)
def test_each_limit_is_set_by_its_variable(monkeypatch, env, value, message):
    rig = strip_rig(interior=True)
    rig["bones"][2]["x"] = 100.5
    formats.parse_rig(rig)
    monkeypatch.setenv(env, value)
    with pytest.raises(RigError) as info:
        formats.parse_rig(rig, file="rig.json")
    assert str(info.value) == f"rig.json: {message}; set {env} to raise it"


def test_a_bad_limit_variable_is_a_usage_error(tmp_path, monkeypatch, strip_files):
    monkeypatch.setenv("CCM_MAX_FRAMES", "lots")
    with pytest.raises(UsageError, match="CCM_MAX_FRAMES='lots': expected a whole number > 0"):
        limits.FRAMES.value()
    rig, anim = strip_files
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(tmp_path / "out")])
    assert status == 2 and err.count("\n") == 1 and "CCM_MAX_FRAMES" in err
    assert not (tmp_path / "out").exists()


def test_a_file_over_the_size_limit_is_refused_without_reading_it(tmp_path):
    big = tmp_path / "rig.json"
    with open(big, "wb") as fh:
        fh.truncate(300_000_000)  # sparse: no disk, and reading it would take seconds
    with pytest.raises(RigError) as info:
        formats.load_rig(big)
    assert str(info.value) == (
        f"{big}: file of 300 MB, over the limit of 256 MB; set CCM_MAX_FILE_MB to raise it"
    )


def test_a_pipe_is_refused_without_waiting_for_a_writer(tmp_path):
    """A FIFO (or a device) is never read: no hang when nothing writes to it,
    no unbounded read when something does."""
    fifo = tmp_path / "rig.fifo"
    os.mkfifo(fifo)
    with pytest.raises(RigError) as info:
        formats.load_rig(fifo)
    assert str(info.value) == f"{fifo}: cannot read a FIFO; expected a regular file"
    status, _, err = run(["validate", str(fifo)])
    assert status == 2 and "cannot read a FIFO" in err and err.count("\n") == 1


def test_a_small_file_limit_refuses_the_sample(tmp_path, monkeypatch, strip_files):
    monkeypatch.setenv("CCM_MAX_FILE_MB", "0.001")
    rig, anim = strip_files
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(tmp_path / "out")])
    assert status == 2 and "set CCM_MAX_FILE_MB to raise it" in err and "rig.json" in err


@pytest.mark.parametrize("depth", [2_000, 100_000])
def test_deep_nesting_is_refused_in_words(tmp_path, depth):
    path = tmp_path / "rig.json"
    path.write_bytes(b"[" * depth + b"]" * depth)
    with pytest.raises(RigError, match="nested too deeply"):
        formats.load_rig(path)


def test_an_unhashable_format_value_is_refused():
    """Found by fuzzing: ``"format": []`` raised TypeError in the header check."""
    rig = strip_rig()
    rig["format"] = ["ccm-rig"]
    with pytest.raises(RigError, match=r'format: expected "ccm-rig", got an array of 1 item'):
        formats.parse_rig(rig)


def test_weights_near_the_float_range_do_not_crash_the_sum(monkeypatch):
    monkeypatch.setenv("CCM_MAX_MAGNITUDE", "1e308")
    rig = strip_rig()
    rig["parts"][0]["weights"][0] = {"upper": 1e308, "lower": 1e308}
    with pytest.raises(RigError, match=r"weights\[0\]: weights sum to inf"):
        formats.parse_rig(rig)
