"""Shared fixtures: small rigs built in code, written to files when a test
drives the command line."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
#: Real files from engines, beside the project (``../shared/realdata``).
REALDATA = ROOT.parent / "shared" / "realdata"

#: Test modules that start processes or fuzz for long: left out by
#: ``make test-fast`` (``-m "not slow"``), run by ``make test`` and CI.
SLOW_MODULES = {
    "test_fuzz",
    "test_signals",
    "test_load_speed_equivalence",
    "test_import_hardening",
    "test_hardening",
    "test_startup",
    "test_batch",
    "test_pages",
    "test_export",
    "test_dragonbones",
}


#: Single tests of other modules that start processes or run long.
SLOW_TESTS = {
    "test_killed_run_resumes_to_the_full_result",
    "test_a_resumed_gif_is_the_full_runs_gif",
    "test_png_ignores_the_users_matplotlibrc_in_another_process",
    "test_only_png_frames_load_matplotlib",
    "test_checking_commands_do_not_load_the_renderer",
    "test_blas_runs_one_thread_whatever_the_environment_says",
    "test_importing_formats_loads_neither_the_engine_nor_matplotlib",
    "test_importing_check_loads_neither_matplotlib_nor_pillow",
    "test_compare_frames_drawn_by_workers_are_the_in_process_ones",
    "test_jobs_1_and_2_write_identical_files",
    "test_gbot_every_animation_is_valid",
    "test_resume_draws_the_missing_compare_frames_only",
    "test_deform_and_compare_warn_once_per_part_without_clusters",
    "test_quiet_prints_nothing_on_stderr",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        if module in SLOW_MODULES or item.originalname in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)


def realdata(relative: str) -> Path:
    """A real engine file under ``../shared/realdata``. Missing, it skips the
    test on a developer's machine, and fails it in CI (``CI`` set), where the
    files are always there."""
    path = REALDATA / relative
    if not path.exists():
        message = f"real file not present: {path}"
        if os.environ.get("CI"):
            pytest.fail(message + " (CI must have ../shared/realdata)")
        pytest.skip(message)
    return path


def strip_rig(n_side: int = 9, *, seed: int = 0, interior: bool = False) -> dict:
    """A three-bone strip (upper -> lower -> hand) with rigid ends, mixed weights
    around both joints, a cluster at each joint, cluster samples and PSD shapes
    at two poses. Weights and sample offsets are random but reproducible."""
    rng = np.random.default_rng(seed)
    xs = np.linspace(0, 300, n_side)
    top = [[float(x), 10.0] for x in xs]
    bottom = [[float(x), -10.0] for x in xs[::-1]]
    outline = top + bottom
    bones = [
        {"name": "upper", "parent": None, "x": 0, "y": 0, "rotation": 5, "length": 100},
        {"name": "lower", "parent": "upper", "x": 100, "y": 0, "rotation": -5, "length": 100},
        {"name": "hand", "parent": "lower", "x": 100, "y": 0, "scale": [1.1, 0.9], "length": 100},
    ]

    def weights(x):
        if x <= 60:
            return {"upper": 1}
        if x >= 250:
            return {"hand": 1}
        if x < 150:
            a = float(np.clip((x - 60) / 80 + rng.uniform(-0.05, 0.05), 0.05, 0.95))
            return {"upper": 1 - a, "lower": a}
        a = float(np.clip((x - 150) / 90 + rng.uniform(-0.05, 0.05), 0.05, 0.95))
        return {"lower": 1 - a, "hand": a}

    w = [weights(x) for x, _ in outline]
    n = len(outline)

    def nearest(x0):
        """The top and the bottom vertex nearest to x0."""
        xs_all = np.array([x for x, _ in outline])
        top_i = int(np.argmin(np.abs(xs_all[:n_side] - x0)))
        bottom_i = n_side + int(np.argmin(np.abs(xs_all[n_side:] - x0)))
        return [top_i, bottom_i]

    mid, mid2 = nearest(100), nearest(200)
    for i in mid:
        w[i] = {"upper": 0.5, "lower": 0.5}
    part = {
        "name": "arm",
        "outline": outline,
        "weights": w,
        "clusters": [{"name": "elbow", "vertices": mid}, {"name": "wrist", "vertices": mid2}],
    }
    if interior:
        part["interior"] = [[50.0, 0.0], [100.0, 2.0], [180.0, -3.0], [260.0, 1.0]]
        part["interior_weights"] = [
            {"upper": 1},
            {"upper": 0.5, "lower": 0.5},
            {"lower": 0.6, "hand": 0.4},
            {"hand": 1},
        ]
    poses = {
        "bend": {"lower": {"rotation": 80}},
        "twist": {"lower": {"rotation": 30}, "hand": {"rotation": -60, "translation": [5, 3]}},
    }
    rest = np.array(outline)

    def jitter(idx):
        return {str(i): [float(v) for v in rest[i] + rng.normal(0, 3, 2)] for i in idx}

    rig = {
        "format": "ccm-rig",
        "version": 1,
        "name": "strip",
        "bones": bones,
        "parts": [part],
        "poses": poses,
        "cluster_samples": [
            {"pose": "bend", "part": "arm", "positions": jitter(mid)},
            {"pose": "twist", "part": "arm", "positions": jitter(mid2)},
        ],
        "psd_shapes": [
            {"pose": "bend", "part": "arm", "positions": jitter(mid + [mid[0] - 1])},
            {"pose": "twist", "part": "arm", "positions": jitter([n // 2 - 2, n // 2 - 3])},
        ],
    }
    return rig


def anim_for(tracks: dict, *, fps: float = 10, duration: float = 1.0) -> dict:
    return {"format": "ccm-anim", "version": 1, "fps": fps, "duration": duration, "tracks": tracks}


BEND_ANIM = {
    "lower": {
        "rotation": [
            {"t": 0, "value": 0},
            {"t": 0.5, "value": 80, "curve": [0.42, 0, 0.58, 1]},
            {"t": 1.0, "value": 120},
        ]
    },
    "hand": {"rotation": [{"t": 0, "value": 0}, {"t": 1.0, "value": -40}]},
}


def write_json(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data, indent=1))
    return path


@pytest.fixture
def strip_files(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    return rig, anim


def rig_data(rig: dict):
    """The `RigData` of a rig dict."""
    from ccm_cli import formats
    from ccm_cli.model import RigData

    return RigData.from_rig(formats.parse_rig(rig))


def at_pose(rig: dict, pose: dict, spec: str) -> np.ndarray:
    """Positions of one method at one named-style pose {bone: channels}."""
    from ccm_cli.methods import Chunk
    from ccm_cli.pipeline import parse_spec
    from ccm_cli.skeleton import Poses

    data = rig_data(rig)
    poses = Poses.rest(1, data.skeleton.n)
    for bone, ch in pose.items():
        b = data.bone_index[bone]
        poses.rotation[0, b] = ch.get("rotation", 0)
        poses.translation[0, b] = ch.get("translation", (0, 0))
        poses.scale[0, b] = ch.get("scale", (1, 1))
    method = parse_spec(spec).build(data)
    return method.evaluate(Chunk(data, poses, np.array([0])))[0]


class CliMain:
    """A click-invokable wrapper around `ccm_cli.cli.main`, so that
    `CliRunner` sees the exit statuses the console script gives."""

    name = "ccm"

    def main(self, args=None, prog_name=None, **extra):
        from ccm_cli.cli import main

        main(list(args))


def run_ccm(*args) -> tuple[int, str]:
    """``ccm args`` in this process, as the console script runs it: (exit status, stderr)."""
    from click.testing import CliRunner

    result = CliRunner().invoke(CliMain(), [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stderr
