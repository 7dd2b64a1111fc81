"""Runs that need no view box: npy written during the checking pass, a run
that draws nothing checks only the frames it writes, and `ccm validate
--methods` evaluates every frame without writing."""

from __future__ import annotations

import copy
import errno
import hashlib
import json

import numpy as np
import pytest
from blake3 import blake3
from conftest import BEND_ANIM, anim_for, strip_rig, write_json
from golden import ccm

from ccm_cli import output, pipeline
from ccm_cli.cli import main
from ccm_cli.errors import OutputError


@pytest.fixture
def inputs(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=20, duration=2))
    return rig, anim


def late_error_inputs(tmp_path):
    """A rig and an animation of 1,001 frames that DQS refuses from frame 950 on
    (a scaled bone), and every method accepts before."""
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim_data = anim_for(copy.deepcopy(BEND_ANIM), fps=100, duration=10)
    anim_data["tracks"]["lower"]["scale"] = [
        {"t": 9.49, "value": [1, 1]},
        {"t": 9.5, "value": [1.2, 1]},
    ]
    return rig, write_json(tmp_path / "anim.json", anim_data)


def count_evaluations(monkeypatch) -> list:
    """Record the frames every `Evaluator.run` call evaluates."""
    seen = []
    original = pipeline.Evaluator.run

    def run(self, start=0, stop=None):
        for chunk, keep, positions in original(self, start, stop):
            seen.extend(chunk.frames[keep].tolist())
            yield chunk, keep, positions

    monkeypatch.setattr(pipeline.Evaluator, "run", run)
    return seen


def test_npy_only_run_evaluates_each_frame_once(inputs, tmp_path, monkeypatch):
    rig, anim = inputs
    seen = count_evaluations(monkeypatch)
    assert ccm(["deform", rig, anim, "-o", tmp_path / "out", "--format", "npy"]) == 0
    assert sorted(seen) == list(range(41))
    data = np.load(tmp_path / "out" / "ccm" / "vertices.npy")
    expected = pipeline.evaluate_positions(
        pipeline.formats.load_rig(rig), pipeline.formats.load_anim(anim), "ccm"
    )
    np.testing.assert_array_equal(data, expected + 0.0)


def test_npy_with_frames_drawn_matches_the_npy_alone(inputs, tmp_path, monkeypatch):
    rig, anim = inputs
    assert ccm(["deform", rig, anim, "-o", tmp_path / "a", "--format", "npy"]) == 0
    seen = count_evaluations(monkeypatch)
    args = ["--format", "npy,png", "--size", "32", "--jobs", "1"]
    assert ccm(["deform", rig, anim, "-o", tmp_path / "b", *args]) == 0
    # Checked once for the view box, drawn once: the npy is not evaluated a third time.
    assert sorted(seen) == sorted(list(range(41)) * 2)
    a = (tmp_path / "a" / "ccm" / "vertices.npy").read_bytes()
    assert (tmp_path / "b" / "ccm" / "vertices.npy").read_bytes() == a


@pytest.mark.parametrize("fmt", ["npy", "npy,csv", "npy,png"])
def test_a_failing_frame_leaves_no_npy_and_no_folder(tmp_path, fmt):
    rig, anim = late_error_inputs(tmp_path)
    out = tmp_path / "out" / "deeper"
    status = ccm(["deform", rig, anim, "-o", out, "--method", "dqs", "--format", fmt])
    assert status == 2
    assert not (tmp_path / "out").exists()


def test_a_run_that_draws_nothing_checks_only_its_frames(tmp_path, monkeypatch):
    rig, anim = late_error_inputs(tmp_path)
    out = tmp_path / "out"
    seen = count_evaluations(monkeypatch)
    args = ["--method", "dqs", "--frames", "0:100", "--jobs", "1"]
    assert ccm(["deform", rig, anim, "-o", out, "--format", "csv,npy", *args]) == 0
    assert max(seen) < 100 + pipeline.chunk_frames(len(strip_rig()["parts"][0]["outline"]))
    assert np.load(out / "dqs" / "vertices_00000-00100.npy").shape[0] == 100
    # Drawn frames share the view box of the whole animation, so drawing them
    # looks at frame 950 and finds the error.
    assert ccm(["deform", rig, anim, "-o", tmp_path / "svg", "--format", "svg", *args]) == 2
    assert not (tmp_path / "svg").exists()


