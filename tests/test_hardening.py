"""Hostile and careless use of the run commands: nothing is written outside
OUT, nothing hangs, one run per output folder, the same bytes whatever the
environment's BLAS threads."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import BEND_ANIM, ROOT, anim_for, run_ccm, strip_rig, write_json

from ccm_cli import files

ccm = run_ccm


@pytest.fixture
def inputs(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=10, duration=1))
    return rig, anim


def snapshot(root: Path) -> dict:
    """Every entry under ``root`` (symlinks as their targets, files by hash)."""
    seen = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = Path(dirpath) / name
            if path.is_symlink():
                seen[str(path)] = ("link", os.readlink(path))
            elif path.is_file():
                seen[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return seen


def temporaries(root: Path) -> list:
    return [p for p in root.rglob(f"{files.TEMP_PREFIX}*")]


def test_symlinks_planted_in_out_change_nothing_outside(inputs, tmp_path):
    rig, anim = inputs
    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    folder = out / "ccm"
    folder.mkdir(parents=True)
    # At every frame name, and at the temporary names of a range of pids as
    # an older ccm named them: none is followed.
    for f in range(11):
        for ext in ("svg", "png", "csv"):
            (folder / f"frame_{f:05d}.{ext}").symlink_to(victim)
    for pid in range(os.getpid() - 50, os.getpid() + 50):
        (folder / f"{files.TEMP_PREFIX}{pid}-frame_00000.csv").symlink_to(victim)
    (out / "manifest.json").symlink_to(victim)
    before = snapshot(outside)
    status, err = ccm("deform", rig, anim, "-o", out, "--jobs", "1")
    assert status == 2 and "symlink" in err  # a manifest ccm did not write
    (out / "manifest.json").unlink()
    status, err = ccm("deform", rig, anim, "-o", out, "--jobs", "1")
    assert status == 0, err
    assert snapshot(outside) == before
    assert victim.read_text() == "precious"
    assert all(files.is_regular(folder / f"frame_{f:05d}.csv") for f in range(11))


def test_a_symlinked_method_folder_is_refused(inputs, tmp_path):
    rig, anim = inputs
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "ccm").symlink_to(elsewhere, target_is_directory=True)
    status, err = ccm("deform", rig, anim, "-o", out)
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and "symlink" in err
    assert list(elsewhere.iterdir()) == []
    assert temporaries(tmp_path) == []


def test_jobs_beyond_the_cores_are_clamped_with_a_warning(inputs, tmp_path):
    rig, anim = inputs
    status, err = ccm("deform", rig, anim, "-o", tmp_path / "out", "--jobs", "1000")
    assert status == 0, err
    cores = len(os.sched_getaffinity(0))
    assert f"--jobs 1000: this machine has {cores} cores; using {cores}" in err


def test_a_second_run_while_one_holds_the_folder_is_refused(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "out"
    with files.FolderLock(out) as lock:
        lock.acquire()
        status, err = ccm("deform", rig, anim, "-o", out, "--format", "csv")
    assert status == 2
    assert "in use by another ccm run" in err and str(out) in err
    assert list(out.iterdir()) == []


def test_two_concurrent_processes_one_is_refused(inputs, tmp_path):
    rig, anim = inputs
    long = write_json(tmp_path / "long.json", anim_for(BEND_ANIM, fps=400, duration=3))
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "ccm_cli.cli", "deform", str(rig), str(long), "-o", str(out)]
    first = subprocess.Popen(
        [*cmd, "--format", "svg,csv", "--jobs", "1"], env=env, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "manifest.json").exists() and time.monotonic() < deadline:
            time.sleep(0.02)  # the first run writes its manifest once it holds OUT
        second = subprocess.run(
            [*cmd, "--format", "svg,csv"], env=env, capture_output=True, text=True, timeout=120
        )
    finally:
        _, first_err = first.communicate(timeout=300)
    assert first.returncode == 0, first_err
    assert second.returncode == 2
    assert "in use by another ccm run" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1


def test_a_run_with_other_inputs_is_refused_then_overwrites_only_its_files(tmp_path):
    figure, cylinder = ROOT / "samples" / "figure", ROOT / "samples" / "cylinder"
    out = tmp_path / "out"
    fig = ("deform", figure / "rig.json", figure / "anim.json", "-o", out, "--format", "csv")
    assert ccm(*fig)[0] == 0
    mine = out / "notes.txt"
    mine.write_text("the user's own file")
    cyl = ("deform", cylinder / "rig.json", cylinder / "anim.json", "-o", out, "--format", "csv")
    status, err = ccm(*cyl)
    assert status == 2
    assert "holds another run" in err and "rig rig.json (changed since)" in err
    assert "--overwrite" in err
    assert len(list((out / "ccm").iterdir())) == 97  # the figure's frames, untouched
    status, err = ccm(*cyl, "--overwrite")
    assert status == 0, err
    names = sorted(p.name for p in (out / "ccm").iterdir())
    assert names == [f"frame_{f:05d}.csv" for f in range(85)]  # none of the figure's 85-96
    assert mine.read_text() == "the user's own file"
    listed = json.loads((out / "manifest.json").read_text())["files"]
    assert all("frame_0008" not in k or int(k[-9:-4]) < 85 for k in listed)


def test_the_same_job_after_an_edit_is_another_run(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=10, duration=2))
    out = tmp_path / "out"
    args = ("deform", rig, anim, "-o", out, "--format", "csv")
    assert ccm(*args)[0] == 0
    assert ccm(*args)[0] == 0  # the same run again: allowed, the same files
    assert len(list((out / "ccm").iterdir())) == 21
    write_json(anim, anim_for(BEND_ANIM, fps=10, duration=1))  # edited: fewer frames
    status, err = ccm(*args)
    assert status == 2 and "anim anim.json (changed since)" in err
    status, err = ccm(*args, "--overwrite")
    assert status == 0, err
    assert len(list((out / "ccm").iterdir())) == 11


def test_a_manifest_that_is_a_fifo_or_not_a_manifest_is_an_error(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "manifest.json")
    status, err = ccm("deform", rig, anim, "-o", out, "--resume")
    assert status == 2 and "FIFO" in err
    (out / "manifest.json").unlink()
    (out / "manifest_00000-00005.json").write_text("[1, 2]")
    status, err = ccm("deform", rig, anim, "-o", out, "--frames", "0:5")
    assert status == 2 and "not a ccm manifest" in err
    assert len(err.strip().splitlines()) == 1


def test_resume_redraws_a_kept_frame_that_is_a_fifo(inputs, tmp_path):
    rig, anim = inputs
    out = tmp_path / "out"
    args = ("deform", rig, anim, "-o", out, "--format", "csv")
    assert ccm(*args)[0] == 0
    frame = out / "ccm" / "frame_00003.csv"
    expected = frame.read_bytes()
    frame.unlink()
    os.mkfifo(frame)
    status, err = ccm(*args, "--resume")
    assert status == 0, err
    assert files.is_regular(frame) and frame.read_bytes() == expected


def _tree_bytes(root: Path) -> dict:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_outputs_do_not_depend_on_the_environments_blas_threads(tmp_path):
    cylinder = ROOT / "samples" / "cylinder"
    trees = []
    for threads in (None, "4"):
        env = {k: v for k, v in os.environ.items() if k != "CI"}
        env["PYTHONPATH"] = str(ROOT)
        if threads:
            env.update(OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads)
        out = tmp_path / f"out-{threads}"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "ccm_cli.cli",
                "compare",
                str(cylinder / "rig.json"),
                str(cylinder / "anim.json"),
                "--methods",
                "lbs,psd,ccm,dqs",
                "-o",
                str(out),
                "--format",
                "csv,npy",
                "--frames",
                "30:45",
            ],
            env=env,
            check=True,
            capture_output=True,
        )
        trees.append(_tree_bytes(out))
    assert trees[0] == trees[1]


def test_compare_shards_merge_into_the_whole_runs_files_byte_for_byte(inputs, tmp_path):
    rig, anim = inputs
    common = ("--methods", "lbs,ccm", "--gif", "--format", "csv,png,npy", "--size", "64")
    assert ccm("compare", rig, anim, "-o", tmp_path / "full", *common)[0] == 0
    shards = tmp_path / "shards"
    for frames in ("0:4", "4:9", "9:"):
        status, err = ccm("compare", rig, anim, "-o", shards, *common, "--frames", frames)
        assert status == 0, err
    names = sorted(p.name for p in shards.iterdir())
    # A shard writes its metrics under its frames, and no whole-run outputs.
    assert "metrics_00004-00009.csv" in names
    whole = {"metrics.csv", "metrics.png", "compare.gif", "manifest.json", "index.html"}
    assert not whole & set(names)
    status, err = ccm("compare", rig, anim, "-o", shards, *common, "--merge")
    assert status == 0, err
    assert _tree_bytes(shards) == _tree_bytes(tmp_path / "full")


def test_merge_refuses_shards_that_do_not_join_up(inputs, tmp_path):
    rig, anim = inputs
    common = ("--methods", "lbs,ccm", "--format", "csv", "--size", "64")
    out = tmp_path / "shards"
    for frames in ("0:4", "6:"):
        assert ccm("compare", rig, anim, "-o", out, *common, "--frames", frames)[0] == 0
    before = _tree_bytes(out)
    status, err = ccm("compare", rig, anim, "-o", out, *common, "--merge")
    assert status == 2 and "frames 4 to 5 missing" in err
    assert len(err.strip().splitlines()) == 1
    assert _tree_bytes(out) == before
