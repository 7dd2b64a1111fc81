"""The one writer and reader of files (`ccm_cli.files`): atomic, never through
a symlink, with the user's umask; regular files only on the way in."""

from __future__ import annotations

import os
import stat

import pytest

from ccm_cli import files
from ccm_cli.errors import InputError, OutputError


def test_atomic_write_replaces_a_planted_symlink_instead_of_following_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / "frame_00000.csv").symlink_to(victim)
    files.atomic_write(out / "frame_00000.csv", b"new")
    assert victim.read_text() == "keep"
    assert not (out / "frame_00000.csv").is_symlink()
    assert (out / "frame_00000.csv").read_bytes() == b"new"


def test_atomic_write_refuses_a_symlinked_folder(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "ccm").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(OutputError, match="symlink"):
        files.atomic_write(out / "ccm" / "frame_00000.csv", b"x")
    assert list(elsewhere.iterdir()) == []
    with pytest.raises(OutputError, match="symlink"):
        files.make_folder(out / "ccm")


def test_temporary_names_are_fresh_so_planted_links_miss_them(tmp_path):
    names = {files.temp_name("frame_00000.png") for _ in range(100)}
    assert len(names) == 100
    assert all(n.startswith(f"{files.TEMP_PREFIX}{os.getpid()}-") for n in names)


def test_files_get_the_users_umask(tmp_path):
    old = os.umask(0o022)
    try:
        files.atomic_write(tmp_path / "a", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) == 0o644


def test_an_aborted_file_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), files.AtomicFile(tmp_path / "a") as out:
        out.write(b"half")
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_read_regular_refuses_a_fifo_without_hanging(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="FIFO"):
        files.read_regular(fifo)


def test_read_regular_refuses_a_device_and_bounds_the_size(tmp_path):
    with pytest.raises(InputError, match="character device"):
        files.read_regular("/dev/zero")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 1000)
    with pytest.raises(InputError, match="over the limit"):
        files.read_regular(big, limit=999)
    assert files.read_regular(big, limit=1000) == b"x" * 1000


def test_read_regular_without_follow_refuses_a_symlink(tmp_path):
    (tmp_path / "real").write_bytes(b"x")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(InputError, match="symlink"):
        files.read_regular(tmp_path / "link", follow=False)
    assert files.read_regular(tmp_path / "link") == b"x"
