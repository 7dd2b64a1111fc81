"""`ccm deform`, `ccm validate` and `ccm schema` through the command line."""

from __future__ import annotations

import copy
import json
import os
import re
import subprocess
import sys

import click
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import BEND_ANIM, SAMPLES, anim_for, strip_rig, write_json

from ccm_cli.cli import cli, main


def run(args) -> tuple[int, str, str]:
    """Run ``ccm`` as the console script does; (exit status, stdout, stderr)."""
    runner = CliRunner()
    result = runner.invoke(_main, args, catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


class _Main:
    """A click-invokable wrapper around `main`, so exit statuses are the real ones."""

    name = "ccm"

    def main(self, args=None, prog_name=None, **extra):
        main(list(args))


_main = _Main()


def read_csv(path):
    rows = path.read_text().splitlines()
    assert rows[0] == "part,vertex,x,y"
    return np.array([[float(v) for v in r.split(",")[2:]] for r in rows[1:]])


def test_every_command_has_help():
    ctx = click.Context(cli)
    assert cli.list_commands(ctx) == [
        "batch", "check", "compare", "deform", "export", "import", "schema", "suggest",
        "validate",
    ]  # fmt: skip
    for name in cli.list_commands(ctx):
        command = cli.get_command(ctx, name)
        result = CliRunner().invoke(cli, [name, "--help"])
        assert result.exit_code == 0, name
        assert command.help and len(command.help) > 20, name


def test_deform_writes_the_layout(strip_files, tmp_path):
    rig, anim = strip_files
    out = tmp_path / "out"
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out), "--size", "64"])
    assert status == 0, err
    files = sorted(p.name for p in (out / "ccm").iterdir())
    assert len(files) == 11 * 3
    assert files[:3] == ["frame_00000.csv", "frame_00000.png", "frame_00000.svg"]
    rest = read_csv(out / "ccm" / "frame_00000.csv")
    data = json.loads(rig.read_text())
    assert np.abs(rest - np.array(data["parts"][0]["outline"])).max() < 1e-9


def test_deform_spec_labels_frames_and_npy(strip_files, tmp_path):
    rig, anim = strip_files
    out = tmp_path / "out"
    spec = "ccm:tension=0:parameterization=uniform"
    args = ["deform", str(rig), str(anim), "-o", str(out), "--method", spec]
    status, _, err = run(args + ["--format", "csv,npy", "--frames", "3:7"])
    assert status == 0, err
    folder = out / "ccm_tension-0_parameterization-uniform"
    assert sorted(p.name for p in folder.glob("*.csv")) == [
        f"frame_0000{i}.csv" for i in range(3, 7)
    ]
    shard = np.load(folder / "vertices_00003-00007.npy")
    assert shard.shape == (4, 18, 2) and shard.dtype == np.float64
    assert np.array_equal(shard[1], read_csv(folder / "frame_00004.csv"))
    # The full run's array holds the shard's frames, bit for bit. It is
    # another run (other formats): it replaces the shard's files.
    status, _, err = run(args + ["--format", "npy"])
    assert status == 2 and "holds another run" in err and "formats" in err
    status, _, _ = run(args + ["--format", "npy", "--overwrite"])
    assert not (folder / "frame_00004.csv").exists()
    full = np.load(folder / "vertices.npy")
    assert full.shape == (11, 18, 2) and np.array_equal(full[3:7], shard)


def test_frame_numbers_pad_to_the_last_index(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM, fps=1000, duration=100))
    out = tmp_path / "out"
    status, _, err = run(
        ["deform", str(rig), str(anim), "-o", str(out), "--format", "csv", "--frames", "99998:"]
    )
    assert status == 0, err
    assert sorted(p.name for p in (out / "ccm").iterdir()) == [
        "frame_099998.csv",
        "frame_099999.csv",
        "frame_100000.csv",
    ]


def test_same_inputs_same_bytes(strip_files, tmp_path):
    rig, anim = strip_files
    for name in ("a", "b"):
        args = ["deform", str(rig), str(anim), "-o", str(tmp_path / name), "--size", "64"]
        assert run(args + ["--format", "svg,png,csv,npy"])[0] == 0
    a = sorted((tmp_path / "a").rglob("*"))
    b = sorted((tmp_path / "b").rglob("*"))
    assert [p.relative_to(tmp_path / "a") for p in a] == [p.relative_to(tmp_path / "b") for p in b]
    for pa, pb in zip(a, b, strict=True):
        if pa.is_file():
            assert pa.read_bytes() == pb.read_bytes(), pa.name


