"""OUT/manifest.json and `--resume`: a run lists what it wrote, and an
interrupted run is completed without redrawing what it already wrote."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from blake3 import blake3
from conftest import BEND_ANIM, ROOT, anim_for, strip_rig, write_json
from golden import ccm


@pytest.fixture
def inputs(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=20, duration=2))
    return rig, anim


def deform(inputs, out, *extra) -> int:
    rig, anim = inputs
    return ccm(["deform", rig, anim, "-o", out, "--size", "48", "--jobs", "1", *extra])


def tree(folder):
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_manifest_lists_every_file_with_its_hash(inputs, tmp_path):
    out = tmp_path / "out"
    assert deform(inputs, out, "--format", "png,csv,npy") == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True
    written = sorted(k for k in tree(out) if k != "manifest.json")
    assert sorted(manifest["files"]) == written
    assert manifest["digest"] == "blake3"
    for name, digest in manifest["files"].items():
        assert blake3((out / name).read_bytes()).hexdigest() == digest
    rig, anim = inputs
    assert manifest["run"]["inputs"]["rig"] == {
        "name": "rig.json",
        "sha256": hashlib.sha256(rig.read_bytes()).hexdigest(),
    }
    assert manifest["run"]["methods"] == ["ccm"] and manifest["run"]["frames"] == [0, 41]
    # No timestamps or absolute paths: another folder, the same bytes.
    assert deform(inputs, tmp_path / "again", "--format", "png,csv,npy") == 0
    assert (tmp_path / "again" / "manifest.json").read_bytes() == (
        out / "manifest.json"
    ).read_bytes()
    assert str(tmp_path) not in (out / "manifest.json").read_text()


def test_compare_manifest_includes_its_own_files(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "cmp"
    args = ["compare", rig, anim, "-o", out, "--methods", "lbs,ccm", "--format", "csv"]
    assert ccm(args + ["--size", "48"]) == 0
    files = json.loads((out / "manifest.json").read_text())["files"]
    assert {"metrics.csv", "metrics.png", "compare/frame_00000.png", "lbs/frame_00040.csv"} <= set(
        files
    )


def test_resume_redraws_only_missing_frames(inputs, tmp_path):
    out = tmp_path / "out"
    assert deform(inputs, out, "--format", "png,csv") == 0
    full = tree(out)
    # An interrupted run: some frames missing, the manifest not complete.
    for name in ("frame_00007.png", "frame_00030.csv", "frame_00031.png"):
        (out / "ccm" / name).unlink()
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "complete": False, "files": {}}))
    (out / "ccm" / ".ccm-tmp-99999-frame_00031.png").write_bytes(b"half")
    kept = out / "ccm" / "frame_00012.png"
    stamp = kept.stat().st_mtime_ns
    os.utime(kept, ns=(stamp - 10**9, stamp - 10**9))
    assert deform(inputs, out, "--format", "png,csv", "--resume") == 0
    assert tree(out) == full
    assert kept.stat().st_mtime_ns == stamp - 10**9  # not drawn again


def test_resume_refuses_another_run(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    assert deform(inputs, out, "--format", "csv") == 0
    before = tree(out)
    capsys.readouterr()
    assert deform(inputs, out, "--format", "csv", "--method", "lbs", "--resume") == 2
    err = capsys.readouterr().err
    assert "another run" in err and len(err.strip().splitlines()) == 1
    assert tree(out) == before


def test_resume_with_nothing_to_resume_writes_everything(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    assert deform(inputs, out, "--format", "csv", "--resume") == 0
    assert "no earlier run" in capsys.readouterr().err
    assert len(list((out / "ccm").glob("frame_*.csv"))) == 41


def test_killed_run_resumes_to_the_full_result(inputs, tmp_path):
    rig, anim = inputs
    long_anim = write_json(tmp_path / "long.json", anim_for(BEND_ANIM, fps=100, duration=4))
    out, fresh = tmp_path / "out", tmp_path / "fresh"
    code = "from ccm_cli.cli import main; main()"
    args = [sys.executable, "-c", code, "deform", str(rig), str(long_anim), "--format", "png"]
    args += ["--size", "64", "--jobs", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(args + ["-o", str(out)], env=env, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(out.glob("ccm/frame_*.png"))) < 20:
        if process.poll() is not None:
            pytest.fail(process.stderr.read().decode())
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    written = len(list(out.glob("ccm/frame_*.png")))
    assert 20 <= written < 401
    assert json.loads((out / "manifest.json").read_text())["complete"] is False
    resume = subprocess.run(args + ["-o", str(out), "--resume"], env=env, capture_output=True)
    assert resume.returncode == 0, resume.stderr
    subprocess.run(args + ["-o", str(fresh)], env=env, check=True, capture_output=True)
    assert tree(out) == tree(fresh)


def test_manifest_digest_sha256_on_request(inputs, tmp_path, monkeypatch):
    monkeypatch.setenv("CCM_DIGEST", "sha256")
    out = tmp_path / "out"
    assert deform(inputs, out, "--format", "csv,npy") == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["digest"] == "sha256"
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest
    monkeypatch.setenv("CCM_DIGEST", "md5")
    assert deform(inputs, tmp_path / "other", "--format", "csv") == 2
