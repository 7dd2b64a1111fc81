"""`ccm check`: comparing output trees with baselines (SPEC §5), on small
synthetic trees written here (no dependence on `ccm deform`)."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from ccm_cli.check import compare, tree
from ccm_cli.cli import main

SVG = """<?xml version="1.0" encoding="utf-8"?>
<svg xmlns="http://www.w3.org/2000/svg" viewBox="{vb}" width="200" height="100">
  <rect x="0" y="0" width="200" height="100" fill="#ffffff"/>
  <path id="arm" d="M {x0} 10 L 75 10 L 100 12.5 Z" fill="#88aadd" stroke="#223344"
   stroke-width="1.5"/>
  <line x1="0" y1="0" x2="100" y2="0" stroke="#000000"/>
  <circle cx="100" cy="0" r="2"/>
  <text x="4" y="96">frame {n}</text>
</svg>
"""


def vertex_csv(xy, parts=(("arm", 3), ("leg", 2))) -> str:
    rows = ["part,vertex,x,y"]
    i = 0
    for name, count in parts:
        for v in range(count):
            rows.append(f"{name},{v},{float(xy[i, 0])!r},{float(xy[i, 1])!r}")
            i += 1
    return "\n".join(rows) + "\n"


def image(n: int) -> np.ndarray:
    img = np.full((40, 60, 3), 255, dtype=np.uint8)
    img[10:20, 5 + n : 25 + n] = (200, 40, 40)
    return img


def save_png(path, array) -> None:
    Image.fromarray(array).save(path)


def positions(n: int) -> np.ndarray:
    """(5, 2) vertex positions of frame n."""
    base = np.array([[0.0, 10.0], [75.0, 10.0], [100.0, 12.5], [0.0, -10.0], [50.0, -10.0]])
    return base + 0.125 * n


def make_tree(root, frames=4, methods=("lbs", "ccm_tension-0.5")):
    """An output tree as `ccm compare` writes it."""
    root.mkdir(parents=True)
    for method in methods:
        folder = root / method
        folder.mkdir()
        for n in range(frames):
            (folder / f"frame_{n:05d}.csv").write_text(vertex_csv(positions(n)))
            (folder / f"frame_{n:05d}.svg").write_text(SVG.format(vb="-5 -5 210 110", x0=0, n=n))
            save_png(folder / f"frame_{n:05d}.png", image(n))
        np.save(folder / "vertices.npy", np.stack([positions(n) for n in range(frames)]))
    (root / "compare").mkdir()
    for n in range(frames):
        save_png(root / "compare" / f"frame_{n:05d}.png", image(n))
    metrics = ["frame,method,area_ratio,simple,sample_error"]
    for n in range(frames):
        for method in methods:
            error = "0.25" if n == 2 else ""
            metrics.append(f"{n},{method},{1 - 0.01 * n!r},True,{error}")
    (root / "metrics.csv").write_text("\n".join(metrics) + "\n")
    (root / "compare.gif").write_bytes(b"GIF89a fake")
    manifest = {"format": "ccm-manifest", "files": {"metrics.csv": "sha256:00"}}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


@pytest.fixture
def trees(tmp_path):
    base = make_tree(tmp_path / "golden")
    out = tmp_path / "out"
    shutil.copytree(base, out)
    return base, out


@pytest.fixture
def run(capsys):
    """Run `ccm ...` through `main`, as the installed script does: (status, stdout, stderr)."""

    def run(*args):
        with pytest.raises(SystemExit) as info:
            main([str(a) for a in args])
        captured = capsys.readouterr()
        return info.value.code, captured.out, captured.err

    return run


def n_files(root) -> int:
    return sum(1 for p in root.rglob("*") if p.is_file())


# ---------------------------------------------------------------- whole trees


def test_identical_trees_match(trees, run):
    base, out = trees
    code, stdout, stderr = run("check", base, out)
    assert code == 0, stdout
    assert f"ccm check: {n_files(base)} files match" in stdout
    assert "lbs" in stdout and "ccm_tension-0.5" in stdout and "compare" in stdout
    assert stderr == ""


def test_moved_vertex_fails_naming_frame_part_vertex(trees, run):
    base, out = trees
    xy = positions(3)
    xy[4, 1] += 0.01  # leg vertex 1
    (out / "lbs" / "frame_00003.csv").write_text(vertex_csv(xy))
    code, stdout, _ = run("check", base, out)
    assert code == 1
    line = next(line for line in stdout.splitlines() if "frame_00003.csv" in line)
    assert "lbs/frame_00003.csv" in line and "part leg vertex 1" in line and "0.01" in line
    assert f"ccm check: 1 of {n_files(base)} files differ" in stdout
    table_row = next(line for line in stdout.splitlines() if line.startswith("lbs "))
    assert table_row.split()[1:4] == ["13", "1", "0.01"] and "distance" in table_row


def test_tolerance_lets_tiny_moves_pass_and_tol_0_catches_them(trees, run):
    base, out = trees
    xy = positions(1)
    xy[0, 0] += 1e-9
    (out / "lbs" / "frame_00001.csv").write_text(vertex_csv(xy))
    assert run("check", base, out)[0] == 0
    assert run("check", base, out, "--tol", "0")[0] == 1
    xy[0, 0] += 1e-3  # at x = 0.125: within --tol 2e-3
    xy[1, 0] += 5e-3  # at x = 75.125: needs --rtol 1e-4 (7.5e-3 of slack)
    (out / "lbs" / "frame_00001.csv").write_text(vertex_csv(xy))
    assert run("check", base, out)[0] == 1
    assert run("check", base, out, "--tol", "2e-3")[0] == 1
    assert run("check", base, out, "--tol", "2e-3", "--rtol", "1e-4")[0] == 0


def test_changed_vertex_rows_are_a_difference(trees, run):
    base, out = trees
    xy = np.vstack([positions(0), [[1.0, 1.0]]])
    (out / "lbs" / "frame_00000.csv").write_text(vertex_csv(xy, parts=(("arm", 4), ("leg", 2))))
    code, stdout, _ = run("check", base, out)
    assert code == 1
    assert "arm 4 vertices, baseline 3" in stdout
    (out / "lbs" / "frame_00000.csv").write_text(
        vertex_csv(positions(0)).replace("part,vertex,x,y", "part,vertex,x,y,z")
    )
    code, stdout, _ = run("check", base, out)
    assert code == 1 and "header" in stdout


def test_npy_moved_vertex_and_shape(trees, run):
    base, out = trees
    stack = np.stack([positions(n) for n in range(4)])
    stack[2, 3] += [0.0, 0.5]
    np.save(out / "ccm_tension-0.5" / "vertices.npy", stack)
    code, stdout, _ = run("check", base, out)
    assert code == 1 and "frame 2 vertex 3 moved 0.5" in stdout
    np.save(out / "ccm_tension-0.5" / "vertices.npy", stack[:3])
    code, stdout, _ = run("check", base, out)
    assert code == 1 and "shape (3, 5, 2), baseline (4, 5, 2)" in stdout


def test_npy_shard_reports_animation_frame_numbers():
    stack = np.zeros((3, 4, 2))
    moved = stack.copy()
    moved[1, 2] = [3.0, 4.0]
    result = tree.compare_contents(
        "ccm/vertices_00010-00013.npy", _npy_bytes(stack), _npy_bytes(moved), compare.Tolerance()
    )[1]
    assert not result.equal and result.worst == 5.0
    assert result.location == {"frame": 11, "vertex": 2}


def test_changed_png_fails_naming_frame_and_writes_diff(trees, run, tmp_path):
    base, out = trees
    img = image(2)
    img[30:36, 40:50] = (0, 0, 255)
    save_png(out / "compare" / "frame_00002.png", img)
    code, stdout, _ = run("check", base, out)
    assert code == 1
    assert "compare/frame_00002.png: RMS" in stdout and "60 changed pixels" in stdout
    diff = tmp_path / "out-check-diff" / "compare" / "frame_00002-diff.png"
    assert diff.is_file() and f"diff images: {tmp_path / 'out-check-diff'}" in stdout
    # Baseline, output and the amplified difference side by side, 4 px apart:
    # the changed pixels in magenta on the faded baseline.
    diff_pixels = np.asarray(Image.open(diff))
    assert diff_pixels.shape == (40, 3 * 60 + 8, 3)
    third = diff_pixels[:, 2 * 64 :]
    assert (third[30:36, 40:50] == (230, 0, 160)).all()
    assert (third[:30] != (230, 0, 160)).any(axis=-1).all()
    assert np.array_equal(diff_pixels[:, 64:124], img)
    # Fixed: the stale diff image goes, and no diff folder content is left.
    save_png(out / "compare" / "frame_00002.png", image(2))
    assert run("check", base, out)[0] == 0
    assert not diff.exists()


def test_diff_dir_option_and_rms_tolerance(trees, run, tmp_path):
    base, out = trees
    img = image(1)
    img[0, 0] = (254, 255, 255)  # RMS sqrt(1 / (40*60*3)) ~ 0.012
    save_png(out / "lbs" / "frame_00001.png", img)
    code, stdout, _ = run("check", base, out, "--diff-dir", tmp_path / "diffs")
    assert code == 1 and (tmp_path / "diffs" / "lbs" / "frame_00001-diff.png").is_file()
    assert run("check", base, out, "--tol-rms", "0.05")[0] == 0


def test_png_size_change_is_a_difference(trees, run):
    base, out = trees
    save_png(out / "lbs" / "frame_00000.png", np.full((41, 60, 3), 255, dtype=np.uint8))
    code, stdout, _ = run("check", base, out, "--tol-rms", "100")
    assert code == 1 and "image size 60x41, baseline 60x40" in stdout


def test_rms_is_matplotlibs(tmp_path):
    from matplotlib.testing.compare import calculate_rms

    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (20, 30, 4), dtype=np.uint8)
    b = a.copy()
    b[5:9, 3:20] = rng.integers(0, 256, (4, 17, 4), dtype=np.uint8)
    for arrays in ((a, b), (a[..., :3], b[..., :3])):
        blobs = []
        for k, arr in enumerate(arrays):
            save_png(tmp_path / f"{k}.png", arr)
            blobs.append((tmp_path / f"{k}.png").read_bytes())
        result = compare.compare_png(*blobs, compare.Tolerance())
        expected = calculate_rms(arrays[0].astype(np.int16), arrays[1].astype(np.int16))
        assert result.worst == pytest.approx(expected, rel=1e-12)


def test_svg_moved_coordinate_fails(trees, run):
    base, out = trees
    (out / "lbs" / "frame_00001.svg").write_text(SVG.format(vb="-5 -5 210 110", x0=0.01, n=1))
    code, stdout, _ = run("check", base, out)
    assert code == 1
    line = next(line for line in stdout.splitlines() if "frame_00001.svg" in line)
    assert "<path id='arm'>" in line and " d: 0.01, baseline 0" in line


def test_svg_formatting_only_passes(trees, run):
    base, out = trees
    reformatted = (
        SVG.format(vb="-5.0,-5.0,210.0,110.0", x0="0.000", n=1)
        .replace("M 0.000 10 L 75 10 L 100 12.5 Z", "M0.000,10.0L75.00,1e1 L100,12.50Z")
        .replace("\n  ", "\n\t\t")
        .replace('stroke-width="1.5"', 'stroke-width="1.50"')
        .replace(">frame 1<", ">  frame   1 <")
    )
    assert reformatted != (base / "lbs" / "frame_00001.svg").read_text()
    (out / "lbs" / "frame_00001.svg").write_text(reformatted)
    assert run("check", base, out)[0] == 0


@pytest.mark.parametrize(
    "change, message",
    [
        (('fill="#88aadd"', 'fill="#88aade"'), "fill='#88aade'"),
        (('<circle cx="100" cy="0" r="2"/>', '<ellipse cx="100" cy="0" r="2"/>'), "<ellipse>"),
        (("</svg>", '<circle cx="1" cy="1" r="1"/></svg>'), "7 elements, baseline 6"),
        ((">frame 1<", ">frame 2<"), "text"),
        (("L 100 12.5 Z", "L 100 12.5 L 3 4 Z"), "another form"),
    ],
)
def test_svg_structure_changes_fail(trees, run, change, message):
    base, out = trees
    text = SVG.format(vb="-5 -5 210 110", x0=0, n=1).replace(*change)
    (out / "lbs" / "frame_00001.svg").write_text(text)
    code, stdout, _ = run("check", base, out)
    assert code == 1 and message in stdout


def test_missing_and_extra_frames_and_one_sided_folders(trees, run):
    base, out = trees
    (out / "lbs" / "frame_00003.png").unlink()
    shutil.copy(out / "lbs" / "frame_00000.csv", out / "lbs" / "frame_00004.csv")
    code, stdout, _ = run("check", base, out)
    assert code == 1
    assert "lbs/frame_00003.png: missing from the output" in stdout
    assert "lbs/frame_00004.csv: not in the baseline" in stdout

    shutil.copytree(out / "lbs", out / "dqs")
    shutil.rmtree(out / "ccm_tension-0.5")
    code, stdout, _ = run("check", base, out)
    assert code == 1
    assert "dqs/: method folder only in the output (13 files)" in stdout
    assert "ccm_tension-0.5/: method folder only in the baseline (13 files)" in stdout
    assert "dqs/frame_00000.csv" not in stdout  # one line per one-sided folder


def test_listing_is_capped(tmp_path, run):
    base = tmp_path / "golden" / "lbs"
    base.mkdir(parents=True)
    for n in range(30):
        (base / f"frame_{n:05d}.csv").write_text(vertex_csv(positions(n)))
    out = tmp_path / "out" / "lbs"
    out.mkdir(parents=True)
    for n in range(30):
        (out / f"frame_{n:05d}.csv").write_text(vertex_csv(positions(n) + 1))
    code, stdout, _ = run("check", base.parent, out.parent)
    assert code == 1
    assert "  ... and 10 more" in stdout
    assert "ccm check: 30 of 30 files differ" in stdout


def test_metrics_csv_numeric(trees, run):
    base, out = trees
    text = (base / "metrics.csv").read_text()
    (out / "metrics.csv").write_text(text.replace("0.99", "0.9900000001"))
    assert run("check", base, out)[0] == 0
    (out / "metrics.csv").write_text(text.replace("0.99", "0.995"))
    code, stdout, _ = run("check", base, out)
    assert code == 1
    assert "metrics.csv: row 3 (frame=1, method=lbs) column area_ratio: 0.995" in stdout
    (out / "metrics.csv").write_text(text.replace("True,\n", "True,0\n", 1))
    code, stdout, _ = run("check", base, out)
    assert code == 1 and "column sample_error: '0', baseline ''" in stdout


def test_other_files_by_bytes_manifest_not_compared(trees, run):
    base, out = trees
    manifest = {"format": "ccm-manifest", "files": {"metrics.csv": "sha256:11"}}
    (out / "manifest.json").write_text(json.dumps(manifest))
    code, stdout, _ = run("check", base, out)
    assert code == 0 and "1 not compared: manifest" in stdout
    (out / "compare.gif").write_bytes(b"GIF89a fakf")
    code, stdout, _ = run("check", base, out)
    assert code == 1 and "compare.gif: contents differ" in stdout
    (out / "manifest.json").unlink()
    code, stdout, _ = run("check", base, out)
    assert "manifest.json: missing from the output" in stdout


def test_json_and_junit_reports(trees, run, tmp_path):
    base, out = trees
    xy = positions(0)
    xy[1] += [0.3, 0.4]
    (out / "lbs" / "frame_00000.csv").write_text(vertex_csv(xy))
    report, junit = tmp_path / "reports" / "check.json", tmp_path / "junit.xml"
    code, stdout, _ = run("check", base, out, "--report", report, "--junit", junit)
    assert code == 1
    data = json.loads(report.read_text())
    assert data["format"] == "ccm-check-report" and data["ok"] is False
    assert data["summary"]["files"] == n_files(base)
    assert data["summary"]["differ"] == 1
    (failure,) = [f for f in data["files"] if f["status"] != "match" and f["kind"] != "manifest"]
    assert failure["path"] == "lbs/frame_00000.csv" and failure["worst"] == pytest.approx(0.5)
    assert failure["location"] == {"frame": 0, "part": "arm", "vertex": 1}
    assert failure["unit"] == "distance"

    root = ET.parse(junit).getroot()
    cases = root.findall("./testsuite/testcase")
    assert len(cases) == n_files(base) and root.get("failures") == "1"
    (failed,) = [c for c in cases if c.find("failure") is not None]
    assert failed.get("classname") == "lbs" and failed.get("name") == "frame_00000.csv"
    assert "part arm vertex 1 moved 0.5" in failed.find("failure").get("message")
    assert {c.get("classname") for c in cases} >= {"lbs", "ccm_tension-0.5", "compare"}
    assert not list(report.parent.glob(".*tmp*"))
    # A second run replaces the reports.
    assert run("check", base, out, "--junit", junit)[0] == 1


def test_reports_and_diff_dir_must_not_go_into_the_baseline(trees, run):
    base, out = trees
    for option, path in (
        ("--report", base / "r.json"),
        ("--junit", base / "lbs" / "j.xml"),
        ("--diff-dir", base / "diffs"),
    ):
        code, _, stderr = run("check", base, out, option, path)
        assert code == 2 and "inside BASELINE_DIR" in stderr
        assert not path.exists()


def test_update_replaces_the_baseline(trees, run):
    base, out = trees
    (out / "lbs" / "frame_00001.csv").write_text(vertex_csv(positions(1) + 1))
    (out / "lbs" / "frame_00003.svg").unlink()
    shutil.rmtree(out / "compare")
    (out / "lbs" / "frame_00004.csv").write_text(vertex_csv(positions(4)))
    assert run("check", base, out)[0] == 1
    code, stdout, _ = run("check", "--update", base, out)
    assert code == 0
    assert "added    lbs/frame_00004.csv" in stdout
    assert "removed  lbs/frame_00003.svg" in stdout
    assert "changed  lbs/frame_00001.csv" in stdout
    assert "1 added, 5 removed, 1 changed" in stdout
    assert not (base / "compare").exists()  # emptied folders go too
    code, stdout, _ = run("check", base, out)
    assert code == 0, stdout
    assert run("check", "--update", base, out)[1].endswith("0 changed, 29 unchanged\n")


def test_update_creates_a_missing_baseline(tmp_path, run):
    out = make_tree(tmp_path / "out", frames=1)
    code, stdout, _ = run("check", "--update", tmp_path / "golden", out)
    assert code == 0 and f"{n_files(out)} added" in stdout
    assert run("check", tmp_path / "golden", out)[0] == 0


def test_update_refuses_comparison_options(trees, run):
    base, out = trees
    code, _, stderr = run("check", "--update", "--tol", "1", base, out)
    assert code == 2 and "--tol" in stderr


@pytest.mark.parametrize("which", ["baseline", "output"])
def test_missing_directory_is_exit_2_with_one_line(trees, run, which):
    base, out = trees
    args = (base.parent / "nope", out) if which == "baseline" else (base, base.parent / "nope")
    code, stdout, stderr = run("check", *args)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and "does not exist" in stderr and "nope" in stderr


def test_nested_trees_are_a_usage_error(trees, run):
    base, _ = trees
    code, _, stderr = run("check", base, base / "lbs")
    assert code == 2 and "inside the other" in stderr
    code, _, stderr = run("check", "--update", base.parent, base)
    assert code == 2 and "inside the other" in stderr


@pytest.mark.parametrize(
    "name, junk",
    [
        ("lbs/frame_00000.png", b"\x89PNG not really"),
        ("lbs/frame_00000.svg", b"<svg><path></svg>"),
        ("lbs/vertices.npy", b"nope"),
        ("lbs/frame_00000.csv", b"part,vertex,x,y\narm,0,one,two\n"),
    ],
)
def test_corrupt_files_are_exit_2(trees, run, name, junk):
    base, out = trees
    (out / name).write_bytes(junk)
    code, stdout, stderr = run("check", base, out)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and name.split("/")[-1] in stderr


def test_bad_tolerance_is_a_usage_error(trees, run):
    base, out = trees
    assert run("check", base, out, "--tol", "-1")[0] == 2
    assert run("check", base, out, "--tol-rms", "nan")[0] == 2


def test_help(run):
    code, stdout, _ = run("check", "--help")
    assert code == 0
    for option in ("--tol", "--rtol", "--tol-rms", "--diff-dir", "--report", "--junit", "--update"):
        assert option in stdout


# ---------------------------------------------------------------- the library


def test_vertex_csv_distance_and_nan():
    tol = compare.Tolerance()
    a = vertex_csv(positions(0)).encode()
    xy = positions(0)
    xy[2] += [3.0, 4.0]
    result = compare.compare_vertex_csv(a, vertex_csv(xy).encode(), tol)
    assert result.worst == pytest.approx(5.0) and result.location == {"part": "arm", "vertex": 2}
    xy = positions(0)
    xy[0, 0] = np.nan
    nan = vertex_csv(xy).encode()
    assert compare.compare_vertex_csv(nan, nan.replace(b"nan", b"NaN"), tol).equal
    assert not compare.compare_vertex_csv(a, nan, tol).equal


def test_hidden_files_are_ignored(trees, run):
    base, out = trees
    (out / ".gitattributes").write_text("*.png binary\n")
    (out / "lbs" / ".frame_00000.csv.abc.tmp").write_text("half written")
    assert run("check", base, out)[0] == 0


def _npy_bytes(array) -> bytes:
    import io

    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def test_every_frame_format_names_its_comparator():
    from ccm_cli import frameformats

    for fmt in frameformats.FORMATS.values():
        assert fmt.comparator().__module__ == "ccm_cli.check.compare", fmt.name
    kinds = {ext: tree.file_kind(f"lbs/frame_00000.{ext}") for ext in ("svg", "png", "npy")}
    assert kinds == {"svg": "svg", "png": "png", "npy": "npy"}
    assert tree.file_kind("lbs/frame_00000.csv", b"part,vertex,x,y\n", None) == "vertices"
    assert tree.file_kind("metrics.csv", b"frame,method\n", b"frame,method\n") == "table"
    assert tree.file_kind("compare.gif") == "bytes"
    assert tree.file_kind("manifest_00024-00036.json") == "manifest"


def test_importing_check_loads_neither_matplotlib_nor_pillow():
    import subprocess
    import sys

    code = (
        "import sys, ccm_cli.check, ccm_cli.commands.check\n"
        "print(sorted(m for m in ('matplotlib', 'PIL') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


# ---------------------------------------------------------------- refusals
#
# Every refusal is exit 2 with one line on stderr, before anything is written:
# the whole of tmp_path (both trees, the diff folder's place, outside targets)
# is as it was, and no temporary file is left.


def snapshot(root) -> dict:
    """Every entry under `root`, without following symlinks or opening
    anything but regular files: path -> what it is (bytes, link target, kind)."""
    import os
    import stat

    seen = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            mode = os.lstat(path).st_mode
            if stat.S_ISLNK(mode):
                seen[path] = ("link", os.readlink(path))
            elif stat.S_ISREG(mode):
                with open(path, "rb") as fh:
                    seen[path] = ("file", fh.read())
            else:
                seen[path] = ("other", stat.S_IFMT(mode))
    return seen


@pytest.fixture
def refused(run, tmp_path):
    """Run `ccm ...` expecting a refusal whose one stderr line contains each
    of `expected`; check that nothing under tmp_path changed. A run that
    blocks (on a FIFO) fails after 20 s instead of hanging."""
    import signal

    def on_alarm(signum, frame):
        raise TimeoutError("ccm check blocked")

    def refused(*args, expected=()):
        before = snapshot(tmp_path)
        previous = signal.signal(signal.SIGALRM, on_alarm)
        signal.alarm(20)
        try:
            code, stdout, stderr = run(*args)
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
        assert code == 2, (stdout, stderr)
        assert stdout == "" and stderr.count("\n") == 1 and stderr.startswith("ccm: "), stderr
        for text in expected:
            assert str(text) in stderr, stderr
        assert snapshot(tmp_path) == before
        return stderr

    return refused


@pytest.mark.parametrize("side", ["golden", "out"])
@pytest.mark.parametrize("update", [False, True])
def test_a_fifo_in_either_tree_is_refused_without_blocking(trees, refused, tmp_path, side, update):
    import os

    fifo = tmp_path / side / "lbs" / "frame_00000.csv"
    fifo.unlink()
    os.mkfifo(fifo)
    args = ("check", "--update", *trees) if update else ("check", *trees)
    refused(*args, expected=[fifo, "is a FIFO; expected a regular file"])
    # On one side only, it is refused too (not listed as missing or extra).
    (tmp_path / ("out" if side == "golden" else "golden") / "lbs" / "frame_00000.csv").unlink()
    refused(*args, expected=[fifo, "FIFO"])


def test_a_fifo_inside_the_tree_behind_a_symlink_is_refused(trees, refused):
    import os

    base, out = trees
    os.mkfifo(out / "pipe")
    (out / "lbs" / "frame_00000.csv").unlink()
    (out / "lbs" / "frame_00000.csv").symlink_to(out / "pipe")
    refused("check", base, out, expected=["FIFO"])


@pytest.mark.parametrize("update", [False, True])
def test_a_symlink_to_a_device_or_out_of_the_tree_is_refused(trees, refused, tmp_path, update):
    base, out = trees
    args = ("check", "--update", base, out) if update else ("check", base, out)
    link = out / "lbs" / "frame_00000.png"
    link.unlink()
    link.symlink_to("/dev/zero")
    refused(*args, expected=[link, "is a symlink to '/dev/zero', outside its tree"])
    elsewhere = tmp_path / "elsewhere.png"
    shutil.copy(base / "lbs" / "frame_00000.png", elsewhere)
    link.unlink()
    link.symlink_to(elsewhere)
    refused(*args, expected=[link, "outside its tree"])
    link.unlink()
    link.symlink_to(link.name)
    refused(*args, expected=[link, "cannot resolve symlink"])
    # A symlinked folder pointing out of a tree, in either tree.
    link.unlink()
    shutil.copy(elsewhere, link)
    (tmp_path / "outside").mkdir()
    for root in (base, out):
        (root / "extra").symlink_to(tmp_path / "outside")
        refused(*args, expected=[root / "extra", "outside its tree"])
        (root / "extra").unlink()


def test_a_symlink_to_a_file_inside_its_tree_is_followed(trees, run):
    base, out = trees
    # Both methods draw the same frames here: one file may stand for the other.
    link = out / "lbs" / "frame_00002.csv"
    link.unlink()
    link.symlink_to("../ccm_tension-0.5/frame_00002.csv")
    code, stdout, _ = run("check", base, out)
    assert code == 0, stdout


def _png_header(width: int, height: int, *, idat: bytes = b"") -> bytes:
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.mark.parametrize("side", ["golden", "out"])
def test_a_png_declaring_too_many_pixels_is_refused_before_decoding(trees, refused, side, tmp_path):
    import zlib

    bomb = tmp_path / side / "lbs" / "frame_00001.png"
    # 10 Gpx declared; the data would inflate to 30 GB.
    bomb.write_bytes(_png_header(100_000, 100_000, idat=zlib.compress(bytes(1 << 20), 9)))
    refused(
        "check",
        *trees,
        expected=[
            bomb,
            "image of 100000x100000 = 10000000000 pixels, over the limit of 100000000;"
            " set CCM_MAX_PIXELS to raise it",
        ],
    )


def test_the_pixel_limit_is_read_from_the_environment(trees, refused, run, monkeypatch):
    base, out = trees
    img = image(1)
    img[0, 0] = 0
    save_png(out / "lbs" / "frame_00001.png", img)
    monkeypatch.setenv("CCM_MAX_PIXELS", "2399")  # the frames are 60x40
    refused("check", base, out, expected=["60x40 = 2400 pixels", "CCM_MAX_PIXELS"])
    monkeypatch.setenv("CCM_MAX_PIXELS", "2400")
    assert run("check", base, out)[0] == 1


def test_a_png_that_is_not_one_is_refused_naming_its_side(trees, refused):
    base, out = trees
    # A GIF under a PNG's name: ccm writes only PNGs, and decodes only PNGs.
    gif = base / "lbs" / "frame_00000.png"
    Image.fromarray(image(0)).save(gif, format="GIF")
    refused("check", base, out, expected=[gif, "not a PNG file"])


@pytest.mark.parametrize(
    "shape, expected",
    [
        ((10**9, 10**9, 2), "shape (1000000000, 1000000000, 2) float64 (16000000000000000000 by"),
        ((5, 5, 2), "header declares shape (5, 5, 2) float64 (400 bytes), the file holds 80"),
    ],
)
def test_an_npy_header_declaring_more_than_the_file_holds_is_refused(
    trees, refused, shape, expected
):
    import io

    base, out = trees
    buffer = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    target = out / "lbs" / "vertices.npy"
    target.write_bytes(buffer.getvalue() + bytes(80))
    refused("check", base, out, expected=[target, expected])


def test_the_file_size_limit_applies_to_every_file_read(trees, refused, monkeypatch):
    base, out = trees
    (out / "compare.gif").write_bytes(b"GIF89a" + bytes(2000))
    monkeypatch.setenv("CCM_MAX_FILE_MB", "0.001")
    refused(
        "check",
        base,
        out,
        expected=[out / "compare.gif", "over the limit of 0.001 MB; set CCM_MAX_FILE_MB"],
    )
    refused("check", "--update", base, out, expected=[out / "compare.gif", "CCM_MAX_FILE_MB"])


@pytest.mark.parametrize("inside", [False, True])
def test_update_refuses_a_symlinked_folder_in_the_baseline(trees, refused, tmp_path, inside):
    base, out = trees
    (out / "lbs" / "frame_00001.csv").write_text(vertex_csv(positions(1) + 1))
    if inside:  # a folder standing for another of the same tree
        shutil.rmtree(base / "lbs")
        (base / "lbs").symlink_to("ccm_tension-0.5")
        expected = [base / "lbs", "is a symlink to a folder; ccm check --update writes only"]
    else:
        target = tmp_path / "target"
        shutil.move(base / "lbs", target)
        (base / "lbs").symlink_to(target)
        expected = [base / "lbs", "outside its tree"]
    refused("check", "--update", base, out, expected=expected)


@pytest.mark.parametrize(
    "manifest",
    [None, {"files": {}}, {"format": "something-else"}, "not json"],
    ids=["none", "no-format", "other-format", "not-json"],
)
def test_update_refuses_a_folder_that_is_not_a_baseline(tmp_path, refused, manifest):
    folder = tmp_path / "docs"
    (folder / "notes").mkdir(parents=True)
    (folder / "notes" / "todo.txt").write_text("keep me\n")
    (folder / "frame_00000.csv").write_text("mine\n")
    if manifest is not None:
        text = manifest if isinstance(manifest, str) else json.dumps(manifest)
        (folder / "manifest.json").write_text(text)
    out = make_tree(tmp_path / "out", frames=1)
    refused(
        "check",
        "--update",
        folder,
        out,
        expected=[f"BASELINE_DIR '{folder}' is not empty and holds no ccm manifest"],
    )


def test_update_takes_an_empty_folder_and_a_shards_manifest(tmp_path, run):
    out = make_tree(tmp_path / "out", frames=1)
    empty = tmp_path / "empty"
    (empty / ".git").mkdir(parents=True)  # hidden files are not the baseline's
    (empty / ".git" / "HEAD").write_text("ref\n")
    assert run("check", "--update", empty, out)[0] == 0
    assert (empty / ".git" / "HEAD").read_text() == "ref\n"
    (empty / "manifest.json").rename(empty / "manifest_00000-00001.json")
    (empty / "lbs" / "stale.csv").write_text("old\n")
    code, stdout, _ = run("check", "--update", empty, out)
    assert code == 0 and "removed  lbs/stale.csv" in stdout


def test_apply_update_deletes_only_what_its_listing_names(tmp_path):
    base = make_tree(tmp_path / "golden", frames=1)
    out = make_tree(tmp_path / "out", frames=1)
    (base / ".keep").write_text("hidden\n")
    outside = tmp_path / "outside.txt"
    outside.write_text("not the baseline's\n")
    plan = tree.UpdatePlan(
        added=[], removed=[".keep", "../outside.txt", "nope"], changed=[], unchanged=0
    )
    tree.apply_update(base, out, plan)
    assert (base / ".keep").exists() and outside.exists()


@pytest.mark.parametrize("option", ["--report", "--junit"])
def test_a_report_inside_either_tree_is_refused(trees, refused, option):
    base, out = trees
    for label, path in (("OUTPUT_DIR", out / "r.xml"), ("BASELINE_DIR", base / "lbs" / "r.xml")):
        refused(
            "check", base, out, option, path, expected=[f"{option} '{path}' lies inside {label}"]
        )
    # Also through a symlink placed outside both trees.
    link = base.parent / "link.xml"
    link.symlink_to(out / "r.xml")
    refused("check", base, out, option, link, expected=["lies inside OUTPUT_DIR"])


@pytest.mark.parametrize("kind", ["fifo", "folder", "device"])
def test_a_report_path_that_is_not_a_regular_file_is_refused(trees, refused, tmp_path, kind):
    import os

    base, out = trees
    if kind == "fifo":
        path = tmp_path / "report.json"
        os.mkfifo(path)
        expected = "is a FIFO; expected a regular file or a path that does not exist"
    elif kind == "folder":
        path = tmp_path / "reports"
        path.mkdir()
        expected = "is a folder"
    else:
        path = "/dev/null"
        expected = "is a character device"
    for option in ("--report", "--junit"):
        refused("check", base, out, option, path, expected=[f"{option} '{path}' {expected}"])
