"""Any input, a clean answer: property-based tests that damage valid rigs and
animations and run ``ccm deform`` on them in-process.

Every run must end in one of two ways: exit 0 with every CSV value finite, or
exit 2 with one line on stderr (``ccm: FILE: ...``) and no output folder. Never
a traceback, exit 1 or a signal. The damage is what CI and render farms see:
keys deleted, values of the wrong type, NaN and Infinity tokens, numbers too
large for float64, empty arrays, deep junk, and raw bytes cut short, not UTF-8,
behind a BOM or nested a hundred thousand levels deep.

Runs are kept small (a 10-vertex strip, 4 frames, CSV only) so the whole file
takes well under a minute; the frame limit is lowered so that damage to
``fps`` or ``duration`` is refused instead of writing a million CSVs.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import tempfile
import traceback
from pathlib import Path

import pytest
from conftest import BEND_ANIM, anim_for, strip_rig
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ccm_cli.cli import main

METHODS = ["lbs", "psd", "ccm", "dqs"]

#: Multiplies every example count: ``CCM_FUZZ_SCALE=20 pytest tests/test_fuzz.py``
#: for a longer hunt (a nightly job); 1 keeps the file to about ten seconds.
SCALE = max(1, int(os.environ.get("CCM_FUZZ_SCALE", "1")))

FUZZ = settings(
    max_examples=1000 * SCALE,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _rig() -> dict:
    rig = strip_rig(n_side=5, interior=True)
    rig["bones"][1]["scale"] = [1.0, 1.0]
    return rig


RIG = _rig()
ANIM = anim_for(
    {
        **BEND_ANIM,
        "upper": {"translation": [{"t": 0, "value": [0, 0]}, {"t": 1, "value": [5, -3]}]},
    },
    fps=3,
    duration=1.0,
)


@pytest.fixture(autouse=True)
def _small_limits(monkeypatch):
    # Damage to fps or duration must not make a fuzz run write a million frames.
    monkeypatch.setenv("CCM_MAX_FRAMES", "40")


def run_deform(rig: bytes, anim: bytes, method: str) -> None:
    """Run ``ccm deform`` on the two files' bytes and check the contract."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "rig.json").write_bytes(rig)
        (tmp / "anim.json").write_bytes(anim)
        out = tmp / "out"
        argv = ["deform", str(tmp / "rig.json"), str(tmp / "anim.json"), "-o", str(out)]
        argv += ["--method", method, "--format", "csv"]
        status, err = _call(argv)
        _check_outcome(status, err, out, ("rig.json", "anim.json"))


def _call(argv) -> tuple[int, str]:
    err = io.StringIO()
    status = None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            main(argv)
        except SystemExit as exc:
            status = exc.code
        except BaseException:  # noqa: BLE001 - a traceback is the failure we look for
            pytest.fail(f"ccm {' '.join(argv)} raised:\n{traceback.format_exc()}")
    return status, err.getvalue()


def _check_outcome(status, err: str, out: Path, files) -> None:
    event(f"exit {status}")
    assert status in (0, 2), f"exit {status!r}:\n{err}"
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if not line.startswith("ccm: warning:")]
    if status == 2:
        assert len(lines) == 1, f"expected one line, got:\n{err}"
        assert lines[0].startswith("ccm: "), err
        assert any(name in lines[0] for name in files), f"no file named: {err}"
        assert not out.exists(), f"exit 2 but {out} was written: {err}"
        return
    csvs = sorted(out.rglob("*.csv"))
    assert csvs, f"exit 0 but no CSV written: {err}"
    for path in csvs:
        rows = path.read_text().splitlines()
        assert rows[0] == "part,vertex,x,y"
        for row in rows[1:]:
            x, y = (float(v) for v in row.split(",")[2:])
            assert math.isfinite(x) and math.isfinite(y), f"{path.name}: {row}"


# -- mutations of the JSON tree ---------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.sampled_from([0, -1, 10**400, -(10**400), 2**63, 1e308, -1e308, 5e-324, 1e9 + 1]),
    st.floats(allow_nan=True, allow_infinity=True),  # NaN / Infinity tokens in the text
    st.text(max_size=6),
    st.sampled_from(["", "upper", "lower", "hand", "arm", "bend", "twist", "linear", "step"]),
)
JUNK = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.sampled_from(["t", "value", "name", "x", "0", "", "??"]), inner),
    ),
    max_leaves=6,
)


