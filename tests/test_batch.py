"""`ccm batch`: a library of rigs and animations gives the bytes of the single
commands, on the local pool and on a Dask cluster (a `distributed.LocalCluster`
of 2 worker processes on 127.0.0.1, started in a helper process so that this
one never holds Dask's threads while other tests fork); a worker killed in the
middle of the batch costs nothing; bad job files stop the batch before
anything is written."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import BEND_ANIM, ROOT, anim_for, run_ccm, strip_rig, write_json

from ccm_cli.batch import jobsfile, schedulers, tasks

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX processes")

RIGS = ("hero", "villain", "sidekick")
WAVE = {"lower": {"rotation": [{"t": 0, "value": 0}, {"t": 1.5, "value": -60}]}}
#: Seconds a batch may take on a loaded 2-core machine.
PATIENCE = 240


ccm = run_ccm


def ccm_process(*args, timeout=PATIENCE) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ccm_cli.cli", *map(str, args)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def tree(folder: Path) -> dict:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def assert_same_tree(expected: dict, got: dict) -> None:
    assert sorted(got) == sorted(expected)
    differ = [k for k in expected if expected[k] != got[k]]
    assert not differ, differ[:5]


# -- the library ---------------------------------------------------------------------


def make_library(root: Path) -> Path:
    """3 rigs (characters/<name>/rig.json) × 2 animations, and a jobs file
    running lbs and ccm on each (a compare job, whose method folders are
    what deform writes)."""
    for seed, name in enumerate(RIGS):
        folder = root / "characters" / name
        folder.mkdir(parents=True)
        write_json(folder / "rig.json", strip_rig(7, seed=seed))
    (root / "anims").mkdir()
    write_json(root / "anims" / "bend.json", anim_for(BEND_ANIM))
    write_json(root / "anims" / "wave.json", anim_for(WAVE, duration=1.5))
    jobs = root / "jobs.toml"
    jobs.write_text(
        textwrap.dedent(
            """\
            methods = ["lbs", "ccm"]
            formats = ["svg", "csv", "npy"]
            size = 48

            [[jobs]]
            rigs = "characters/*/rig.json"
            animations = "anims/*.json"
            """
        )
    )
    return jobs


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """The library, and its outputs by the single commands: ``compare`` per
    rig and animation (the batch's tree), ``deform`` per method (12 runs)."""
    root = tmp_path_factory.mktemp("library")
    jobs = make_library(root)
    compared, deformed = root / "compared", root / "deformed"
    for name in RIGS:
        rig = root / "characters" / name / "rig.json"
        for anim in ("bend", "wave"):
            args = [rig, root / "anims" / f"{anim}.json", "--format", "svg,csv,npy", "--size", 48]
            out = compared / name / anim
            status, err = ccm("compare", *args, "--methods", "lbs,ccm", "-o", out)
            assert status == 0, err
            for method in ("lbs", "ccm"):
                out = deformed / name / anim / method
                status, err = ccm("deform", *args, "--method", method, "-o", out)
                assert status == 0, err
    return jobs, tree(compared), tree(deformed)


def check_library(out: Path, library) -> None:
    """``out`` holds the compare runs' tree byte for byte, and each method
    folder is the deform run's, with a complete batch.json beside."""
    _, compared, deformed = library
    got = tree(out)
    batch = json.loads(got.pop("batch.json"))
    assert_same_tree(compared, got)
    for path, data in deformed.items():
        name, anim, method, *rest = path.split("/")
        if rest != ["manifest.json"]:
            assert got[f"{name}/{anim}/{'/'.join(rest)}"] == data, path
    assert batch["format"] == "ccm-batch"
    assert batch["status"] == {"complete": 6}
    assert sorted(j["job"] for j in batch["jobs"]) == sorted(
        f"{name}/{anim}" for name in RIGS for anim in ("bend", "wave")
    )
    assert all(j["manifest"] == f"{j['job']}/manifest.json" for j in batch["jobs"])


def test_local_batch_writes_the_bytes_of_the_single_commands(library, tmp_path):
    jobs = library[0]
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out, "--workers", "2")
    assert status == 0, err
    assert "6 jobs (6 complete)" in err and "frames/s" in err
    check_library(out, library)


# -- a Dask cluster ------------------------------------------------------------------

