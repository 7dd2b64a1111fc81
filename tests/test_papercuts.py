"""What a newcomer trips over first: one frame by number, negative frame
bounds, method names in capitals or misspelt, "1 methods", a silent end of a
long run, --resume saying what it kept, --quiet, deform --gif, validate in
one pass (and --json), shell completion, fair summaries and fixed colours."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import BEND_ANIM, anim_for, rig_data, strip_rig, write_json
from PIL import Image

from ccm_cli import comparison, render
from ccm_cli.cli import main
from ccm_cli.commands import progress
from ccm_cli.metrics import Metrics, summarize


class _Main:
    """`main` as click's runner invokes a command: the real exit statuses."""

    name = "ccm"

    def main(self, args=None, prog_name=None, **extra):
        main(list(args))


def _run(*args, env=None):
    return CliRunner().invoke(_Main(), [str(a) for a in args], env=env, catch_exceptions=False)


@pytest.fixture
def files(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    return rig, anim


def test_frames_n_is_one_frame(files, tmp_path):
    out = tmp_path / "out"
    result = _run("deform", *files, "-o", out, "--format", "csv", "--frames", "4")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / "ccm").iterdir()) == ["frame_00004.csv"]
    assert "wrote frame 4 of ccm" in result.stderr


@pytest.mark.parametrize("frames", ["-5:", "-1", ":-2"])
def test_negative_frame_bounds_are_refused(files, tmp_path, frames):
    result = _run("deform", *files, "-o", tmp_path / "out", "--frames", frames)
    assert result.exit_code == 2 and "frame numbers start at 0" in result.stderr


def test_method_names_ignore_case(files, tmp_path):
    out = tmp_path / "out"
    result = _run("compare", *files, "-o", out, "--methods", "LBS,Ccm:tension=0", "--format", "csv")
    assert result.exit_code == 0, result.output
    assert (out / "lbs").is_dir() and (out / "ccm_tension-0").is_dir()
    assert json.loads((out / "manifest.json").read_text())["run"]["methods"] == [
        "lbs",
        "ccm:tension=0",
    ]


def test_an_unknown_method_gets_a_suggestion(files, tmp_path):
    result = _run("compare", *files, "-o", tmp_path / "out", "--methods", "lbs,psdd")
    assert result.exit_code == 2
    assert "unknown method 'psdd' (did you mean 'psd'?)" in result.stderr


def test_one_method_is_one_method(files, tmp_path):
    result = _run("compare", *files, "-o", tmp_path / "out", "--methods", "ccm", "--format", "csv")
    assert result.exit_code == 0
    assert "compared 1 method over frames 0 to 10" in result.stderr
    assert "index.html" in result.stderr


def test_resume_says_what_it_kept(files, tmp_path):
    out = tmp_path / "out"
    assert _run("deform", *files, "-o", out, "--format", "csv").exit_code == 0
    for n in (3, 4):
        (out / "ccm" / f"frame_{n:05d}.csv").unlink()
    result = _run("deform", *files, "-o", out, "--format", "csv", "--resume")
    assert result.exit_code == 0
    assert "kept 9 frames already written, wrote 2" in result.stderr


def test_quiet_prints_nothing_on_stderr(files, tmp_path):
    result = _run("compare", *files, "-o", tmp_path / "out", "--methods", "lbs,ccm",
                  "--format", "csv", "--quiet")  # fmt: skip
    assert result.exit_code == 0 and result.stderr == ""
    assert result.stdout.startswith("method")  # the summary is the output


def test_a_late_stage_says_it_is_drawing(files, tmp_path, monkeypatch):
    monkeypatch.setattr(progress, "PLAIN_SECONDS", 0.0)
    monkeypatch.setattr(progress, "on_terminal", lambda: False)
    result = _run("compare", *files, "-o", tmp_path / "out", "--methods", "lbs,ccm",
                  "--format", "csv", "--size", "64", "--gif")  # fmt: skip
    assert result.exit_code == 0
    assert "ccm: drawing metrics / GIF / page ..." in result.stderr


def test_deform_gif(files, tmp_path):
    out = tmp_path / "out"
    result = _run("deform", *files, "-o", out, "--format", "png", "--size", "64", "--gif")
    assert result.exit_code == 0, result.output
    gif = Image.open(out / "ccm" / "animation.gif")
    assert gif.n_frames == 11 and gif.size == Image.open(out / "ccm" / "frame_00000.png").size
    assert "ccm/animation.gif" in json.loads((out / "manifest.json").read_text())["files"]
    refused = _run("deform", *files, "-o", tmp_path / "o2", "--format", "csv", "--gif")
    assert refused.exit_code == 2 and "add png to --format" in refused.stderr