def _swap_type(value):
    """The same content under another JSON type."""
    if isinstance(value, dict):
        return list(value.values())
    if isinstance(value, list):
        return {str(i): v for i, v in enumerate(value)}
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return str(value)
    if isinstance(value, str):
        return [value]
    return 0


def _mutate(data, tree):
    """Walk to a random node of ``tree`` and damage it in place."""
    node = tree
    while True:
        children = list(node.items()) if isinstance(node, dict) else list(enumerate(node))
        if not children:
            break
        key, child = children[data.draw(st.integers(0, len(children) - 1), label="child")]
        if isinstance(child, dict | list) and child and data.draw(st.booleans(), label="deeper"):
            node = child
            continue
        op = data.draw(st.sampled_from(["delete", "junk", "empty", "swap", "deep"]), label="op")
        if op == "delete":
            del node[key]
        elif op == "junk":
            node[key] = data.draw(JUNK, label="junk")
        elif op == "empty":
            node[key] = [] if data.draw(st.booleans()) else {}
        elif op == "swap":
            node[key] = _swap_type(child)
        else:  # junk nested deeper than anything a rig holds, but parseable
            depth = data.draw(st.integers(2, 300), label="depth")
            value = child
            for _ in range(depth):
                value = [value]
            node[key] = value
        return
    # An empty container: fill it with junk instead.
    if isinstance(node, dict):
        node["junk"] = data.draw(JUNK)
    else:
        node.append(data.draw(JUNK))


@FUZZ
@given(data=st.data(), method=st.sampled_from(METHODS), target=st.sampled_from(["rig", "anim"]))
def test_damaged_json_gives_a_clean_answer(data, method, target):
    rig, anim = copy.deepcopy(RIG), copy.deepcopy(ANIM)
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        _mutate(data, rig if target == "rig" else anim)
    run_deform(json.dumps(rig).encode(), json.dumps(anim).encode(), method)


# -- numbers that stay numbers ---------------------------------------------
# Damage of the right type passes validation more often, so these runs reach
# the engine: zero scales, coincident vertices, 180-degree bends, extremes.

EXTREME = st.one_of(
    st.sampled_from([0, 0.0, -0.0, 1, -1, 180, -180, 360, 90.0000001, 1e-300, 5e-324]),
    st.sampled_from([1e9, -1e9, 1e-9, 0.5, 2, 1e6, -1e6]),
    st.floats(-1e9, 1e9, allow_nan=False),
    st.integers(-(10**9), 10**9),
)


def _leaves(tree, loc=()):
    """Paths to every number (not boolean) and every sibling list of ``tree``."""
    if isinstance(tree, dict):
        items = tree.items()
    elif isinstance(tree, list):
        items = enumerate(tree)
    else:
        return
    for key, value in items:
        if isinstance(value, int | float) and not isinstance(value, bool):
            yield (*loc, key)
        else:
            yield from _leaves(value, (*loc, key))


def _at(tree, loc):
    for key in loc:
        tree = tree[key]
    return tree


@FUZZ
@given(data=st.data(), method=st.sampled_from(METHODS), target=st.sampled_from(["rig", "anim"]))
def test_extreme_numbers_give_a_clean_answer(data, method, target):
    trees = {"rig": copy.deepcopy(RIG), "anim": copy.deepcopy(ANIM)}
    tree = trees[target]
    leaves = list(_leaves(tree))
    for _ in range(data.draw(st.integers(1, 4), label="changes")):
        loc = leaves[data.draw(st.integers(0, len(leaves) - 1), label="leaf")]
        parent = _at(tree, loc[:-1])
        if isinstance(parent, list) and len(parent) == 2 and data.draw(st.booleans()):
            # A point copied from another: coincident vertices or sample positions.
            grand = _at(tree, loc[:-2])
            if isinstance(grand, list) and len(grand) > 1:
                source = data.draw(st.integers(0, len(grand) - 1), label="copy")
                grand[loc[-2]] = copy.deepcopy(grand[source])
                continue
        parent[loc[-1]] = data.draw(EXTREME, label="number")
    run_deform(json.dumps(trees["rig"]).encode(), json.dumps(trees["anim"]).encode(), method)