CLUSTER = textwrap.dedent(
    """\
    import json, os, sys
    from distributed import Client, LocalCluster

    if __name__ == "__main__":
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
            host="127.0.0.1", dashboard_address="127.0.0.1:0",
        )
        client = Client(cluster)
        def pids():
            client.wait_for_workers(2)
            return sorted(client.run(os.getpid).values())
        print(json.dumps({"address": cluster.scheduler_address, "pids": pids()}), flush=True)
        for line in sys.stdin:
            print(json.dumps({"pids": pids()}), flush=True)
        client.close()
        cluster.close()
    """
)


class Cluster:
    """A LocalCluster in a helper process: its address, and its workers' pids."""

    def __init__(self, folder: Path):
        pytest.importorskip("distributed")
        script = folder / "cluster.py"
        script.write_text(CLUSTER)
        self.process = subprocess.Popen(
            [sys.executable, str(script)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=_env(),
            cwd=folder,
        )
        first = json.loads(self.process.stdout.readline())
        self.address = first["address"]
        assert self.address.startswith("tcp://127.0.0.1:")

    def pids(self) -> list[int]:
        self.process.stdin.write("pids\n")
        self.process.stdin.flush()
        return json.loads(self.process.stdout.readline())["pids"]

    def close(self) -> None:
        self.process.stdin.close()
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    pytest.importorskip("distributed")
    cluster = Cluster(tmp_path_factory.mktemp("cluster"))
    yield cluster
    cluster.close()


def test_cluster_batch_writes_the_bytes_of_the_single_commands(library, cluster, tmp_path):
    out = tmp_path / "out"
    done = ccm_process("batch", library[0], "-o", out, "--scheduler", cluster.address)
    assert done.returncode == 0, done.stderr
    assert "Dask cluster at tcp://127.0.0.1:" in done.stderr
    check_library(out, library)


# -- workers killed ------------------------------------------------------------------


def long_job(root: Path) -> tuple[Path, Path]:
    """One rig and a long animation of PNG frames: a batch of many tasks."""
    rig = write_json(root / "rig.json", strip_rig(9))
    anim = write_json(root / "anim.json", anim_for(BEND_ANIM, fps=120, duration=1.5))
    jobs = root / "jobs.toml"
    jobs.write_text(
        'rigs = "rig.json"\nanimations = "anim.json"\nmethods = ["ccm"]\n'
        'formats = ["png", "csv", "npy"]\nsize = 96\n'
    )
    return jobs, rig, anim


def kill_when_frames_appear(process, out: Path, pids) -> int:
    """SIGKILL one of ``pids()`` once the batch has written a few frames."""
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline and process.poll() is None:
        if len(list(out.glob("*/*/ccm/frame_*.png"))) >= 5:
            victims = pids()
            assert victims, "no worker to kill"
            os.kill(victims[0], signal.SIGKILL)
            return victims[0]
        time.sleep(0.02)
    pytest.fail("the batch wrote no frames")


def check_against_deform(tmp_path, rig, anim, out):
    ref = tmp_path / "ref"
    status, err = ccm("deform", rig, anim, "-o", ref, "--format", "png,csv,npy", "--size", 96)
    assert status == 0, err
    # rig.json and anim.json take the name of their folder.
    assert_same_tree(tree(ref), tree(out / "walker" / "walker"))


def test_a_killed_local_worker_loses_nothing(tmp_path):
    psutil = pytest.importorskip("psutil")
    root = tmp_path / "walker"
    root.mkdir()
    jobs, rig, anim = long_job(root)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "ccm_cli.cli", "batch", str(jobs), "-o", str(out)]
    process = subprocess.Popen(
        [*command, "--workers", "2"], env=_env(), stderr=subprocess.PIPE, text=True
    )

    def workers():
        children = psutil.Process(process.pid).children()
        return [c.pid for c in children if "resource_tracker" not in " ".join(c.cmdline())]

    kill_when_frames_appear(process, out, workers)
    _, err = process.communicate(timeout=PATIENCE)
    assert process.returncode == 0, err
    assert "workers died, the pool was started again 1 time;" in err
    check_against_deform(tmp_path, rig, anim, out)