@pytest.mark.parametrize(
    "args, message",
    [
        (["--method", "lbs:tension=1"], "does not apply to lbs"),
        (["--method", "nope"], "unknown method 'nope'"),
        (["--method", "ccm:colour=red"], "unknown setting 'colour'"),
        (["--method", "ccm:tension=2"], "tension in"),
        (["--method", "ccm:detail=yes"], "true or false"),
        (["--frames", "50:60"], "no frames in range"),
        (["--frames", "5:x"], "expected A:B"),
        (["--frames", "-5:"], "frame numbers start at 0"),
        (["--frames", "3:-1"], "frame numbers start at 0"),
        (["--frames", "99"], "no frames in range"),
        (["--method", "cmm"], "did you mean 'ccm'?"),
        (["--view", "0,0,1"], "--view"),
        (["--view", "5,0,1,1"], "x0 < x1"),
        (["--format", "svg,gif"], "--format"),
    ],
)
def test_usage_errors(strip_files, tmp_path, args, message):
    rig, anim = strip_files
    out = tmp_path / "out"
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out)] + args)
    assert status == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def _mutations():
    """(what, file, mutate(rig, anim), JSON path the message must name)."""

    def bones(f):
        return lambda r, a: f(r["bones"])

    return [
        ("duplicate bone", "rig", bones(lambda b: b[1].update(name="upper")), r"bones\[1\]"),
        ("unknown parent", "rig", bones(lambda b: b[1].update(parent="x")), r"bones\[1\]"),
        (
            "cycle",
            "rig",
            bones(lambda b: b[0].update(parent="hand")),
            r"cycle",
        ),
        (
            "weights sum",
            "rig",
            lambda r, a: r["parts"][0]["weights"].__setitem__(7, {"upper": 0.8}),
            r"parts\[0\]\.weights\[7\]",
        ),
        (
            "negative weight",
            "rig",
            lambda r, a: r["parts"][0]["weights"].__setitem__(2, {"upper": 1.5, "lower": -0.5}),
            r"parts\[0\]\.weights\[2\]",
        ),
        (
            "weight on unknown bone",
            "rig",
            lambda r, a: r["parts"][0]["weights"].__setitem__(2, {"elbow": 1}),
            r"parts\[0\]\.weights\[2\]",
        ),
        (
            "cluster index",
            "rig",
            lambda r, a: r["parts"][0]["clusters"][0].update(vertices=[2, 99]),
            r"parts\[0\]\.clusters\[0\]\.vertices",
        ),
        (
            "sample pose",
            "rig",
            lambda r, a: r["cluster_samples"][0].update(pose="bend2"),
            r"cluster_samples\[0\]\.pose",
        ),
        (
            "sample part",
            "rig",
            lambda r, a: r["psd_shapes"][0].update(part="leg"),
            r"psd_shapes\[0\]\.part",
        ),
        (
            "unknown field",
            "rig",
            lambda r, a: r["parts"][0].update(colour="red"),
            r"parts\[0\]",
        ),
        ("string number", "rig", bones(lambda b: b[0].update(x="1")), r"bones\[0\]\.x"),
        (
            "keys out of order",
            "anim",
            lambda r, a: a["tracks"]["lower"]["rotation"].reverse(),
            r"tracks\.lower\.rotation",
        ),
        ("fps", "anim", lambda r, a: a.update(fps=0), r"fps"),
        ("duration", "anim", lambda r, a: a.update(duration=-1), r"duration"),
        (
            "bezier x",
            "anim",
            lambda r, a: a["tracks"]["lower"]["rotation"][1].update(curve=[1.5, 0, 0.5, 1]),
            r"tracks\.lower\.rotation\[1\]\.curve",
        ),
        (
            "unknown bone track",
            "anim",
            lambda r, a: a["tracks"].update(elbow={"rotation": [{"t": 0, "value": 1}]}),
            r"tracks\.elbow",
        ),
        (
            "zero scale in a frame",
            "anim",
            lambda r, a: a["tracks"]["lower"].update(
                scale=[{"t": 0, "value": [1, 1]}, {"t": 1, "value": [0, 1]}]
            ),
            r"frame 10",
        ),
    ]


@pytest.mark.parametrize(
    "what, which, mutate, path", _mutations(), ids=[m[0] for m in _mutations()]
)
def test_bad_input_exits_2_naming_the_place(tmp_path, what, which, mutate, path):
    rig_data, anim_data = strip_rig(), anim_for(copy.deepcopy(BEND_ANIM))
    if what == "zero scale in a frame":
        # Pose space takes the log of scales on channels the samples name.
        rig_data["poses"]["bend"]["lower"]["scale"] = [1, 1.2]
    mutate(rig_data, anim_data)
    rig = write_json(tmp_path / "rig.json", rig_data)
    anim = write_json(tmp_path / "anim.json", anim_data)
    out = tmp_path / "out"
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out)])
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"{which}.json" in lines[0]
    assert re.search(path, lines[0]), lines[0]
    assert "Traceback" not in err
    assert not out.exists()


def test_error_in_a_late_frame_writes_nothing(tmp_path):
    rig_data = strip_rig()
    rig_data["poses"]["bend"]["lower"]["scale"] = [1, 1.2]
    anim_data = anim_for(copy.deepcopy(BEND_ANIM), fps=100, duration=10)
    anim_data["tracks"]["lower"]["scale"] = [
        {"t": 9.5, "value": [1, 1]},
        {"t": 9.9, "value": [-1, 1]},
    ]
    rig = write_json(tmp_path / "rig.json", rig_data)
    anim = write_json(tmp_path / "anim.json", anim_data)
    out = tmp_path / "out"
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out), "--frames", "0:10"])
    assert status == 2 and re.search(r"frame 9[5-9]\d:", err) and "lower" in err
    assert not out.exists()


