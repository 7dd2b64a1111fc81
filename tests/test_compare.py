"""`ccm compare` end to end on a small rig built here: every method's frames as
`deform` writes them, one side-by-side frame per animation frame, metrics.csv
agreeing with the written vertex CSVs, sample errors where defined, overlay,
GIF, and byte-identical reruns."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from ccm_cli import pipeline
from ccm_cli.cli import cli, main
from ccm_cli.comparison import CSV_HEADER

OUTLINE = [[0, 10], [50, 10], [100, 10], [150, 10], [200, 10],
           [200, -10], [150, -10], [100, -10], [50, -10], [0, -10]]  # fmt: skip
HAND = [[210, 8], [230, 8], [230, -8], [210, -8]]
SAMPLE = {"2": [92.0, 17.0], "7": [107.0, -7.0]}
RIG = {
    "format": "ccm-rig",
    "version": 1,
    "name": "strip",
    "bones": [
        {"name": "upper", "parent": None, "length": 100},
        {"name": "lower", "parent": "upper", "x": 100, "length": 100},
    ],
    "parts": [
        {
            "name": "arm",
            "outline": OUTLINE,
            "weights": [
                {"upper": 1},
                {"upper": 0.75, "lower": 0.25},
                {"upper": 0.5, "lower": 0.5},
                {"upper": 0.25, "lower": 0.75},
                {"lower": 1},
                {"lower": 1},
                {"upper": 0.25, "lower": 0.75},
                {"upper": 0.5, "lower": 0.5},
                {"upper": 0.75, "lower": 0.25},
                {"upper": 1},
            ],  # fmt: skip
            "clusters": [{"name": "elbow", "vertices": [2, 7]}],
        },
        {
            "name": "hand",
            "outline": HAND,
            "weights": [{"lower": 1}] * 4,
            "interior": [[220, 0]],
            "interior_weights": [{"lower": 1}],
            "triangles": [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
        },
    ],
    "poses": {"bend90": {"lower": {"rotation": 90}}},
    "cluster_samples": [{"pose": "bend90", "part": "arm", "positions": SAMPLE}],
    "psd_shapes": [{"pose": "bend90", "part": "arm", "positions": SAMPLE}],
}
# 7 frames at 4 fps; frame 4 is exactly at bend90.
ANIM = {
    "format": "ccm-anim",
    "version": 1,
    "fps": 4,
    "duration": 1.5,
    "tracks": {
        "lower": {
            "rotation": [{"t": 0, "value": 0}, {"t": 1, "value": 90}, {"t": 1.5, "value": 45}]
        }
    },
}
FRAMES = 7
SAMPLE_FRAME = 4
METHODS = "lbs,psd,ccm,dqs,ccm:tension=0"
LABELS = ["lbs", "psd", "ccm", "dqs", "ccm_tension-0"]


@pytest.fixture
def files(tmp_path) -> tuple[str, str]:
    rig, anim = tmp_path / "rig.json", tmp_path / "anim.json"
    rig.write_text(json.dumps(RIG))
    anim.write_text(json.dumps(ANIM))
    return str(rig), str(anim)


def _compare(files, out: Path, *args: str):
    result = CliRunner().invoke(
        cli, ["compare", *files, "-o", str(out), "--size", "64", *args], catch_exceptions=False
    )
    return result


def _shoelace(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def _outlines(path: Path) -> list[np.ndarray]:
    rows = list(csv.DictReader(path.read_text().splitlines()))
    out = []
    for part in RIG["parts"]:
        pts = [(float(r["x"]), float(r["y"])) for r in rows if r["part"] == part["name"]]
        out.append(np.array(pts[: len(part["outline"])]))
    return out


def _metrics(out: Path, name: str = "metrics.csv") -> list[dict]:
    return list(csv.DictReader(io.StringIO((out / name).read_text())))


def test_writes_every_method_compare_frames_and_metrics(files, tmp_path):
    out = tmp_path / "out"
    result = _compare(files, out, "--methods", METHODS, "--format", "csv,png")
    assert result.exit_code == 0, result.output
    for label in LABELS:
        names = sorted(p.name for p in (out / label).iterdir())
        assert names == sorted(
            f"frame_{n:05d}.{ext}" for n in range(FRAMES) for ext in ("csv", "png")
        )
    compare = sorted(p.name for p in (out / "compare").iterdir())
    assert compare == [f"frame_{n:05d}.png" for n in range(FRAMES)]
    width, height = Image.open(out / "compare" / "frame_00000.png").size
    # Five panels of --size 64 (the strip is wide), the cluster's inset under
    # each and the marker legend under all.
    assert width == 5 * 64 and height > 64
    assert (out / "metrics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    assert (out / "metrics.csv").read_text().startswith(CSV_HEADER)
    rows = _metrics(out)
    assert [(int(r["frame"]), r["method"]) for r in rows] == [
        (n, m) for n in range(FRAMES) for m in METHODS.split(",")
    ]
    bind = _outlines(out / "lbs" / "frame_00000.csv")
    bind_area = sum(_shoelace(p) for p in bind)
    bind_perimeter = sum(np.linalg.norm(np.roll(p, -1, 0) - p, axis=1).sum() for p in bind)
    for r in rows:
        label = r["method"].replace(":", "_").replace("=", "-")
        parts = _outlines(out / label / f"frame_{int(r['frame']):05d}.csv")
        area = sum(_shoelace(p) for p in parts) / bind_area
        perimeter = sum(np.linalg.norm(np.roll(p, -1, 0) - p, axis=1).sum() for p in parts)
        assert float(r["area_ratio"]) == pytest.approx(area, abs=1e-6)
        assert float(r["perimeter_ratio"]) == pytest.approx(perimeter / bind_perimeter, abs=1e-6)
        assert r["simple"] in ("true", "false")
        assert float(r["edge_distortion"]) >= 0
        if int(r["frame"]) == SAMPLE_FRAME:
            error = float(r["sample_error"])
            if r["method"].split(":")[0] in ("ccm", "psd"):
                assert error <= 1e-9
            else:
                assert error > 1.0  # LBS and DQS miss the artist's positions
        else:
            assert r["sample_error"] == ""
    # Rest pose: every ratio exactly as bound.
    assert all(float(r["area_ratio"]) == pytest.approx(1.0, abs=1e-12) for r in rows[:5])

    lines = result.stdout.strip().splitlines()
    assert lines[0].split()[0] == "method"
    table = {line.split()[0]: line.split() for line in lines[1:]}
    assert list(table) == METHODS.split(",")
    assert [table[m][-1] for m in METHODS.split(",")] == ["0", "2", "2", "0", "2"]
    assert table["lbs"][3] == f"0/{FRAMES}"


def test_method_folders_are_what_deform_writes(files, tmp_path):
    out, alone = tmp_path / "out", tmp_path / "alone"
    assert _compare(files, out, "--methods", "lbs,ccm:tension=0").exit_code == 0
    result = CliRunner().invoke(
        cli, ["deform", *files, "-o", str(alone), "--method", "ccm:tension=0", "--size", "64"]
    )
    assert result.exit_code == 0, result.output
    folder = "ccm_tension-0"
    names = sorted(p.name for p in (alone / folder).iterdir())
    assert names == sorted(p.name for p in (out / folder).iterdir())
    for name in names:
        assert (alone / folder / name).read_bytes() == (out / folder / name).read_bytes()


def test_two_runs_are_byte_identical(files, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert _compare(files, out, "--methods", "lbs,ccm,dqs", "--gif").exit_code == 0
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    assert Path("compare.gif") in files_a and Path("metrics.png") in files_a
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_overlay_and_gif(files, tmp_path):
    side, over = tmp_path / "side", tmp_path / "over"
    assert _compare(files, side, "--methods", "lbs,dqs", "--format", "csv").exit_code == 0
    result = _compare(files, over, "--methods", "lbs,dqs", "--format", "csv", "--overlay", "--gif")
    assert result.exit_code == 0, result.output
    w_side, h_side = Image.open(side / "compare" / "frame_00003.png").size
    w_over, h_over = Image.open(over / "compare" / "frame_00003.png").size
    assert w_side == 2 * w_over and h_side > h_over  # insets and legend under the panels
    gif = Image.open(over / "compare.gif")
    assert gif.size == (w_over, h_over)
    assert gif.n_frames == FRAMES
    # The GIF's frames are the compare frames (up to its palette).
    gif.seek(3)
    frame = np.asarray(gif.convert("RGB"), dtype=np.int16)
    png = np.asarray(Image.open(over / "compare" / "frame_00003.png").convert("RGB"), np.int16)
    assert np.sqrt(np.mean((frame - png) ** 2)) < 4.0
    # Two methods in their own colours: LBS blue, DQS purple.
    colours = {tuple(c) for c in png.reshape(-1, 3).tolist()}
    assert (0x1F, 0x77, 0xB4) in colours and (0x94, 0x67, 0xBD) in colours


def test_frames_range_writes_only_those(files, tmp_path):
    out = tmp_path / "out"
    assert _compare(files, out, "--methods", "ccm", "--frames", "3:5", "--gif").exit_code == 0
    assert sorted(p.name for p in (out / "compare").iterdir()) == [
        "frame_00003.png",
        "frame_00004.png",
    ]
    # A shard: its metrics under its frames, no GIF (`--merge` joins shards).
    rows = _metrics(out, "metrics_00003-00005.csv")
    assert [int(r["frame"]) for r in rows] == [3, 4]
    assert float(rows[1]["sample_error"]) <= 1e-9 and rows[0]["sample_error"] == ""
    assert not (out / "compare.gif").exists() and not (out / "metrics.csv").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--methods", "lbs,bogus"], "unknown method 'bogus'"),
        (["--methods", "lbs,,ccm"], "expected comma-separated method specs"),
        (["--methods", "ccm,ccm"], "both write folder 'ccm'"),
        (["--methods", "lbs:tension=1"], "does not apply to lbs"),
        (["--size", "3"], "--size 3"),
        (["--frames", "9:"], "no frames in range"),
        (["--format", "gif"], "--format 'gif'"),
    ],
)
def test_usage_errors_exit_2_with_one_line(files, tmp_path, capsys, args, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["compare", *files, "-o", str(out), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_help():
    result = CliRunner().invoke(cli, ["compare", "--help"])
    assert result.exit_code == 0
    for option in ("--methods", "--overlay", "--gif", "--frames", "--size", "--format"):
        assert option in result.output


def test_sample_cylinder_summary(tmp_path):
    root = Path(__file__).resolve().parents[1] / "samples" / "cylinder"
    out = tmp_path / "out"
    result = CliRunner().invoke(
        cli,
        ["compare", str(root / "rig.json"), str(root / "anim.json"), "-o", str(out),
         "--methods", "lbs,psd,ccm", "--format", "csv", "--size", "32", "--frames", "30:40"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    table = {line.split()[0]: line.split() for line in result.stdout.splitlines()[1:]}
    # The paper's input-data comparison: 12 positions for PSD, 2 for CCM.
    assert (table["lbs"][-1], table["psd"][-1], table["ccm"][-1]) == ("0", "12", "2")
    assert math.isclose(float(table["psd"][4]), 0.0, abs_tol=1e-9)


def test_chunking_changes_outputs_by_rounding_only(files, tmp_path, monkeypatch):
    # The chunk size is fixed by the rig (so shards and full runs agree bit for
    # bit); another chunk size may change a BLAS product's last bits, no more.
    whole, chunked = tmp_path / "whole", tmp_path / "chunked"
    args = ("--methods", "lbs,ccm,dqs", "--format", "csv")
    assert _compare(files, whole, *args).exit_code == 0
    monkeypatch.setattr(pipeline, "MAX_CHUNK_FRAMES", 2)  # 7 frames in 4 chunks
    assert _compare(files, chunked, *args).exit_code == 0
    for rel in ("metrics.csv", "dqs/frame_00005.csv", "ccm/frame_00003.csv"):
        a, b = ((root / rel).read_text().splitlines() for root in (whole, chunked))
        assert len(a) == len(b), rel
        for row_a, row_b in zip(a[1:], b[1:], strict=True):
            for x, y in zip(row_a.split(","), row_b.split(","), strict=True):
                try:
                    assert math.isclose(float(x), float(y), rel_tol=1e-12, abs_tol=1e-12), rel
                except ValueError:
                    assert x == y, rel


def test_a_one_method_compare_frame_is_the_deform_frame(files, tmp_path):
    # Every panel is the method's own frame drawn into the union of the views:
    # with one method that union is the method's view, so the pictures agree.
    out = tmp_path / "out"
    # The panel's title is in the method's colour, and a grey box marks where
    # each inset under it looks; every other pixel is the deform frame's.
    assert _compare(files, out, "--methods", "ccm", "--format", "png").exit_code == 0
    for frame in range(FRAMES):
        name = f"frame_{frame:05d}.png"
        own = np.asarray(Image.open(out / "ccm" / name).convert("RGB"))
        both = np.asarray(Image.open(out / "compare" / name).convert("RGB"))[: own.shape[0]]
        assert both.shape == own.shape
        differ = np.any(both != own, axis=2)
        title = 20  # rows of the title at --size 64
        assert (both[title:][differ[title:]] == 0x99).all()


def test_panels_share_one_scale_with_a_rule_between(files, tmp_path):
    out = tmp_path / "out"
    assert _compare(files, out, "--methods", "lbs,dqs,ccm", "--format", "csv").exit_code == 0
    rgb = np.asarray(Image.open(out / "compare" / "frame_00004.png").convert("RGB"))
    width = rgb.shape[1] // 3
    assert rgb.shape[1] == 3 * width
    rgb = rgb[:-14]  # the legend along the bottom (14 px at --size 64)
    for i in (1, 2):
        assert (rgb[:, i * width] == 0xBB).all()  # the rule
    panels = [rgb[:, i * width + 1 : (i + 1) * width] for i in range(3)]
    assert not np.array_equal(panels[0], panels[1])  # the elbows differ
    # At rest every method gives the bind outline: the panels differ in their
    # titles alone (the top rows), so they map the rig with one scale and place.
    rest = np.asarray(Image.open(out / "compare" / "frame_00000.png").convert("RGB"))[:-14]
    rest = [rest[:, i * width + 1 : (i + 1) * width] for i in range(3)]
    rows = np.flatnonzero(np.any(rest[0] != rest[1], axis=(1, 2)))
    assert len(rows) and rows.max() < rgb.shape[0] // 3
    below = rows.max() + 1
    assert np.array_equal(rest[0][below:], rest[1][below:])
    assert np.array_equal(rest[0][below:], rest[2][below:])
    assert (rest[0][below:] != 255).any()  # the rig is drawn there


@pytest.mark.parametrize("overlay", [False, True])
def test_compare_frames_drawn_by_workers_are_the_in_process_ones(
    files, tmp_path, monkeypatch, overlay
):
    from ccm_cli import parallel

    monkeypatch.setattr(parallel, "MIN_POOL_FRAMES", 0)
    monkeypatch.setattr(parallel, "MIN_POOL_SECONDS", 0.0)
    monkeypatch.setattr(parallel, "MIN_FORK_POOL_SECONDS", 0.0)
    args = ["--methods", "lbs,ccm", "--format", "png", *(["--overlay"] if overlay else [])]
    one, two = tmp_path / "one", tmp_path / "two"
    assert _compare(files, one, *args, "--jobs", "1").exit_code == 0
    assert _compare(files, two, *args, "--jobs", "2").exit_code == 0
    names = sorted(p.relative_to(one).as_posix() for p in one.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(two).as_posix() for p in two.rglob("*") if p.is_file())
    assert sum(n.startswith("compare/") for n in names) == FRAMES
    for name in names:
        assert (one / name).read_bytes() == (two / name).read_bytes(), name


def test_resume_draws_the_missing_compare_frames_only(files, tmp_path):
    out = tmp_path / "out"
    args = ("--methods", "lbs,ccm", "--format", "csv")
    assert _compare(files, out, *args).exit_code == 0
    full = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    (out / "compare" / "frame_00003.png").unlink()
    (out / "lbs" / "frame_00005.csv").unlink()
    manifest = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**manifest, "complete": False, "files": {}}))
    kept = out / "compare" / "frame_00001.png"
    stamp = kept.stat().st_mtime_ns - 10**9
    os.utime(kept, ns=(stamp, stamp))
    assert _compare(files, out, *args, "--resume").exit_code == 0
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == full
    assert kept.stat().st_mtime_ns == stamp  # not drawn again


@pytest.mark.parametrize("overlay", [False, True])
def test_compare_renderers_pickle_for_spawned_workers(overlay):
    import pickle

    from ccm_cli import formats, panels
    from ccm_cli.model import RigData

    rig = RigData.from_rig(formats.parse_rig(RIG))
    labels = ["lbs", "ccm"]
    view = (-10.0, -40.0, 240.0, 60.0)
    made = panels.compare_renderer(rig.parts, rig.kinds, labels, view, size=64, overlay=overlay)
    positions = [rig.rest + 1.0, rig.rest - 2.0]
    bones = np.array([[[0.0, 0.0], [100.0, 0.0]], [[100.0, 0.0], [200.0, 0.0]]])
    first = made.png(positions, bones, 3)
    copy = pickle.loads(pickle.dumps(made))
    assert copy.png(positions, bones, 3) == first
    assert Image.open(io.BytesIO(first)).size == (made.width, made.height)


def test_a_resumed_gif_is_the_full_runs_gif(files, tmp_path):
    # The GIF is made from the compare frames on disk, kept ones included.
    full, resumed = tmp_path / "full", tmp_path / "resumed"
    args = ("--methods", "lbs,ccm", "--format", "csv", "--gif")
    assert _compare(files, full, *args).exit_code == 0
    assert _compare(files, resumed, *args).exit_code == 0
    (resumed / "compare.gif").unlink()
    (resumed / "compare" / "frame_00002.png").unlink()
    manifest = json.loads((resumed / "manifest.json").read_text())
    (resumed / "manifest.json").write_text(json.dumps({**manifest, "complete": False}))
    assert _compare(files, resumed, *args, "--resume").exit_code == 0
    assert (resumed / "compare.gif").read_bytes() == (full / "compare.gif").read_bytes()
    assert Image.open(resumed / "compare.gif").n_frames == FRAMES