def test_a_killed_cluster_worker_loses_nothing(cluster, tmp_path):
    root = tmp_path / "walker"
    root.mkdir()
    jobs, rig, anim = long_job(root)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "ccm_cli.cli", "batch", str(jobs), "-o", str(out)]
    process = subprocess.Popen(
        [*command, "--scheduler", cluster.address], env=_env(), stderr=subprocess.PIPE, text=True
    )
    before = cluster.pids()
    killed = kill_when_frames_appear(process, out, lambda: before)
    _, err = process.communicate(timeout=PATIENCE)
    assert process.returncode == 0, err
    assert killed not in cluster.pids()  # the nanny started another worker
    check_against_deform(tmp_path, rig, anim, out)


# -- jobs files ----------------------------------------------------------------------


def small_library(root: Path, jobs_text: str) -> Path:
    """Two rigs (a.rig.json, b/rig.json) and an animation, with ``jobs_text``."""
    write_json(root / "a.rig.json", strip_rig(5, seed=1))
    (root / "b").mkdir()
    write_json(root / "b" / "rig.json", strip_rig(5, seed=2))
    write_json(root / "walk.anim.json", anim_for(BEND_ANIM, duration=0.5))
    jobs = root / "jobs.toml"
    jobs.write_text(textwrap.dedent(jobs_text))
    return jobs


CSV_JOBS = """\
    formats = "csv"
    [[jobs]]
    rigs = ["a.rig.json", "b/*.json"]
    animations = "*.anim.json"
    """


def test_stems_name_the_folders(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    found = jobsfile.read(jobs)
    assert [j.name for j in found] == ["a/walk", "b/walk"]  # b/rig.json: its folder's name
    assert [j.command for j in found] == ["deform", "deform"]
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out, "--workers", "1")
    assert status == 0, err
    assert sorted(p.name for p in (out / "a" / "walk" / "ccm").iterdir())[:2] == [
        "frame_00000.csv",
        "frame_00001.csv",
    ]
    ref = tmp_path / "ref"
    status, err = ccm("deform", tmp_path / "b" / "rig.json", tmp_path / "walk.anim.json",
                      "-o", ref, "--format", "csv")  # fmt: skip
    assert status == 0, err
    assert_same_tree(tree(ref), tree(out / "b" / "walk"))


@pytest.mark.parametrize(
    "text, expected",
    [
        (CSV_JOBS.replace("formats", "formts"), r"jobs.toml: formts: unknown key"),
        (
            CSV_JOBS + "    sizes = 3\n",
            r"jobs.toml: jobs\[0\]\.sizes: unknown key",
        ),
        (
            CSV_JOBS.replace('"*.anim.json"', '"anims/*.json"'),
            r"jobs.toml: jobs\[0\]\.animations: 'anims/\*\.json' \(for rig .*a\.rig\.json\): "
            "matches no file",
        ),
        (
            CSV_JOBS.replace("b/*.json", "c/*.json"),
            r"jobs\[0\]\.rigs: 'c/\*\.json': matches no file",
        ),
        (
            CSV_JOBS + "    methods = ['lbs', 'dqs']\n    command = 'deform'\n",
            r"jobs\[0\]\.command",
        ),
        (CSV_JOBS + "    methods = ['ccm:tension=9']\n", r"jobs\[0\]\.methods: .*tension"),
        (CSV_JOBS + "    frames = '50:60'\n", r"jobs\[0\] a/walk: .*frames.*no frames in range"),
        ("rigs = 'a.rig.json'\n", r"jobs.toml: top level: expected 'animations'"),
        ("rigs = [\n", r"jobs.toml: not valid TOML"),
        (
            CSV_JOBS + "    [[jobs]]\n    rigs = 'b/rig.json'\n    animations = 'walk.anim.json'\n",
            r"jobs\[0\] b/walk and jobs\[1\] b/walk both write OUT/b/walk",
        ),
    ],
)
def test_a_bad_jobs_file_exits_2_naming_the_job(tmp_path, text, expected):
    jobs = small_library(tmp_path, text)
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out)
    assert status == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert re.search(expected, err), err
    assert not out.exists()


