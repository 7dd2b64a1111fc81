"""The engine's fast paths against the slow reference (tests/reference.py), on
rigs unlike the strip: the block partition of the LBS product (weights over
any bones, vertices it may skip), PSD's spans (one GEMM or elementwise), the
spline's blocks and writes (split segments, scattered free vertices), the LBS
that CCM skips for free vertices, and a crowd of parts on a bone tree
(bench/rigs_unseen.py)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import reference
from conftest import ROOT, at_pose, rig_data, strip_rig

from ccm_cli import formats, pipeline
from ccm_cli.layout import FREE
from ccm_cli.methods import Chunk
from ccm_cli.methods import ccm as ccm_module
from ccm_cli.methods import lbs as lbs_module
from ccm_cli.methods import psd as psd_module
from ccm_cli.model import RigData
from ccm_cli.pipeline import evaluate_positions, parse_spec
from ccm_cli.skeleton import Poses

sys.path.insert(0, str(ROOT / "bench"))
from rigs_unseen import crowd_anim, crowd_rig  # noqa: E402


def spec_for(method: str, settings: dict) -> str:
    return method + "".join(f":{k}={str(v).lower()}" for k, v in settings.items())


def crowd_pose(rig: dict, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {
        b["name"]: {"rotation": float(rng.uniform(-60, 60)), "translation": [1.0, -2.0]}
        for b in rig["bones"]
        if rng.random() < 0.7
    }


CROWD = crowd_rig(480, 10, seed=3)
CCM_SETTINGS = [
    {},
    {"free_parameter": "lbs"},
    {"detail": False},
    {"free_parameter": "lbs", "detail": False, "parameterization": "centripetal"},
    {"tension": 0.5, "parameterization": "uniform"},
    {"pose_space": "global"},
]


# -- LBS: the block partition ---------------------------------------------------


def scattered_weights(n: int, bones: int, seed: int) -> np.ndarray:
    """Up to four influences per vertex, anywhere among the bones."""
    rng = np.random.default_rng(seed)
    weights = np.zeros((n, bones))
    for i in range(n):
        chosen = rng.choice(bones, int(rng.integers(1, 5)), replace=False)
        weights[i, chosen] = rng.random(len(chosen)) + 0.01
    return weights / weights.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("wanted_fraction", [1.0, 0.6, 0.05])
def test_partition_covers_the_wanted_vertices_with_their_bones(wanted_fraction):
    n = 5000
    weights = scattered_weights(n, 32, seed=1)
    # Weights along a chain for the first half: long blocks; scattered after.
    weights[: n // 2] = 0.0
    weights[np.arange(n // 2), (np.arange(n // 2) * 32) // (n // 2)] = 1.0
    rng = np.random.default_rng(2)
    wanted = np.repeat(rng.random(n // 50) < wanted_fraction, 50)
    wanted[rng.integers(0, n, 20)] = True
    blocks = lbs_module.partition(weights, None if wanted_fraction == 1.0 else wanted)
    covered = np.zeros(n, dtype=bool)
    end = 0
    for lo, hi, bones in blocks:
        assert end <= lo < hi <= n and hi - lo <= lbs_module.BLOCK_VERTICES
        assert np.array_equal(bones, np.nonzero((weights[lo:hi] > 0).any(axis=0))[0])
        covered[lo:hi] = True
        end = hi
    assert covered[wanted].all() if wanted_fraction < 1.0 else covered.all()
    if wanted_fraction < 0.1:
        assert covered.sum() < n / 2  # the unwanted are left out


def test_skinning_matches_the_formula_on_scattered_weights_and_wanted_subsets():
    rng = np.random.default_rng(5)
    n, bones, frames = 3000, 32, 7
    weights = scattered_weights(n, bones, seed=6)
    rest = rng.uniform(-100, 100, (n, 2))
    skin = np.tile(np.eye(3), (frames, bones, 1, 1))
    skin[:, :, :2, :] = rng.normal(size=(frames, bones, 2, 3))
    homo = np.concatenate([rest, np.ones((n, 1))], axis=1)
    expected = np.einsum("vj,fjac,vc->fva", weights, skin[:, :, :2], homo)
    wanted = rng.random(n) < 0.5
    for subset in (None, wanted):
        got = lbs_module.Skinning(weights, rest, wanted=subset)(skin)
        rows = slice(None) if subset is None else subset
        assert np.abs(got[:, rows] - expected[:, rows]).max() < 1e-9


# -- the crowd rig against the reference --------------------------------------------


def test_crowd_rig_is_valid_and_exercises_every_path():
    data = rig_data(CROWD)
    assert len(data.parts) >= 4
    assert any(p.n_interior for p in data.parts)
    assert len(set(data.skeleton.parent.tolist())) > 2  # a tree, not a chain
    assert len(data.cluster_samples.poses) > 4 and len(data.psd_shapes.poses) > 4
    ccm = parse_spec("ccm").build(data)
    # Parts without a cluster are named (ccm suggest); none has too few fixed vertices.
    assert ccm.spline is not None
    assert all("no control cluster" in w for w in ccm.warnings)
    # CCM's LBS may skip free vertices whose parts have no interior vertices.
    plain = [p for p in data.parts if not p.n_interior]
    skipped = ~ccm.skinning.wanted
    assert skipped.any() and all(data.kinds[skipped] == FREE)
    assert not any(skipped[p.vertices].any() for p in data.parts if p.n_interior)
    assert plain
    anim = formats.parse_anim(crowd_anim(10, 20, seed=2))
    positions = evaluate_positions(formats.parse_rig(CROWD), anim, "dqs")
    assert positions.shape == (20, data.n, 2) and np.isfinite(positions).all()


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("settings", CCM_SETTINGS)
def test_ccm_on_the_crowd_rig_matches_reference(seed, settings):
    pose = crowd_pose(CROWD, seed)
    ours = at_pose(CROWD, pose, spec_for("ccm", settings))
    assert np.abs(ours - reference.ccm(CROWD, pose, settings)).max() < 1e-9 * reference.diag(CROWD)


@pytest.mark.parametrize("seed", [0, 1])
def test_lbs_and_psd_on_the_crowd_rig_match_reference(seed):
    pose = crowd_pose(CROWD, seed)
    assert np.abs(at_pose(CROWD, pose, "lbs") - reference.lbs(CROWD, pose)).max() < 1e-9
    assert np.abs(at_pose(CROWD, pose, "psd") - reference.psd(CROWD, pose)).max() < 1e-9
    ours, settings = at_pose(CROWD, pose, "psd:pose_space=global"), {"pose_space": "global"}
    assert np.abs(ours - reference.psd(CROWD, pose, settings)).max() < 1e-9


def test_ccm_at_its_cluster_sample_poses_on_the_crowd_rig():
    for sample in CROWD["cluster_samples"][:6]:
        out = at_pose(CROWD, CROWD["poses"][sample["pose"]], "ccm")
        part = next(p for p in rig_data(CROWD).parts if p.name == sample["part"])
        for key, target in sample["positions"].items():
            assert np.linalg.norm(out[part.start + int(key)] - target) < 1e-9


@pytest.mark.parametrize("spec", ["lbs", "psd", "ccm", "ccm:free_parameter=lbs", "dqs"])
def test_crowd_chunks_and_shards_are_bitwise_stable(spec):
    rig = formats.parse_rig(CROWD)
    anim = formats.parse_anim(crowd_anim(10, 700, seed=3))
    full = evaluate_positions(rig, anim, spec)
    part = evaluate_positions(rig, anim, spec, np.arange(250, 613))
    assert np.array_equal(part, full[250:613])
    assert np.array_equal(evaluate_positions(rig, anim, spec, np.arange(600, 700)), full[600:])


# -- PSD: spans, one GEMM or elementwise --------------------------------------------


@pytest.mark.parametrize("folded_pairs", [0, 10**6])
@pytest.mark.parametrize("span_gap", [0, 32])
def test_psd_spans_both_ways_match_reference(monkeypatch, folded_pairs, span_gap):
    monkeypatch.setattr(psd_module, "FOLDED_PAIRS", folded_pairs)
    monkeypatch.setattr(psd_module, "SPAN_GAP", span_gap)
    for rig in (strip_rig(11, seed=7, interior=True), CROWD):
        for seed in (0, 1):
            pose = crowd_pose(rig, seed)
            ours = at_pose(rig, pose, "psd:rbf_width=0.7")
            theirs = reference.psd(rig, pose, {"rbf_width": 0.7})
            assert np.abs(ours - theirs).max() < 1e-9


def test_psd_uses_both_span_kinds_on_many_shapes_over_one_region(monkeypatch):
    rig = strip_rig(11, seed=7)
    # Eight sample poses, all sculpting the same vertices: 8 poses x 2 bones.
    rig["poses"] = {f"p{k}": {"lower": {"rotation": 10.0 * (k + 1)}} for k in range(8)}
    named = [3, 4, 5, 6]
    rest = np.array(rig["parts"][0]["outline"])
    rig["psd_shapes"] = [
        {"pose": f"p{k}", "part": "arm", "positions": {str(i): list(rest[i] + k) for i in named}}
        for k in range(8)
    ]
    rig["cluster_samples"] = []
    data = rig_data(rig)
    pose = {"lower": {"rotation": 35.0}}
    for pairs, folded in ((64, True), (8, False)):
        monkeypatch.setattr(psd_module, "FOLDED_PAIRS", pairs)
        method = parse_spec("psd").build(data)
        spans = [span for block in method.blocks for span in block]
        assert spans and all((span.folded is not None) == folded for span in spans)
        assert np.abs(at_pose(rig, pose, "psd") - reference.psd(rig, pose)).max() < 1e-9


# -- CCM: the spline's blocks and writes, and the LBS it skips --------------------


@pytest.mark.parametrize("settings", CCM_SETTINGS)
def test_ccm_with_split_segments_and_indexed_writes_matches_reference(monkeypatch, settings):
    monkeypatch.setattr(ccm_module, "SPLINE_BLOCK_ROWS", 2)
    monkeypatch.setattr(ccm_module, "RUN_LENGTH", 10**6)
    spec = spec_for("ccm", settings)
    for rig in (strip_rig(11, seed=5, interior=True), CROWD):
        method = parse_spec(spec).build(rig_data(rig))
        assert all(block.runs is None for block in method.spline.blocks)
        assert max(b.r1 - b.r0 for b in method.spline.blocks) <= 2
        pose = crowd_pose(rig, 3)
        ours = at_pose(rig, pose, spec)
        theirs = reference.ccm(rig, pose, settings)
        assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig)


def alternating_rig() -> dict:
    """Every other outline vertex rigid: segments of one free vertex each."""
    rig = strip_rig(13, seed=2)
    part = rig["parts"][0]
    for i, x in enumerate(p[0] for p in part["outline"]):
        if i % 2 and 40 < x < 260:
            part["weights"][i] = {"lower": 1}
    return rig


@pytest.mark.parametrize("settings", CCM_SETTINGS)
def test_ccm_with_one_free_vertex_per_segment_matches_reference(settings):
    rig = alternating_rig()
    for pose in ({}, {"lower": {"rotation": 70}, "hand": {"rotation": -30}}):
        ours = at_pose(rig, pose, spec_for("ccm", settings))
        theirs = reference.ccm(rig, pose, settings)
        assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig)


@pytest.mark.parametrize("settings", CCM_SETTINGS)
def test_ccm_skips_lbs_only_where_the_spline_replaces_it(monkeypatch, settings):
    # Blocks that cost nothing, cut anywhere: the partition then leaves every
    # skipped vertex out, uninitialized, so one the spline failed to write
    # would show.
    monkeypatch.setattr(lbs_module, "BLOCK_COST", 0)
    monkeypatch.setattr(lbs_module, "GRANULE", 1)
    # Two parts: one with interior vertices (whose corrections need the free
    # vertices' LBS), one without (whose free vertices' LBS is skipped under
    # free_parameter=bind).
    plain = strip_rig(11, seed=5)
    meshed = strip_rig(11, seed=6, interior=True)
    rig = dict(plain)
    second = dict(meshed["parts"][0], name="arm2")
    rig["parts"] = [plain["parts"][0], second]
    rig["cluster_samples"] = plain["cluster_samples"] + [
        dict(s, part="arm2") for s in meshed["cluster_samples"]
    ]
    rig["psd_shapes"] = []
    data = rig_data(rig)
    method = parse_spec(spec_for("ccm", settings)).build(data)
    computed = np.zeros(data.n, dtype=bool)
    for lo, hi, _, _ in method.skinning.blocks:
        computed[lo:hi] = True
    other = data.parts[1]
    free_first = method.spline.flat[method.spline.flat < other.start]
    if settings.get("free_parameter") == "lbs":
        assert computed.all()
    else:
        assert not computed[free_first].any()
        assert computed[other.start :].all()
        assert computed.sum() == data.n - len(free_first)
    for pose in ({}, {"lower": {"rotation": 75}, "hand": {"rotation": 20}}):
        ours = at_pose(rig, pose, spec_for("ccm", settings))
        theirs = reference.ccm(rig, pose, settings)
        assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig)


@pytest.mark.parametrize("settings", [{}, {"free_parameter": "lbs"}])
def test_ccm_collapsed_segments_fall_back_to_the_chord_and_bind_tangent(settings):
    # A zero scale collapses the lower arm and the hand onto one point: zero
    # derivatives, zero chords, zero knot spacings.
    rig = strip_rig(11, seed=5, interior=True)
    for pose in ({"lower": {"scale": [0, 0]}}, {"hand": {"scale": [0, 0]}}):
        ours = at_pose(rig, pose, spec_for("ccm", settings))
        theirs = reference.ccm(rig, pose, settings)
        assert np.abs(ours - theirs).max() < 1e-9 * reference.diag(rig)


def test_ccm_agrees_with_itself_across_chunk_shapes():
    # Not required (chunks are aligned), but the per-frame arithmetic is the
    # same whatever the chunk: one frame alone or among others.
    data = rig_data(CROWD)
    method = parse_spec("ccm").build(data)
    rng = np.random.default_rng(8)
    poses = Poses.rest(5, data.skeleton.n)
    poses.rotation[:] = rng.uniform(-50, 50, poses.rotation.shape)
    together = method.evaluate(Chunk(data, poses, np.arange(5)))
    for f in range(5):
        alone = method.evaluate(Chunk(data, poses[f : f + 1], np.array([f])))[0]
        assert np.abs(alone - together[f]).max() < 1e-9


def test_world_matrices_frames_last_are_the_same_bits():
    """`transforms.matmul_last` (and the world and skinning matrices built
    with it, for many chunks at once) equals `transforms.matmul` bit for bit."""
    from ccm_cli import transforms

    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 3, 3)) * 10.0 ** rng.uniform(-6, 6, size=(40, 3, 3))
    b = rng.normal(size=(40, 3, 3)) * 10.0 ** rng.uniform(-6, 6, size=(40, 3, 3))
    last = transforms.matmul_last(a.transpose(1, 2, 0), b.transpose(1, 2, 0))
    np.testing.assert_array_equal(last.transpose(2, 0, 1), transforms.matmul(a, b))

    data = RigData.from_rig(formats.parse_rig(crowd_rig(600, 12, seed=1)))
    animator = pipeline.Animator(data, formats.parse_anim(crowd_anim(12, 70, seed=1)))
    evaluator = pipeline.Evaluator(data, animator, [])
    for _, _, poses, (world, skin) in evaluator._poses(0, animator.count):
        sk = data.skeleton
        local = transforms.trs(
            sk.xy[:, 0] + poses.translation[..., 0],
            sk.xy[:, 1] + poses.translation[..., 1],
            sk.rotation + poses.rotation,
            sk.scale[:, 0] * poses.scale[..., 0],
            sk.scale[:, 1] * poses.scale[..., 1],
        )
        expected = np.empty_like(local)
        for j, p in enumerate(sk.parent):
            expected[:, j] = (
                local[:, j] if p < 0 else transforms.matmul(expected[:, p], local[:, j])
            )
        np.testing.assert_array_equal(world, expected)
        np.testing.assert_array_equal(skin, transforms.matmul(expected, data.bind_inv))
