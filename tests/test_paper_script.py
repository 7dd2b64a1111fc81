"""The measurement functions of docs/paper.py on a tiny case (the full script is
not run here)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    spec = importlib.util.spec_from_file_location("paper", ROOT / "docs" / "paper.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rig(paper):
    return paper.base_rig()


def test_sweep_anim_frames_are_exact_angles(paper, rig):
    anim = paper.sweep_anim(step=5, last=20)
    assert [k["value"] for k in anim["tracks"]["lower"]["rotation"]] == [0, 5, 10, 15, 20]
    lbs = paper.evaluate(rig, anim, "lbs", [4])[0]
    pose = paper.evaluate(rig, paper.pose_anim(20), "lbs", [0])[0]
    assert np.array_equal(lbs, pose)


def test_ideal_measures_itself(paper, rig):
    m = paper.measure(rig, paper.ideal(rig, 90), 90)
    assert m["mean_d"] == 0 and m["max_d"] == 0 and m["area_ideal"] == 1
    assert m["width"] == pytest.approx(20)
    assert m["reverse"] == 0 and m["simple"]
    assert 0.95 < m["area_bind"] < 0.96


def test_lbs_collapses_and_ccm_hits_the_sample(paper, rig):
    lbs = paper.sweep(rig, "lbs", [90])[90]
    ccm = paper.sweep(rig, "ccm", [90])[90]
    assert lbs["width"] == pytest.approx(20 * np.cos(np.radians(45)))
    assert ccm["width"] == pytest.approx(20, abs=1e-5)
    assert ccm["mean_d"] < lbs["mean_d"]


def test_area_and_turning(paper):
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2.0]])
    assert paper.area(square) == 4
    assert paper.turning(square[:3]) == pytest.approx([90])


def test_rig_variants(paper, rig):
    assert paper.psd_positions_count(rig) == 12
    assert paper.psd_positions_count(paper.psd_variant(rig, {"bend90": 90.0}, 0)) == 2
    full = paper.psd_variant(rig, {"bend45": 45.0, "bend90": 90.0}, None)
    assert paper.psd_positions_count(full) == 76
    linear = paper.linear_weight_variant(rig)
    assert all(abs(sum(w.values()) - 1) < 1e-9 for w in linear["parts"][0]["weights"])
    m = paper.sweep(full, "psd", [90])[90]
    assert m["max_d"] < 1e-5


def test_linear_cylinder_hits_its_own_sample(paper, rig):
    lin = paper.linear_cylinder(rig, (0.0, 200.0), 15.0)
    assert all(abs(sum(w.values()) - 1) < 1e-9 for w in lin["parts"][0]["weights"])
    top, bottom = paper.cluster(lin)
    assert (top, bottom) == (20, 61) and paper.free_mask(lin).sum() == 76
    ccm = paper.evaluate(lin, paper.pose_anim(90), "ccm", [0])[0]
    ref = paper.ideal(lin, 90, radius=15.0)
    assert np.allclose(ccm[[top, bottom]], ref[[top, bottom]], atol=1e-5)


def test_table_format(paper):
    text = paper.table(["a", "b"], [[0.95612, True], [1e-14, "x"]])
    assert text.splitlines() == ["| a | b |", "|---|---|", "| 0.9561 | yes |", "| 0 | x |"]


def test_sample_variants_count_their_positions(paper, rig):
    late = paper.LATE_POSES
    assert paper.ccm_positions_count(paper.ccm_variant(rig, late)) == 4
    assert paper.psd_positions_count(paper.psd_variant(rig, late, None)) == 76
    # shapes_at builds the shipped rig's own shapes from its outline.
    six = paper.shapes_at(rig, {"bend90": 90.0}, 3, 20.0)
    shipped = next(s for s in rig["psd_shapes"] if s["pose"] == "bend90")
    assert six["psd_shapes"][0]["positions"] == shipped["positions"]
    # The variant's cluster is reproduced at its second sample.
    two = paper.ccm_variant(rig, late)
    m = paper.sweep(two, "ccm", [135])[135]
    assert m["width"] == pytest.approx(20, abs=1e-5)


def test_two_limb_rig_separates_the_limbs(paper, rig):
    limbs = paper.two_limb_rig(rig)
    both = paper.rotations(limbs, a_lower=[90.0, 90.0], b_lower=[0.0, -90.0])
    for spec, drop in (("ccm", False), ("ccm:pose_space=global", True)):
        c = paper.sample_weight(limbs, spec, 0, "a90", both)
        assert c[0] == pytest.approx(1, abs=1e-12)
        assert (c[1] < 0.5) == drop, spec
    alone = paper.evaluate(limbs, paper.limbs_anim(90, 0), "psd", [0])[0]
    assert paper.limb_error(limbs, alone, 90)[1] < 1e-5