def test_two_rigs_of_one_stem_are_refused(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    (tmp_path / "a").mkdir()
    write_json(tmp_path / "a" / "rig.json", strip_rig(5, seed=3))
    jobs.write_text(CSV_JOBS.replace('"b/*.json"', '"a/rig.json"'))
    status, err = ccm("batch", jobs, "-o", tmp_path / "out")
    assert status == 2
    assert re.search(r"rigs .*a\.rig\.json and .*a/rig\.json have one stem 'a'", err), err


def bad_rig(path: Path) -> Path:
    rig = strip_rig(5, seed=2)
    rig["parts"][0]["weights"][3] = {"upper": 0.5}
    return write_json(path, rig)


def test_a_rig_that_fails_validation_stops_the_batch_before_anything_runs(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    bad_rig(tmp_path / "b" / "rig.json")
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out)
    assert status == 2
    assert re.search(
        r"^ccm: .*jobs.toml: jobs\[0\] b/walk: .*b/rig.json: parts\[0\]\.weights\[3\]", err
    ), err
    assert not out.exists()


def test_keep_going_runs_the_good_jobs_and_exits_1(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    bad_rig(tmp_path / "b" / "rig.json")
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out, "--keep-going", "--workers", "1")
    assert status == 1, err
    assert "invalid: jobs[0] b/walk" in err and "1 complete, 1 invalid" in err
    batch = json.loads((out / "batch.json").read_text())
    assert [(j["job"], j["status"]) for j in batch["jobs"]] == [
        ("a/walk", "complete"),
        ("b/walk", "invalid"),
    ]
    assert "weights[3]" in batch["jobs"][1]["error"]
    assert (out / "a" / "walk" / "manifest.json").exists() and not (out / "b").exists()


def test_a_bad_frame_found_while_checking_writes_nothing(tmp_path):
    # DQS refuses a bone whose relative motion scales (SPEC §3).
    jobs = small_library(tmp_path, CSV_JOBS + "    methods = ['dqs']\n")
    scaled = {"lower": {"scale": [{"t": 0, "value": [1, 1]}, {"t": 0.5, "value": [1.5, 1]}]}}
    write_json(tmp_path / "walk.anim.json", anim_for(scaled, duration=0.5))
    out = tmp_path / "out"
    status, err = ccm("batch", jobs, "-o", out, "--workers", "2")
    assert status == 2, err
    assert re.search(r"jobs\[0\] [ab]/walk: .*walk.anim.json: frame \d+: .*scale", err), err
    assert not out.exists()


def test_resume_skips_complete_jobs_and_written_frames(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    out = tmp_path / "out"
    assert ccm("batch", jobs, "-o", out, "--workers", "1")[0] == 0
    first = tree(out)
    # b/walk interrupted: its manifest marked incomplete, two frames missing.
    manifest = out / "b" / "walk" / "manifest.json"
    data = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**data, "complete": False, "files": {}}))
    for name in ("frame_00002.csv", "frame_00004.csv"):
        (out / "b" / "walk" / "ccm" / name).unlink()
    kept = out / "b" / "walk" / "ccm" / "frame_00003.csv"
    stamp = kept.stat().st_mtime_ns
    status, err = ccm("batch", jobs, "-o", out, "--resume", "--workers", "1")
    assert status == 0, err
    assert "1 complete, 1 skipped" in err
    assert tree(out).keys() == first.keys()
    assert all(tree(out)[k] == first[k] for k in first if k != "batch.json")
    assert kept.stat().st_mtime_ns == stamp
    statuses = [j["status"] for j in json.loads((out / "batch.json").read_text())["jobs"]]
    assert statuses == ["skipped", "complete"]