def test_missing_file_and_bad_json(tmp_path):
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    status, _, err = run(["deform", str(tmp_path / "nope.json"), str(anim)])
    assert status == 2 and "nope.json" in err
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "ccm-rig",\n  "version": 1,, }')
    status, _, err = run(["deform", str(bad), str(anim)])
    assert status == 2 and "bad.json" in err and "line 2" in err


def test_validate_reports_every_problem(tmp_path, strip_files):
    rig, anim = strip_files
    status, out, _ = run(["validate", str(rig), str(anim)])
    assert status == 0 and out.count(": ok") == 2
    data = strip_rig()
    data["parts"][0]["weights"][3] = {"upper": 0.3}
    data["parts"][0]["weights"][5] = {"upper": 0.3}
    bad = write_json(tmp_path / "bad.json", data)
    status, _, err = run(["validate", str(bad)])
    assert status == 2
    assert "weights[3]" in err and "weights[5]" in err


def test_validate_checks_anim_against_rig(tmp_path, strip_files):
    rig, _ = strip_files
    anim = write_json(
        tmp_path / "a2.json", anim_for({"elbow": {"rotation": [{"t": 0, "value": 1}]}})
    )
    status, _, err = run(["validate", str(rig), str(anim)])
    assert status == 2 and "tracks.elbow" in err


def test_schema_prints_json():
    for kind in ("rig", "anim"):
        status, out, _ = run(["schema", kind])
        assert status == 0
        schema = json.loads(out)
        assert "properties" in schema and "format" in schema["properties"]


def test_output_never_overwrites_inputs(tmp_path):
    # An input that sits where an output would go is refused, untouched.
    out = tmp_path / "out"
    (out / "ccm").mkdir(parents=True)
    rig = write_json(out / "ccm" / "frame_00000.csv", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    before = rig.read_bytes()
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out)])
    assert status == 2 and "overwrite" in err
    assert rig.read_bytes() == before


def test_inputs_in_the_output_folder_are_kept(tmp_path):
    rig = write_json(tmp_path / "rig.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    before = rig.read_bytes(), anim.read_bytes()
    status, _, _ = run(["deform", str(rig), str(anim), "-o", str(tmp_path), "--format", "csv"])
    assert status == 0
    assert (rig.read_bytes(), anim.read_bytes()) == before
    assert (tmp_path / "ccm" / "frame_00010.csv").exists()


def test_demo_sample_runs(tmp_path):
    out = tmp_path / "demo"
    rig, anim = SAMPLES / "cylinder" / "rig.json", SAMPLES / "cylinder" / "anim.json"
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(out), "--format", "csv"])
    assert status == 0, err
    assert len(list((out / "ccm").glob("frame_*.csv"))) == 85


def test_checking_commands_do_not_load_the_renderer(strip_files):
    # `ccm validate` and `ccm check` run often in CI: they import what they use.
    rig, anim = strip_files
    code = (
        "import sys\n"
        "from ccm_cli.cli import main\n"
        "try:\n"
        f"    main(['validate', {str(rig)!r}, {str(anim)!r}])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        "print(sorted(m for m in ('matplotlib', 'shapely') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize(("formats", "loaded"), [("svg,csv", []), ("svg,png", ["matplotlib"])])
def test_only_png_frames_load_matplotlib(strip_files, tmp_path, formats, loaded):
    # SVG is written as text: a run without PNG skips ~0.5 s of importing matplotlib.
    rig, anim = strip_files
    code = (
        "import sys\n"
        "from ccm_cli.cli import main\n"
        "try:\n"
        f"    main(['deform', {str(rig)!r}, {str(anim)!r}, '-o', {str(tmp_path)!r},"
        f" '--format', {formats!r}, '--jobs', '1'])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        "print(sorted(m for m in ('matplotlib',) if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == str(loaded)
    assert (tmp_path / "ccm" / "frame_00003.svg").exists()


def test_a_shard_manifest_is_an_output_too(tmp_path):
    rig = write_json(tmp_path / "manifest_00000-00005.json", strip_rig())
    anim = write_json(tmp_path / "anim.json", anim_for(BEND_ANIM))
    before = rig.read_bytes()
    status, _, err = run(["deform", str(rig), str(anim), "-o", str(tmp_path), "--frames", "0:5"])
    assert status == 2 and "overwrite" in err
    assert rig.read_bytes() == before


@pytest.mark.parametrize("preset, expected", [(None, "1"), ("2", "1")])
def test_blas_runs_one_thread_whatever_the_environment_says(preset, expected):
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    code = (
        "import sys, ccm_cli.cli, os; "
        "assert 'numpy' in sys.modules; print(os.environ['OPENBLAS_NUM_THREADS'])"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == expected
