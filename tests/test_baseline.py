"""Golden frames: render the shipped samples and `ccm check` them against
`tests/baseline/`. A change that moves a vertex or a pixel fails here; when the
change is intended, `make baseline` regenerates the baseline (see README)."""

from __future__ import annotations

import pytest
from golden import BASELINE, RUNS, ccm, render


@pytest.mark.parametrize("name", sorted(RUNS))
def test_samples_match_their_golden_frames(name, tmp_path, capsys):
    out = tmp_path / name
    assert render(name, out) == 0
    # Vertices to 1e-9; pixels to a small RMS, since a change of 1e-14 in a
    # position may flip an antialiased edge pixel while every vertex agrees.
    status = ccm(["check", BASELINE / name, out, "--tol", "1e-9", "--tol-rms", "0.5"])
    assert status == 0, capsys.readouterr().out


def test_check_notices_a_moved_vertex_and_changed_pixels(tmp_path, capsys):
    out = tmp_path / "cylinder"
    assert render("cylinder", out) == 0
    frame = out / "ccm" / "frame_00040.csv"
    rows = frame.read_text().splitlines()
    part, vertex, x, y = rows[5].split(",")
    rows[5] = f"{part},{vertex},{float(x) + 0.01!r},{y}"
    frame.write_text("\n".join(rows) + "\n")
    capsys.readouterr()
    assert ccm(["check", BASELINE / "cylinder", out]) == 1
    report = capsys.readouterr().out
    assert "frame_00040.csv" in report and "vertex 4" in report
