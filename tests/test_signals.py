"""Signals: Ctrl-C stops a run promptly with exit 130 and one line, and leaves
whole files only; SIGKILL too leaves whole frames (every file is written under
a temporary name and renamed into place, `output.py`).

The run is a real ``ccm`` process on an animation long enough to be caught in
the middle of writing PNGs; the signal goes out once a few frames exist.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import BEND_ANIM, ROOT, anim_for, strip_rig, write_json

from ccm_cli import files, output

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

#: Vertices of `strip_rig()`: every CSV has a header and this many rows.
N_VERTICES = 18
#: Seconds a stopped run may take to exit: generous for a loaded CI machine.
PROMPT = 10.0


def start(tmp_path: Path, jobs: int = 1) -> tuple[subprocess.Popen, Path]:
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=200, duration=30.0))
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    command = [sys.executable, "-c", "from ccm_cli.cli import main; main()"]
    command += [
        "deform",
        str(rig),
        str(anim),
        "-o",
        str(out),
        "--format",
        "png,csv",
        "--size",
        "64",
    ]
    command += ["--jobs", str(jobs)]
    # A session of its own: the signal goes to the whole process group, as
    # Ctrl-C on a terminal does (worker processes included).
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=tmp_path,
        start_new_session=True,
    )
    return process, out / "ccm"


def wait_for_frames(process: subprocess.Popen, folder: Path, count: int = 6) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if folder.is_dir() and len(list(folder.glob("frame_*"))) >= count:
            return
        if process.poll() is not None:
            pytest.fail(f"ccm ended before writing {count} frames: {process.stderr.read()!r}")
        time.sleep(0.02)
    process.kill()
    pytest.fail("ccm wrote no frames in 120 s")


def assert_whole_frames(folder: Path) -> None:
    from PIL import Image

    pngs = sorted(folder.glob("frame_*.png"))
    csvs = sorted(folder.glob("frame_*.csv"))
    assert pngs and csvs
    for path in pngs:
        with Image.open(io.BytesIO(path.read_bytes())) as image:
            image.load()  # decodes every byte: a truncated PNG raises
        assert image.size[0] == 64 or image.size[1] == 64
    for path in csvs:
        rows = path.read_text().splitlines()
        assert rows[0] == "part,vertex,x,y" and len(rows) == 1 + N_VERTICES, path.name
        assert all(len(row.split(",")) == 4 for row in rows[1:]), path.name


def temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(files.TEMP_PREFIX))


@pytest.mark.parametrize(
    "jobs",
    [
        1,
        2,
    ],
)
def test_ctrl_c_stops_promptly_with_130_and_whole_files(tmp_path, jobs):
    process, folder = start(tmp_path, jobs)
    wait_for_frames(process, folder)
    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGINT)
    try:
        _, err = process.communicate(timeout=PROMPT)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"ccm did not stop within {PROMPT} s of SIGINT")
    took = time.monotonic() - sent
    assert process.returncode == 130, err
    assert err.decode().splitlines() == ["ccm: interrupted"], err
    assert took < PROMPT
    # Stopped mid-run: not every frame was written, and those that were are whole.
    assert len(list(folder.glob("frame_*.png"))) < 6001
    assert_whole_frames(folder)
    assert temp_files(folder) == []


@pytest.mark.parametrize("jobs", [1, 2])
def test_sigkill_leaves_whole_frames(tmp_path, jobs):
    process, folder = start(tmp_path, jobs)
    wait_for_frames(process, folder)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=PROMPT)
    assert process.returncode == -signal.SIGKILL
    # A temporary file caught before its rename may remain after SIGKILL (nothing
    # runs to remove it); it never has a frame's name.
    assert all(not name.startswith("frame_") for name in temp_files(folder))
    assert_whole_frames(folder)


def test_an_interrupted_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    def interrupted(src, dst, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        files.atomic_write(tmp_path / "frame_00000.csv", b"part,vertex,x,y\n")
    assert temp_files(tmp_path) == []


def test_an_interrupted_npy_leaves_no_temporary_file(tmp_path):
    writer = output.NpyWriter(tmp_path / "vertices.npy", 4, 3)
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_a_c_extension_turned_into_another_error_still_exits_130(monkeypatch, capsys):
    # matplotlib's Agg makes a ValueError of an exception raised in its Python
    # callbacks: the Ctrl-C that raised it must still end the run as one.
    from ccm_cli import cli

    def interrupted_drawing(**kwargs):
        try:
            cli._on_sigint(signal.SIGINT, None)
        except BaseException:
            raise ValueError("Invalid affine transformation matrix") from None

    monkeypatch.setattr(cli.cli, "main", interrupted_drawing)
    with pytest.raises(SystemExit) as exit:
        cli.main(["deform"])
    assert exit.value.code == 130
    assert capsys.readouterr().err.strip() == "ccm: interrupted"
    # A later run in the same process starts with no interrupt pending.
    monkeypatch.setattr(cli.cli, "main", lambda **kwargs: 0)
    with pytest.raises(SystemExit) as exit:
        cli.main(["deform"])
    assert exit.value.code == 0