def test_npy_writer_hashes_frames_written_in_order(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(7, 5, 2))
    frames[0, 0, 0] = -0.0
    writer = output.NpyWriter(tmp_path / "vertices.npy", 7, 5)
    writer.write(0, frames[:3])
    writer.write(3, frames[3:])
    writer.close()
    data = (tmp_path / "vertices.npy").read_bytes()
    assert writer.digest == "blake3"
    assert writer.hexdigest == blake3(data).hexdigest()
    # sha256 stays available.
    writer = output.NpyWriter(tmp_path / "sha.npy", 7, 5, digest="sha256")
    writer.write(0, frames[:3])
    writer.write(3, frames[3:])
    writer.close()
    assert (tmp_path / "sha.npy").read_bytes() == data
    assert writer.hexdigest == hashlib.sha256(data).hexdigest()
    loaded = np.load(tmp_path / "vertices.npy")
    np.testing.assert_array_equal(loaded, frames)
    assert not np.signbit(loaded[0, 0, 0])  # -0.0 is written as 0.0

    # Out of order (as a resumed or re-ordered writer might), the file is still
    # right and the manifest hashes it from disk instead.
    writer = output.NpyWriter(tmp_path / "other.npy", 7, 5)
    writer.write(3, frames[3:])
    writer.write(0, frames[:3])
    writer.close()
    assert writer.hexdigest is None
    assert (tmp_path / "other.npy").read_bytes() == data


def test_npy_writer_full_disk_is_an_output_error(tmp_path, monkeypatch):
    def full(fd, data, offset):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(output.os, "pwrite", full)
    writer = output.NpyWriter(tmp_path / "vertices.npy", 64, 300)
    with pytest.raises(OutputError, match="No space left"):
        for i in range(0, 64, 4):
            writer.write(i, np.zeros((4, 300, 2)))
        writer.close()
    assert list(tmp_path.iterdir()) == []


def test_manifest_takes_the_npy_hash_from_the_writer(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "out"
    assert ccm(["deform", rig, anim, "-o", out, "--format", "npy", "--frames", "5:30"]) == 0
    manifest = json.loads((out / "manifest_00005-00030.json").read_text())
    digest = manifest["files"]["ccm/vertices_00005-00030.npy"]
    data = (out / "ccm" / "vertices_00005-00030.npy").read_bytes()
    assert manifest["digest"] == "blake3"
    assert digest == blake3(data).hexdigest()


def test_resume_keeps_its_own_npy(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "out"
    args = ["-o", out, "--format", "npy,csv", "--jobs", "1"]
    assert ccm(["deform", rig, anim, *args]) == 0
    whole = (out / "ccm" / "vertices.npy").read_bytes()
    (out / "ccm" / "vertices.npy").unlink()
    (out / "ccm" / "frame_00007.csv").unlink()
    (out / "ccm" / ".ccm-tmp-1-frame_00007.csv").write_text("half")
    assert ccm(["deform", rig, anim, *args, "--resume"]) == 0
    assert (out / "ccm" / "vertices.npy").read_bytes() == whole
    assert not list(out.rglob(".ccm-tmp-*"))


def run(capsys, args) -> tuple[int, str, str]:
    try:
        main([str(a) for a in args])
        status = 0
    except SystemExit as exc:
        status = exc.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_validate_methods_deforms_every_frame(tmp_path, capsys, monkeypatch):
    rig, anim = late_error_inputs(tmp_path)
    seen = count_evaluations(monkeypatch)
    status, out, err = run(capsys, ["validate", rig, anim, "--methods", "lbs,ccm"])
    assert status == 0, err
    assert "1001 frames deformed by lbs,ccm" in out
    assert sorted(seen) == list(range(1001))
    status, out, err = run(capsys, ["validate", rig, anim, "--methods", "lbs,dqs"])
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "anim.json" in lines[0] and "frame 950" in lines[0]
    assert "dqs" in lines[0] and "Traceback" not in err
    assert sorted(tmp_path.iterdir()) == sorted([rig, anim])  # nothing written


def test_validate_methods_refuses_a_bad_spec(tmp_path, capsys):
    rig, anim = late_error_inputs(tmp_path)
    status, _, err = run(capsys, ["validate", rig, anim, "--methods", "lbs:tension=1"])
    assert status == 2 and "tension" in err and len(err.strip().splitlines()) == 1