def test_validate_reports_in_one_pass_and_says_what_it_skipped(files, tmp_path):
    rig, anim = files
    data = strip_rig()
    data["bones"][0]["x"] = "1"  # malformed: the checks across fields cannot run
    bad = write_json(tmp_path / "bad.json", data)
    result = _run("validate", bad, anim, "--methods", "lbs")
    assert result.exit_code == 2
    assert "bad.json: 1 problem; skipped the checks across fields" in result.stderr
    # The animation is fine by itself; it was not checked against the broken rig.
    assert f"{anim}: ok by itself; skipped the check against {bad}" in result.stdout
    assert "deforming its frames by lbs" in result.stdout


def test_validate_json(files):
    rig, anim = files
    result = _run("validate", rig, anim, "--methods", "lbs,ccm", "--json")
    assert result.exit_code == 0
    data = json.loads(result.stdout)
    assert data["ok"] and [f["kind"] for f in data["files"]] == ["rig", "anim"]
    assert data["files"][1]["frames_deformed"] == 11


def test_shell_completion_script(monkeypatch, capsys):
    monkeypatch.setenv("_CCM_COMPLETE", "bash_source")
    with pytest.raises(SystemExit) as exit_:
        main([])
    assert exit_.value.code == 0
    assert "_CCM_COMPLETE=bash_complete" in capsys.readouterr().out


def test_the_summary_charges_each_method_for_its_own_samples():
    rig = strip_rig()
    data = rig_data(rig)
    m = Metrics(data)
    own_ccm, own_psd, every = m.own_targets("ccm"), m.own_targets("psd"), m.own_targets("lbs")
    assert own_ccm.sum() == len(data.cluster_samples.vertex)
    assert own_psd.sum() == len(data.psd_shapes.vertex)
    assert every.all() and not (own_ccm & own_psd).any()
    # At a sampled pose, a method that hits its own targets exactly scores 0
    # in the summary, whatever the other method's targets say.
    poses = data.poses["bend"]
    points = data.rest.copy()[None]
    for k in np.flatnonzero(own_ccm):
        points[0, m.target_vertex[k]] = m.target_position[k]
    metrics = m.measure(points, m.matches(poses), "ccm")
    assert metrics.own_sample_error[0] == 0.0 and metrics.sample_error[0] > 0
    assert summarize("ccm", "ccm", data, [metrics]).worst_sample_error == 0.0


def test_the_summary_reports_area_change_both_ways_with_units():
    rows = [
        comparison.metrics.Summary("grow", 1.2, 1.1, 0, 3, 0.5, 0),
        comparison.metrics.Summary("shrink", 0.85, 0.9, 0, 3, float("nan"), 2),
    ]
    table = comparison.summary_table(rows)
    assert "(rig units)" in table.splitlines()[0] and "(x bind)" in table.splitlines()[0]
    assert "+20.00%" in table and "-15.00%" in table


def test_colours_follow_the_method_not_its_place():
    assert render.method_styles(["lbs", "ccm"])[1] == render.method_styles(["ccm", "lbs"])[0]
    assert render.method_styles(["ccm", "ccm", "psd"]) == [
        ("#2ca02c", "-"),
        ("#2ca02c", "--"),
        ("#ff7f0e", "-"),
    ]
    assert render.method_colour("newmethod") == render.method_colour("newmethod")


def test_markers_are_left_out_on_a_dense_outline():
    dense = rig_data(strip_rig(n_side=2000))
    sparse = rig_data(strip_rig())
    view = render.view_box(dense.rest.min(axis=0), dense.rest.max(axis=0))
    kw = {"size": 256}
    assert render.FrameRenderer(dense.parts, dense.kinds, view, rest=dense.rest, **kw).markers == (
        "cluster"
    )
    assert render.FrameRenderer(
        sparse.parts, sparse.kinds, view, rest=sparse.rest, **kw
    ).markers == ("all")
    none = render.FrameRenderer(sparse.parts, sparse.kinds, view, markers=False, **kw)
    svg = none.svg(sparse.rest, np.zeros((0, 2, 2))).decode()
    assert "<circle" not in svg.split('class="free"')[1].split("</g>")[0]
    assert "<rect x" not in svg.split('class="cluster"')[1]


def test_no_markers_option(files, tmp_path):
    out = tmp_path / "out"
    result = _run("deform", *files, "-o", out, "--format", "svg", "--no-markers")
    assert result.exit_code == 0
    svg = (out / "ccm" / "frame_00000.svg").read_text()
    assert "<rect x" not in svg.split('class="cluster"')[1]
    assert json.loads((out / "manifest.json").read_text())["run"]["markers"] is False
