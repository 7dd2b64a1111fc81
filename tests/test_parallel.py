"""Determinism of the frame writers: worker processes (``--jobs``) and
``--frames`` shards write exactly the bytes of a single in-process full run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import BEND_ANIM, anim_for, strip_rig, write_json

from ccm_cli import parallel, pipeline
from ccm_cli.cli import cli


@pytest.fixture
def files(tmp_path, monkeypatch):
    # Small runs render in-process; these tests want the pool.
    monkeypatch.setattr(parallel, "MIN_POOL_SECONDS", 0.0)
    # 61 frames: enough for a pool (parallel.MIN_POOL_FRAMES) and several tasks.
    rig = write_json(tmp_path / "rig.json", strip_rig(13, seed=2, interior=True))
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=30, duration=2))
    return rig, anim


def deform(rig, anim, out, *extra):
    result = CliRunner().invoke(
        cli,
        ["deform", str(rig), str(anim), "-o", str(out), "--format", "svg,png,csv,npy", *extra],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    return out


def tree(folder):
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


@pytest.mark.parametrize("method", ["ccm", "psd"])
def test_jobs_1_and_2_write_identical_files(files, tmp_path, method):
    assert 61 >= parallel.MIN_POOL_FRAMES
    one = tree(deform(*files, tmp_path / "one", "--method", method, "--jobs", "1"))
    two = tree(deform(*files, tmp_path / "two", "--method", method, "--jobs", "2"))
    assert len(one) == 3 * 61 + 2  # frames, vertices.npy and manifest.json
    assert one.keys() == two.keys()
    assert all(one[k] == two[k] for k in one)
    assert not any(".ccm-tmp-" in k for k in two)


def test_shards_concatenate_to_the_full_run(files, tmp_path):
    full = tree(deform(*files, tmp_path / "full", "--jobs", "1"))
    shards = {}
    # Shard bounds off the chunk grid, one shard through workers.
    bounds = [(0, 7, "1"), (7, 61, "2")]
    npy = []
    for a, b, jobs in bounds:
        out = tmp_path / f"shard{a}"
        part = tree(deform(*files, out, "--frames", f"{a}:{b}", "--jobs", jobs))
        name = f"ccm/vertices_{a:05d}-{b:05d}.npy"
        npy.append(np.load(out / name))
        del part[name]
        # Each shard describes itself in a manifest of its own name.
        manifest = json.loads(part.pop(f"manifest_{a:05d}-{b:05d}.json"))
        assert manifest["complete"] and manifest["run"]["frames"] == [a, b]
        assert len(manifest["files"]) == 3 * (b - a) + 1
        assert not shards.keys() & part.keys()
        shards.update(part)
    full_npy = full.pop("ccm/vertices.npy")
    full.pop("manifest.json")
    assert shards.keys() == full.keys()
    assert all(shards[k] == full[k] for k in full)
    joined = np.concatenate(npy)
    assert np.array_equal(joined, np.load(tmp_path / "full" / "ccm" / "vertices.npy"))
    assert joined.tobytes() == np.load(tmp_path / "full" / "ccm" / "vertices.npy").tobytes()
    assert len(full_npy) > 0


def test_engine_chunks_do_not_depend_on_the_range():
    """Every frame's positions are the same bits whichever range asks for it."""
    from ccm_cli import formats

    rig = formats.parse_rig(strip_rig(13, seed=4, interior=True))
    anim = formats.parse_anim(anim_for(BEND_ANIM, fps=200, duration=3))
    for spec in ("lbs", "psd", "ccm", "ccm:free_parameter=lbs"):
        full = pipeline.evaluate_positions(rig, anim, spec)
        for frames in (np.arange(3, 5), np.arange(250, 601), np.array([599, 0, 300])):
            part = pipeline.evaluate_positions(rig, anim, spec, frames)
            assert part.tobytes() == full[frames].tobytes()


def test_pool_writes_every_submitted_frame_once(tmp_path, monkeypatch):
    """Batches of several methods and sizes, an empty one among them: each
    frame is written once, by the parent or a worker, and counted once."""
    from ccm_cli.layout import PartLayout
    from ccm_cli.output import CsvWriter

    per_frame = parallel.frame_seconds(("csv",), 4)
    monkeypatch.setattr(parallel, "TASK_SECONDS", 3 * per_frame)
    monkeypatch.setattr(parallel, "TAIL_TASK_SECONDS", per_frame)
    parts = [PartLayout("p", 0, 4)]
    folders = [tmp_path / "a", tmp_path / "b"]
    for folder in folders:
        folder.mkdir()
    targets = [parallel.Target(folder, None, ("csv",)) for folder in folders]
    writer = parallel.FrameWriter(targets, parts, 5)
    positions = np.random.default_rng(5).normal(size=(40, 4, 2))
    segments = np.zeros((40, 1, 2, 2))
    batches = [(0, 0, 7), (1, 0, 7), (0, 7, 7), (0, 7, 33), (1, 7, 9), (0, 33, 34)]
    counted = []
    with parallel.RenderPool(writer, 3, counted.append) as pool:
        assert pool.task_frames == 3 and pool.tail_frames == 1
        assert pool.hold == 3 * parallel.TASKS_PER_WORKER * 2
        for method, a, b in batches:
            pool.submit(method, np.arange(a, b), positions[a:b], segments[a:b])
    assert sum(counted) == 34 + 9
    encode = CsvWriter(parts).encode
    for folder, last in zip(folders, (34, 9), strict=True):
        names = sorted(p.name for p in folder.iterdir())
        assert names == [f"frame_{f:05d}.csv" for f in range(last)]
        for f in range(last):
            assert (folder / f"frame_{f:05d}.csv").read_bytes() == encode(positions[f])
