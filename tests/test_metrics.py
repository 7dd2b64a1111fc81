"""Metrics of SPEC §7 on shapes whose answers are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccm_cli import formats
from ccm_cli.metrics import Metrics, input_positions, summarize
from ccm_cli.model import RigData
from ccm_cli.skeleton import Poses

SQUARE = [[0, 0], [0, 2], [2, 2], [2, 0]]  # clockwise, area 4, perimeter 8
TRIANGLE = [[10, 0], [13, 0], [10, 4]]  # area 6, perimeter 12


def _rig(**extra) -> RigData:
    rig = {
        "format": "ccm-rig",
        "version": 1,
        "name": "shapes",
        "bones": [{"name": "root"}, {"name": "arm", "parent": "root", "x": 2}],
        "parts": [
            {"name": "square", "outline": SQUARE, "weights": [{"root": 1}] * 4},
            {
                "name": "triangle",
                "outline": TRIANGLE,
                "weights": [{"arm": 1}] * 3,
                "clusters": [{"name": "c", "vertices": [0, 1]}],
                "interior": [[11, 1]],
                "interior_weights": [{"arm": 1}],
            },
        ],
        "poses": {
            "up": {"arm": {"rotation": 90}},
            "moved": {"arm": {"rotation": 90, "translation": [1, 0]}},
        },
        "cluster_samples": [
            {"pose": "up", "part": "triangle", "positions": {"0": [10, 1], "1": [13, 1]}}
        ],
        "psd_shapes": [
            {"pose": "up", "part": "triangle", "positions": {"0": [10, 3]}},
            {"pose": "moved", "part": "square", "positions": {"2": [5, 5]}},
        ],
    }
    rig.update(extra)
    return RigData.from_rig(formats.parse_rig(rig))


def _poses(data: RigData, rotations) -> Poses:
    poses = Poses.rest(len(rotations), data.skeleton.n)
    poses.rotation[:, data.bone_index["arm"]] = rotations
    return poses


def test_bind_pose_is_one_and_simple():
    data = _rig()
    m = Metrics(data)
    r = m.measure(data.rest[None], m.matches(_poses(data, [0.0])))
    assert (r.area_ratio[0], r.perimeter_ratio[0], r.edge_distortion[0]) == (1.0, 1.0, 0.0)
    assert r.simple[0]
    assert math.isnan(r.sample_error[0])


def test_area_and_perimeter_are_summed_over_parts():
    data = _rig()
    m = Metrics(data)
    points = np.stack([data.rest, data.rest.copy(), data.rest * 2.0])
    points[1, 0:4] = (points[1, 0:4] - 1.0) * 3.0 + 1.0  # square scaled by 3 about its centre
    r = m.measure(points, np.zeros((3, 2), dtype=bool))
    np.testing.assert_allclose(r.area_ratio, [1.0, (36 + 6) / 10, 4.0], rtol=1e-12)
    np.testing.assert_allclose(r.perimeter_ratio, [1.0, (24 + 12) / 20, 2.0], rtol=1e-12)
    np.testing.assert_allclose(r.edge_distortion, [0.0, 2.0, 1.0], atol=1e-12)


def test_interior_vertices_do_not_count():
    data = _rig()
    points = data.rest.copy()[None]
    points[0, -1] = [500, 500]
    r = Metrics(data).measure(points, np.zeros((1, 2), dtype=bool))
    assert (r.area_ratio[0], r.perimeter_ratio[0], r.simple[0]) == (1.0, 1.0, True)


def test_area_is_unsigned_and_far_from_the_origin_exact():
    data = _rig()
    m = Metrics(data)
    mirrored = data.rest * [-1.0, 1.0]  # orientation flipped: the same area
    far = data.rest + 1e7
    r = m.measure(np.stack([mirrored, far]), np.zeros((2, 2), dtype=bool))
    np.testing.assert_allclose(r.area_ratio, [1.0, 1.0], rtol=1e-12)


def test_a_crossed_outline_is_not_simple_and_overlapping_parts_are():
    data = _rig()
    m = Metrics(data)
    bowtie = data.rest.copy()
    bowtie[[1, 2]] = bowtie[[2, 1]]
    overlap = data.rest.copy()
    overlap[4:8] -= [9, 0]  # the triangle over the square
    r = m.measure(np.stack([bowtie, overlap]), np.zeros((2, 2), dtype=bool))
    assert list(r.simple) == [False, True]


def test_sample_error_at_named_poses_only():
    data = _rig()
    m = Metrics(data)
    # up, almost up, up + 360 (another pose: SPEC §7 compares offsets), and
    # "up" with an unnamed channel moved.
    poses = _poses(data, [90.0, 90.0 + 1e-6, 450.0, 90.0])
    poses.translation[3, data.bone_index["root"]] = [0.5, 0.0]
    matches = m.matches(poses)
    assert matches.tolist() == [[True, False], [False, False], [False, False], [False, False]]
    points = np.repeat(data.rest[None], 4, axis=0)
    r = m.measure(points, matches)
    # At "up": cluster targets (10, 1), (13, 1) and the PSD target (10, 3) for vertex 0.
    assert r.sample_error[0] == pytest.approx(3.0)
    assert np.isnan(r.sample_error[[1, 2, 3]]).all()


def test_sample_error_is_zero_on_target():
    data = _rig()
    m = Metrics(data)
    poses = Poses.rest(1, data.skeleton.n)
    poses.rotation[0, data.bone_index["arm"]] = 90.0
    poses.translation[0, data.bone_index["arm"]] = [1.0, 0.0]
    matches = m.matches(poses)
    assert matches.tolist() == [[False, True]]
    points = data.rest.copy()[None]
    points[0, 2] = [5, 5]
    assert m.measure(points, matches).sample_error[0] == 0.0


def test_input_positions_and_summary():
    data = _rig()
    assert [input_positions(data, n) for n in ("lbs", "dqs", "psd", "ccm")] == [0, 0, 2, 2]
    m = Metrics(data)
    points = np.stack([data.rest, data.rest * 0.5, data.rest * 1.2])
    a = m.measure(points[:2], np.zeros((2, 2), dtype=bool))
    b = m.measure(points[2:], np.array([[True, False]]))
    s = summarize("ccm", "ccm", data, [a, b])
    assert s.worst_area == pytest.approx(0.25)
    assert s.mean_area == pytest.approx((1 + 0.25 + 1.44) / 3)
    assert (s.not_simple, s.frames, s.input_positions) == (0, 3, 2)
    assert s.worst_sample_error > 0