def test_a_job_folder_holding_another_run_is_refused(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    out = tmp_path / "out"
    ccm("deform", tmp_path / "a.rig.json", tmp_path / "walk.anim.json", "-o", out / "a" / "walk",
        "--method", "lbs", "--format", "csv")  # fmt: skip
    status, err = ccm("batch", jobs, "-o", out)
    assert status == 2
    assert "jobs[0] a/walk" in err and "holds another run" in err and "--overwrite" in err
    status, err = ccm("batch", jobs, "-o", out, "--overwrite", "--workers", "1")
    assert status == 0, err
    assert not list((out / "a" / "walk" / "lbs").iterdir())  # its files replaced


def test_an_out_holding_a_run_is_refused(tmp_path):
    jobs = small_library(tmp_path, CSV_JOBS)
    out = tmp_path / "out"
    ccm(
        "deform", tmp_path / "a.rig.json", tmp_path / "walk.anim.json", "-o", out, "--format", "csv"
    )
    status, err = ccm("batch", jobs, "-o", out)
    assert status == 2 and "holds a run (manifest.json)" in err


def test_an_unreachable_scheduler_is_a_usage_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(schedulers, "CONNECT_SECONDS", 2)
    jobs = small_library(tmp_path, CSV_JOBS)
    status, err = ccm("batch", jobs, "-o", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert status == 2
    assert "--scheduler tcp://127.0.0.1:9: cannot reach a Dask scheduler" in err


# -- cutting jobs into tasks ---------------------------------------------------------


@pytest.mark.parametrize(
    "span, per_frame, evaluate, chunk, seconds",
    [
        ((0, 1000), 1e-3, 1e-4, 64, 0.1),  # 100 frames a task: whole chunks
        ((5, 1000), 1e-3, 1e-4, 64, 1.0),
        ((0, 100), 0.01, 1e-5, 256, 0.1),  # drawing dominates: 10-frame tasks
        ((0, 100), 0.01, 0.005, 256, 0.1),  # evaluation is dear: fewer, longer
        ((3, 4), 0.01, 0.0, 256, 1.0),
        ((0, 50), 0.0, 0.0, 256, 1.0),
    ],
)
def test_tasks_cover_the_frames_once(span, per_frame, evaluate, chunk, seconds):
    cut = tasks.split(span, per_frame, evaluate, chunk, seconds)
    assert cut[0][0] == span[0] and cut[-1][1] == span[1]
    assert all(a < b for a, b in cut)
    assert all(cut[i][1] == cut[i + 1][0] for i in range(len(cut) - 1))
    for a, b in cut:
        if b - a >= chunk:
            assert b % chunk == 0 or b == span[1]


def test_tasks_shorter_than_a_chunk_repay_its_evaluation():
    cheap = tasks.split((0, 1000), 0.01, 1e-5, 256, 0.1)
    dear = tasks.split((0, 1000), 0.01, 0.005, 256, 0.1)
    assert [b - a for a, b in cheap[:2]] == [10, 10]
    # A 256-frame chunk evaluated for k frames: 256 * 0.005 / k <= 0.005 + 0.25 * 0.01.
    assert min(b - a for a, b in dear[:-1]) >= 256 * 0.005 / (0.005 + 0.25 * 0.01)


def test_a_long_animation_is_split():
    cut = tasks.split((0, 10_000), 0.01, 1e-4, 256, 1.0)
    assert len(cut) > 20  # one long animation does not serialize the batch


def test_ctrl_c_stops_the_batch_and_resume_finishes_it(tmp_path):
    root = tmp_path / "walker"
    root.mkdir()
    jobs, rig, anim = long_job(root)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "ccm_cli.cli", "batch", str(jobs), "-o", str(out)]
    process = subprocess.Popen(
        [*command, "--workers", "2"], env=_env(), stderr=subprocess.PIPE, text=True
    )
    kill_when_frames_appear(process, out, lambda: [process.pid])  # SIGKILL: a killed client
    process.communicate(timeout=PATIENCE)
    manifest = json.loads((out / "walker" / "walker" / "manifest.json").read_text())
    assert manifest["complete"] is False

    process = subprocess.Popen(
        [*command, "--workers", "2", "--resume"], env=_env(), stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + PATIENCE
    written = len(list(out.glob("*/*/ccm/frame_*.png")))
    while process.poll() is None and time.monotonic() < deadline:
        if len(list(out.glob("*/*/ccm/frame_*.png"))) >= written + 3:
            process.send_signal(signal.SIGINT)
            break
        time.sleep(0.02)
    _, err = process.communicate(timeout=PATIENCE)
    if process.returncode == 130:
        assert err.strip().splitlines()[-1] == "ccm: interrupted", err
        batch = json.loads((out / "batch.json").read_text())
        assert batch["jobs"][0]["status"] == "interrupted"
    else:  # the batch finished before the signal landed
        assert process.returncode == 0, err
    assert not [p for p in out.rglob("*") if p.name.startswith(".ccm-tmp-")]

    done = ccm_process("batch", jobs, "-o", out, "--workers", "2", "--resume")
    assert done.returncode == 0, done.stderr
    check_against_deform(tmp_path, rig, anim, out)
