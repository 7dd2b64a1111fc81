"""The HTML pages in a real browser (headless Chromium, `browser.py`): opened
from disk, no console errors, the slider draws the right frame's vertices,
the overlay toggles, hover names a vertex; and the page's size stays bounded
on a large rig."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from browser import page
from click.testing import CliRunner
from conftest import BEND_ANIM, anim_for, strip_rig, write_json

from ccm_cli import html
from ccm_cli.cli import cli

SHOTS = "screenshots"


def _run(*args):
    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def _page_data(path) -> dict:
    text = path.read_text()
    match = re.search(r'<script type="application/json" id="ccm-data">(.*?)</script>', text, re.S)
    return json.loads(match.group(1).replace("<\\/", "</"))


def _csv_positions(path) -> np.ndarray:
    rows = path.read_text().splitlines()[1:]
    return np.array([[float(c) for c in row.split(",")[-2:]] for row in rows])


@pytest.fixture
def compared(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    out = tmp_path / "out"
    _run("compare", rig, anim, "-o", out, "--methods", "lbs,ccm,psd", "--format", "csv")
    return out


def test_compare_page_is_self_contained_and_listed(compared):
    text = (compared / "index.html").read_text()
    assert "<script src" not in text and "http://" not in text and "https://" not in text
    manifest = json.loads((compared / "manifest.json").read_text())
    assert "index.html" in manifest["files"]
    data = _page_data(compared / "index.html")
    assert [m["label"] for m in data["methods"]] == ["lbs", "ccm", "psd"]
    assert data["reference"] == 0 and data["stride"] == 1 and data["note"] == ""
    assert [m["colour"] for m in data["methods"]] == ["#1f77b4", "#2ca02c", "#ff7f0e"]
    assert [c["name"] for c in data["clusters"]] == ["elbow", "wrist"]


def test_compare_page_in_a_browser(compared, tmp_path):
    shots = tmp_path / SHOTS
    shots.mkdir()
    with page() as tab:
        tab.goto((compared / "index.html").resolve().as_uri())
        tab.wait_for_function("window.ccmPage && window.ccmPage.ready")
        assert tab.get_attribute("#app", "data-frame") == "0"
        before = tab.locator("#panels").screenshot()
        # Move the slider: the panels draw frame 7, whose vertices are the CSV's.
        tab.eval_on_selector(
            "#frame", "el => { el.value = 7; el.dispatchEvent(new Event('input')); }"
        )
        assert tab.get_attribute("#app", "data-frame") == "7"
        assert tab.evaluate("window.ccmPage.drawnFrames()") == [7, 7, 7]
        assert "frame 7 of 10" in tab.inner_text("#frame-label")
        after = tab.locator("#panels").screenshot()
        assert after != before
        size = _page_data(compared / "index.html")["rig"]["size"]
        for m, label in enumerate(["lbs", "ccm", "psd"]):
            drawn = np.array(tab.evaluate(f"window.ccmPage.positions({m})"))
            expected = _csv_positions(compared / label / "frame_00007.csv")
            assert np.abs(drawn - expected).max() < 1e-4 * size
        tab.screenshot(path=str(shots / "compare.png"), full_page=True)
        # The overlay: one panel with every method.
        tab.click("#overlay")
        assert tab.locator(".panel").count() == 1
        assert tab.get_attribute(".panel", "data-method") == "-1"
        tab.screenshot(path=str(shots / "overlay.png"), full_page=True)
        # Colour by distance from LBS: the legend shows the scale.
        tab.select_option("#colour", "distance")
        assert "distance from lbs" in tab.inner_text("#legend")
        # Hover over a vertex: the tooltip names its part and index.
        tab.click("#overlay")
        box = tab.locator(".panel canvas").first.bounding_box()
        at = tab.evaluate(
            "(() => { const p = window.ccmPage; const v = p.positions(0)[3]; return v; })()"
        )
        data = _page_data(compared / "index.html")
        view = data["view"]
        scale = min(box["width"] / (view[2] - view[0]), box["height"] / (view[3] - view[1]))
        x = box["x"] + box["width"] / 2 + (at[0] - (view[0] + view[2]) / 2) * scale
        y = box["y"] + box["height"] / 2 - (at[1] - (view[1] + view[3]) / 2) * scale
        tab.mouse.move(x, y)
        assert tab.is_visible("#tooltip")
        assert "part arm" in tab.inner_text("#tooltip")
        assert tab.evaluate("window.ccmPage.hovered")["method"] == 0
        # Play advances the frames by itself.
        tab.click("#play")
        tab.wait_for_function("document.querySelector('#app').dataset.frame !== '7'")
        tab.click("#play")
        assert tab.errors == []
    assert (shots / "compare.png").stat().st_size > 10_000


def test_deform_html_page_in_a_browser(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    out = tmp_path / "out"
    _run("deform", rig, anim, "-o", out, "--format", "csv", "--html", "--frames", "2:6")
    path = out / "index_00002-00006.html"
    assert path.exists() and not (out / "index.html").exists()
    with page() as tab:
        tab.goto(path.resolve().as_uri())
        tab.wait_for_function("window.ccmPage && window.ccmPage.ready")
        assert tab.get_attribute("#app", "data-frame") == "2"
        tab.keyboard.press("ArrowRight")
        assert tab.get_attribute("#app", "data-frame") == "3"
        assert tab.errors == []


def test_a_large_rig_keeps_every_kth_frame(tmp_path, monkeypatch):
    # 2,000 vertices x 11 frames x 2 methods over a budget of 10,000
    # vertex-frames: every 5th frame, and the page says so.
    monkeypatch.setattr(html, "PAGE_VERTEX_FRAMES", 10_000)
    rig = write_json(tmp_path / "rig.json", strip_rig(n_side=1000))
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    out = tmp_path / "out"
    _run("compare", rig, anim, "-o", out, "--methods", "lbs,ccm", "--format", "csv", "--size", "64")
    data = _page_data(out / "index.html")
    assert data["frames"] == [0, 5, 10] and data["stride"] == 5
    assert "every 5th frame of 11" in data["note"]
    # 16-bit positions: 4 bytes a vertex and frame, as base64.
    assert len(data["positions"]) == pytest.approx(2 * 3 * 2000 * 4 * 4 / 3, rel=0.01)
    # Every frame's metrics are still there.
    assert data["metrics"]["frames"] == list(range(11))


def test_stride_bounds_the_vertex_frames():
    assert html.stride(1000, 3, 20_000, budget=4_000_000) == 15
    assert html.stride(85, 4, 50) == 1
    assert html.stride(10, 1, 10_000_000) == 25  # one frame: the first
    assert html.ordinal(2) == "2nd" and html.ordinal(13) == "13th" and html.ordinal(23) == "23rd"


def _anim_reaching(angle: float) -> dict:
    return anim_for({"lower": {"rotation": [{"t": 0, "value": 0}, {"t": 1.0, "value": angle}]}})


@pytest.fixture
def checked(tmp_path):
    """A baseline and an output whose animation reaches further at its end:
    the late frames move, and the view box grows with them."""
    rig = write_json(tmp_path / "rig.json", strip_rig())
    base, out = tmp_path / "base", tmp_path / "out"
    for folder, angle in ((base, 80), (out, 84)):
        anim = write_json(tmp_path / f"anim{angle}.json", _anim_reaching(angle))
        _run("deform", rig, anim, "-o", folder, "--size", "96", "--format", "png,csv,svg")
    return base, out


def test_a_moved_view_box_is_one_finding(checked, tmp_path):
    base, out = checked
    result = CliRunner().invoke(cli, ["check", str(base), str(out)])
    assert result.exit_code == 1
    lines = result.output.splitlines()
    notes = [line for line in lines if "the view box changed" in line]
    assert len(notes) == 1 and "--view" in notes[0]
    # Frame 0 is at rest in both runs: its CSV matches, its pictures moved with
    # the box, and they are not listed one by one.
    assert not any("frame_00000.png" in line for line in lines)
    data = json.loads(CliRunner().invoke(cli, ["check", str(base), str(out), "--report",
                                               str(tmp_path / "r.json")]).output and
                      (tmp_path / "r.json").read_text())  # fmt: skip
    causes = {f["path"]: f["cause"] for f in data["files"]}
    assert causes["ccm/frame_00000.png"] == "view" and causes["ccm/frame_00010.png"] is None


def test_a_pinned_view_keeps_the_pictures_of_unmoved_frames(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    base, out = tmp_path / "base", tmp_path / "out"
    for folder, angle in ((base, 80), (out, 84)):
        anim = write_json(tmp_path / f"anim{angle}.json", _anim_reaching(angle))
        _run("deform", rig, anim, "-o", folder, "--size", "96", "--format", "png",
             "--view", "-50,-150,350,150")  # fmt: skip
    assert (base / "ccm" / "frame_00000.png").read_bytes() == (
        out / "ccm" / "frame_00000.png"
    ).read_bytes()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["run"]["view"] == [-50.0, -150.0, 350.0, 150.0]
    assert manifest["views"]["ccm"] == [-50.0, -150.0, 350.0, 150.0]


def test_check_report_in_a_browser(checked, tmp_path):
    base, out = checked
    report = tmp_path / "report.html"
    result = CliRunner().invoke(cli, ["check", str(base), str(out), "--html", str(report)])
    assert result.exit_code == 1 and f"html: {report}" in result.output
    text = report.read_text()
    assert "http://" not in text.replace('xmlns="http://www.w3.org/2000/svg"', "")
    with page() as tab:
        tab.goto(report.resolve().as_uri())
        tab.wait_for_function("window.ccmReport && window.ccmReport.ready")
        assert tab.locator(".view-note").count() == 1
        frames = tab.eval_on_selector_all(".finding", "els => els.map(e => +e.dataset.frame)")
        # Frames that moved, largest difference first: the last frame moved most.
        assert frames[0] == 10 and 0 not in frames
        moved = tab.eval_on_selector_all(
            ".finding table tr:nth-child(2) td:last-child", "els => els.map(e => +e.textContent)"
        )
        assert moved == sorted(moved, reverse=True)
        # Baseline, output and difference, all decoded by the browser.
        sizes = tab.eval_on_selector_all(
            ".finding:first-of-type img", "els => els.map(e => e.naturalWidth)"
        )
        assert len(sizes) == 3 and min(sizes) > 0
        tab.fill("#filter", "frame 10")
        assert tab.evaluate("window.ccmReport.visible") == 1
        tab.fill("#filter", "")
        tab.screenshot(path=str(tmp_path / "check.png"))
        # Identical files are listed, collapsed.
        assert tab.evaluate("document.querySelector('#identical').open") is False
        assert "ccm/frame_00000.csv" in tab.inner_html("#identical")
        assert tab.errors == []


def test_check_page_amplifies_a_one_pixel_change():
    from ccm_cli.check.compare import amplified

    a = np.full((8, 8, 3), 255, dtype=np.uint8)
    b = a.copy()
    b[3, 4] = [250, 255, 255]
    image, gain = amplified(a, b)
    assert gain == pytest.approx(51.0)
    assert tuple(image[3, 4]) == (230, 0, 160)  # full strength: the largest change
    assert (image[0, 0] == image[7, 7]).all() and image[0, 0, 1] > 200  # faded baseline
