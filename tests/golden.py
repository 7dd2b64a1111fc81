"""The golden runs of the shipped samples, shared by `tests/test_baseline.py`
and `make baseline` (``python tests/golden.py``), which regenerates them."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
BASELINE = ROOT / "tests" / "baseline"

#: baseline folder -> (sample, command, options after RIG ANIM)
RUNS = {
    "cylinder": (
        "cylinder",
        "deform",
        ["--method", "ccm", "--format", "svg,png,csv", "--size", "128"],
    ),
    "cylinder-compare": (
        "cylinder",
        "compare",
        ["--methods", "lbs,psd,ccm,dqs", "--format", "csv", "--size", "96"],
    ),
    "figure": (
        "figure",
        "deform",
        ["--method", "ccm", "--format", "png,csv", "--frames", "24:36", "--size", "128"],
    ),
}


def ccm(args) -> int:
    """Run the ccm command line in this process; its exit status."""
    from ccm_cli.cli import main

    try:
        main([str(a) for a in args])
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def render(name: str, out: Path) -> int:
    sample, command, options = RUNS[name]
    rig, anim = SAMPLES / sample / "rig.json", SAMPLES / sample / "anim.json"
    return ccm([command, rig, anim, "-o", out, *options])


def update() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for name in sorted(RUNS):
            out = Path(tmp) / name
            status = render(name, out) or ccm(["check", "--update", BASELINE / name, out])
            if status:
                return status
    return 0


if __name__ == "__main__":
    sys.exit(update())