# -- damage to the raw bytes ------------------------------------------------


def _truncate(data, raw: bytes) -> bytes:
    return raw[: data.draw(st.integers(0, len(raw) - 1), label="cut")]


def _insert(data, raw: bytes) -> bytes:
    at = data.draw(st.integers(0, len(raw)), label="at")
    junk = data.draw(
        st.one_of(
            st.sampled_from([b"\xff", b"\xfe\xff", b"\xc3", b"\xed\xa0\x80", b"\x00", b"\x80"]),
            st.binary(min_size=1, max_size=4),
        ),
        label="bytes",
    )
    return raw[:at] + junk + raw[at:]


RAW_DAMAGE = {
    "truncate": _truncate,
    "insert": _insert,
    "bom": lambda data, raw: b"\xef\xbb\xbf" + raw,
    "double bom": lambda data, raw: b"\xef\xbb\xbf\xef\xbb\xbf" + raw,
    "utf-16": lambda data, raw: raw.decode().encode("utf-16"),
    "empty": lambda data, raw: b"",
    "whitespace": lambda data, raw: b" \n\t ",
    "top-level array": lambda data, raw: b"[" + raw + b"]",
    "top-level string": lambda data, raw: b'"ccm-rig"',
    "two documents": lambda data, raw: raw + raw,
    "deep arrays": lambda data, raw: b"[" * 100_000 + b"]" * 100_000,
    "deep unclosed": lambda data, raw: b"[" * 100_000,
    "deep objects": lambda data, raw: b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
    "huge integer": lambda data, raw: raw.replace(b'"version": 1', b'"version": ' + b"9" * 5000),
    "huge float": lambda data, raw: raw.replace(b'"version": 1', b'"version": 1' + b"0" * 400),
    "NaN token": lambda data, raw: raw.replace(b"10", b"NaN", 1),
    "Infinity token": lambda data, raw: raw.replace(b"10", b"-Infinity", 1),
    "lone surrogate": lambda data, raw: raw.replace(b'"arm"', b'"\\ud800"'),
}


@settings(FUZZ, max_examples=300 * SCALE)
@given(
    data=st.data(),
    method=st.sampled_from(METHODS),
    target=st.sampled_from(["rig", "anim"]),
    damage=st.sampled_from(sorted(RAW_DAMAGE)),
)
def test_damaged_bytes_give_a_clean_answer(data, method, target, damage):
    raw = {"rig": json.dumps(RIG, indent=1).encode(), "anim": json.dumps(ANIM).encode()}
    raw[target] = RAW_DAMAGE[damage](data, raw[target])
    run_deform(raw["rig"], raw["anim"], method)


@settings(FUZZ, max_examples=200 * SCALE)
@given(data=st.data(), target=st.sampled_from(["rig", "anim"]))
def test_validate_gives_a_clean_answer(data, target):
    """``ccm validate`` reports every problem, each on one line naming the file."""
    rig, anim = copy.deepcopy(RIG), copy.deepcopy(ANIM)
    _mutate(data, rig if target == "rig" else anim)
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / "rig.json", Path(tmp) / "anim.json"]
        paths[0].write_text(json.dumps(rig))
        paths[1].write_text(json.dumps(anim))
        status, err = _call(["validate", *map(str, paths)])
    assert status in (0, 2), f"exit {status!r}:\n{err}"
    assert "Traceback" not in err
    for line in err.splitlines():
        assert line.startswith("ccm: ") and (".json" in line), err
    assert (status == 2) == bool(err.strip()), err


def test_the_undamaged_inputs_run():
    """The fuzz starts from inputs that work, with every method."""
    raw = json.dumps(RIG).encode(), json.dumps(ANIM).encode()
    for method in METHODS:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            (tmp / "rig.json").write_bytes(raw[0])
            (tmp / "anim.json").write_bytes(raw[1])
            argv = ["deform", str(tmp / "rig.json"), str(tmp / "anim.json")]
            status, err = _call(
                argv + ["-o", str(tmp / "out"), "--method", method, "--format", "csv"]
            )
            assert status == 0, err
            assert len(list((tmp / "out" / method).glob("*.csv"))) == 4
