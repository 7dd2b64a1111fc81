"""`ccm import` on hostile or broken sources, every one made here: each is
refused with one line on stderr and exit status 2, no traceback, nothing
written and no temporary file left. The command runs in a child process with
a time-out and a cap on its memory, so that a regression (a cyclic node graph
walked for ever, a count of 10**12 allocated) fails the test instead of
hanging the machine."""

from __future__ import annotations

import base64
import json
import os
import re
import resource
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_import import TINY_TSCN, tiny_gltf, write_gltf

from ccm_cli.errors import InputError
from ccm_cli.importers import import_file
from ccm_cli.importers.gltf import Document
from ccm_cli.importers.source import MAX_NESTING, Source, decode_data_uri

DEEP = 100_000
#: Hang and runaway-memory guards for the child process (not a speed test:
#: each of these refusals takes a fraction of a second).
TIMEOUT_S = 30
MEMORY_CAP = 1 << 30

_MAIN = "import sys; from ccm_cli.cli import main; main(sys.argv[1:])"


def _cap_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def run_import(src, out, *, env=None) -> tuple[int, list[str]]:
    """``ccm import SRC -o OUT`` in a child process: its status and stderr lines."""
    proc = subprocess.run(
        [sys.executable, "-c", _MAIN, "import", str(src), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        preexec_fn=_cap_memory,
        env={**os.environ, **(env or {})},
    )
    return proc.returncode, proc.stderr.splitlines()


def assert_refused(tmp_path: Path, src, match: str, *, env=None) -> str:
    """The import of ``src`` is refused in one line matching ``match``."""
    out = tmp_path / "out"
    status, err = run_import(src, out, env=env)
    assert status == 2, err
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith(f"ccm: {src}: "), line
    assert re.search(match, line), line
    assert not out.exists()
    assert not list(tmp_path.rglob(".ccm-tmp-*"))
    return line


def _with_blob_file(folder: Path, doc: dict, blob: bytes, uri: str) -> Path:
    """The glTF ``doc`` in ``folder`` with its buffer in a file named by ``uri``."""
    doc["buffers"][0]["uri"] = uri
    path = folder / "scene.gltf"
    path.write_text(json.dumps(doc))
    return path


def _embedded(doc: dict, blob: bytes) -> dict:
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(
        blob
    ).decode("ascii")
    return doc


def _glb_bytes(doc: dict, blob: bytes, *, text: bytes | None = None) -> bytes:
    if text is None:
        text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text
    body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


# ---------------------------------------------------------------------------
# The node graph and the accessors.


@pytest.mark.parametrize(
    "children, match",
    [
        ({1: [0]}, r"the node hierarchy has a cycle: nodes\[1\] -> nodes\[0\] -> nodes\[1\]$"),
        ({2: [2]}, r"the node hierarchy has a cycle: nodes\[2\] -> nodes\[2\]"),
        ({2: [1]}, r"nodes\[1\] is a child of both nodes\[0\] and nodes\[2\]"),
    ],
)
def test_cyclic_node_graph(tmp_path, children, match):
    doc, blob = tiny_gltf()
    for node, kids in children.items():
        doc["nodes"][node]["children"] = kids
    src = tmp_path / "cyclic.gltf"
    src.write_text(json.dumps(_embedded(doc, blob)))
    assert_refused(tmp_path, src, match)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"count": 16}, r"accessors\[1\]: reads past its buffer view"),
        ({"byteOffset": 4}, r"accessors\[1\]: reads past its buffer view"),
        ({"byteOffset": -12}, r"accessors\[1\]\.byteOffset: -12, expected a whole number >= 0"),
        ({"count": 10**12}, r"accessors\[1\]: reads past its buffer view"),
        ({"count": -1}, r"accessors\[1\]\.count: -1, expected a whole number"),
        ({"count": 10**12, "bufferView": None}, r"count 1000000000000 without a buffer view: "),
    ],
)
def test_accessor_outside_its_buffer_view(tmp_path, change, match):
    doc, blob = tiny_gltf()
    for k, v in change.items():
        if v is None:
            del doc["accessors"][1][k]
        else:
            doc["accessors"][1][k] = v
    src = tmp_path / "accessor.gltf"
    src.write_text(json.dumps(_embedded(doc, blob)))
    assert_refused(tmp_path, src, match)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"byteOffset": -4}, r"bufferViews\[1\]\.byteOffset: -4, expected a whole number >= 0"),
        ({"byteLength": 10**12}, r"bufferViews\[1\]: bytes \d+ to \d+, past the end of buffers"),
        ({"byteStride": 4}, r"bufferViews\[1\]\.byteStride: 4, less than an element"),
        ({"buffer": 3}, r"bufferViews\[1\]\.buffer: no such buffer 3"),
    ],
)
def test_buffer_view_outside_its_buffer(tmp_path, change, match):
    doc, blob = tiny_gltf()
    doc["bufferViews"][1].update(change)
    src = tmp_path / "view.gltf"
    src.write_text(json.dumps(_embedded(doc, blob)))
    assert_refused(tmp_path, src, match)


def test_sparse_normalized_accessor_is_scaled_like_the_rest(tmp_path):
    # Base values 0..3 as normalized uint8, two of them replaced sparsely by 255 and 51.
    blob = bytes([0, 1, 2, 3]) + bytes([1, 3]) + bytes([255, 51])
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 4},
            {"buffer": 0, "byteOffset": 4, "byteLength": 2},
            {"buffer": 0, "byteOffset": 6, "byteLength": 2},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5121,
                "normalized": True,
                "count": 4,
                "type": "SCALAR",
                "sparse": {
                    "count": 2,
                    "indices": {"bufferView": 1, "componentType": 5121},
                    "values": {"bufferView": 2},
                },
            }
        ],
    }
    src = tmp_path / "sparse.gltf"
    src.write_text(json.dumps(_embedded(doc, blob)))
    source = Source(src)
    values = Document(source, source.json())._read(doc["accessors"][0], "accessors[0]")
    assert values[:, 0] == pytest.approx(np.array([0, 255, 2, 51]) / 255)


# ---------------------------------------------------------------------------
# Buffers: only regular files in the glTF's own folder, within the size limit.


def test_fifo_as_buffer(tmp_path):
    doc, blob = tiny_gltf()
    os.mkfifo(tmp_path / "pipe.bin")
    src = _with_blob_file(tmp_path, doc, blob, "pipe.bin")
    message = r"buffers\[0\]: 'pipe\.bin': cannot read a FIFO; expected a regular file"
    assert_refused(tmp_path, src, message)


def test_dev_zero_symlink_as_buffer(tmp_path):
    doc, blob = tiny_gltf()
    (tmp_path / "zero.bin").symlink_to("/dev/zero")
    src = _with_blob_file(tmp_path, doc, blob, "zero.bin")
    assert_refused(tmp_path, src, r"buffers\[0\]: 'zero\.bin' is a symlink out of the folder")


def test_symlink_to_a_file_outside_as_buffer(tmp_path):
    doc, blob = tiny_gltf()
    folder = tmp_path / "scene"
    folder.mkdir()
    (tmp_path / "secret.bin").write_bytes(blob)
    (folder / "data.bin").symlink_to(tmp_path / "secret.bin")
    src = _with_blob_file(folder, doc, blob, "data.bin")
    assert_refused(tmp_path, src, r"'data\.bin' is a symlink out of the folder of scene\.gltf")


@pytest.mark.parametrize(
    "uri, match",
    [
        ("../outside.bin", r"'\.\./outside\.bin' leads out of the folder of scene\.gltf"),
        ("sub/../../outside.bin", r"leads out of the folder of scene\.gltf"),
        ("%2E%2E/outside.bin", r"'\.\./outside\.bin' leads out of the folder"),
        ("ABSOLUTE", r"is an absolute path; ccm reads only files in the folder of scene\.gltf"),
        ("file:///etc/passwd", r"only data: URIs and paths relative to scene\.gltf are read"),
        ("https://example.com/a.bin", r"only data: URIs and paths relative to scene\.gltf"),
    ],
)
def test_buffer_uri_out_of_the_folder(tmp_path, uri, match):
    doc, blob = tiny_gltf()
    folder = tmp_path / "scene"
    folder.mkdir()
    (tmp_path / "outside.bin").write_bytes(blob)
    if uri == "ABSOLUTE":
        uri = str(tmp_path / "outside.bin")
    src = _with_blob_file(folder, doc, blob, uri)
    assert_refused(tmp_path, src, match)


def test_buffers_inside_the_folder_are_read(tmp_path):
    doc, blob = tiny_gltf()
    (tmp_path / "bufs").mkdir()
    (tmp_path / "bufs" / "real.bin").write_bytes(blob)
    (tmp_path / "link.bin").symlink_to("bufs/real.bin")
    expect = import_file(write_gltf(tmp_path / "embedded.gltf"))
    for uri in ("bufs/real.bin", "./bufs/../bufs/real.bin", "link.bin", "bufs%2Freal.bin"):
        got = import_file(_with_blob_file(tmp_path, doc, blob, uri))
        assert got.rig["parts"] == expect.rig["parts"], uri


def test_buffer_over_the_size_limit(tmp_path):
    doc, blob = tiny_gltf()
    (tmp_path / "big.bin").write_bytes(blob + bytes(200_000))
    src = _with_blob_file(tmp_path, doc, blob, "big.bin")
    assert src.stat().st_size < 50_000
    line = assert_refused(
        tmp_path,
        src,
        r"buffers\[0\]: 'big\.bin': file of 0\.2\d+ MB, over the limit of 0\.05 MB; "
        "set CCM_MAX_FILE_MB to raise it",
        env={"CCM_MAX_FILE_MB": "0.05"},
    )
    assert "big.bin" in line


def test_data_uri_over_the_size_limit_is_refused_before_decoding(monkeypatch):
    monkeypatch.setenv("CCM_MAX_FILE_MB", "0.001")
    uri = "data:application/octet-stream;base64," + "AAAA" * 400
    with pytest.raises(
        InputError, match=r"buffers\[0\]: data URI of 0\.0012 MB, over the limit of 0\.001 MB"
    ):
        decode_data_uri(uri, file="a.gltf", what="buffers[0]")
    small = "data:application/octet-stream;base64," + "AAAA" * 16
    assert decode_data_uri(small, file="a.gltf", what="buffers[0]") == bytes(48)


def test_data_uri_not_base64(tmp_path):
    doc, blob = tiny_gltf()
    doc["buffers"][0]["uri"] = "data:text/plain,hello"
    src = tmp_path / "plain.gltf"
    src.write_text(json.dumps(doc))
    assert_refused(tmp_path, src, r"buffers\[0\]: data URI is not base64")


# ---------------------------------------------------------------------------
# The source itself.


def test_source_over_the_size_limit(tmp_path):
    src = write_gltf(tmp_path / "tiny.gltf")
    assert_refused(
        tmp_path,
        src,
        r"file of 0\.0\d+ MB, over the limit of 0\.001 MB; set CCM_MAX_FILE_MB to raise it",
        env={"CCM_MAX_FILE_MB": "0.001"},
    )


def test_fifo_and_device_as_source(tmp_path):
    os.mkfifo(tmp_path / "pipe.gltf")
    assert_refused(tmp_path, tmp_path / "pipe.gltf", r"cannot read a FIFO; expected a regular file")
    (tmp_path / "zero.glb").symlink_to("/dev/zero")
    message = r"cannot read a character device; expected a regular"
    assert_refused(tmp_path, tmp_path / "zero.glb", message)


def test_unknown_and_unsupported_sources(tmp_path):
    src = tmp_path / "notes.json"
    src.write_text('{"asset": "not an object"}')
    assert_refused(tmp_path, src, r"unknown file format; ccm imports glTF 2\.0 JSON \(\.gltf\), ")
    src = tmp_path / "hero_ske.json"
    src.write_text(json.dumps({"version": "5.5", "frameRate": 24, "armature": []}))
    assert_refused(tmp_path, src, r"armature: no armature in the file")
    src = tmp_path / "hero.json"
    src.write_text(json.dumps({"skeleton": {"spine": "4.2"}, "bones": []}))
    assert_refused(tmp_path, src, r"Spine JSON is not supported yet; ccm imports glTF")


# ---------------------------------------------------------------------------
# Nesting.


def _deep_gltf_text(depth: int) -> str:
    doc, blob = tiny_gltf()
    text = json.dumps(_embedded(doc, blob))
    return text[:-1] + f', "extras": {_nested(depth)}}}'


def test_deeply_nested_gltf(tmp_path):
    src = tmp_path / "deep.gltf"
    src.write_text(_deep_gltf_text(DEEP))
    assert_refused(tmp_path, src, rf"JSON arrays and objects nested more than {MAX_NESTING} levels")


def test_deeply_nested_glb(tmp_path):
    doc, blob = tiny_gltf()
    text = json.dumps(doc)
    text = (text[:-1] + f', "extras": {_nested(DEEP)}}}').encode()
    src = tmp_path / "deep.glb"
    src.write_bytes(_glb_bytes(doc, blob, text=text))
    assert_refused(tmp_path, src, rf"nested more than {MAX_NESTING} levels deep; ccm reads no")


def test_deeply_nested_json_of_unknown_kind(tmp_path):
    src = tmp_path / "deep.json"
    src.write_text('{"a": ' + _nested(DEEP) + "}")
    assert_refused(tmp_path, src, rf"nested more than {MAX_NESTING} levels deep")


def test_deeply_nested_tscn(tmp_path):
    src = tmp_path / "deep.tscn"
    text = TINY_TSCN.read_text()
    line = text.count("\n") + 3
    src.write_text(text + f'\n[node name="Deep" type="Node2D" parent="."]\nx = {_nested(DEEP)}\n')
    assert_refused(
        tmp_path, src, rf"line {line}: values nested more than {MAX_NESTING} levels deep"
    )


def test_nesting_within_the_limit_is_read(tmp_path):
    src = tmp_path / "extras.gltf"
    src.write_text(_deep_gltf_text(MAX_NESTING - 1))
    assert import_file(src).rig["bones"]
    tscn = tmp_path / "extras.tscn"
    deep = '{"a": {"b": {"c": ' + _nested(MAX_NESTING - 3) + "}}}"
    tscn.write_text(
        TINY_TSCN.read_text() + f'\n[node name="D" type="Node2D" parent="."]\nx = {deep}\n'
    )
    assert import_file(tscn).rig["bones"]


# ---------------------------------------------------------------------------
# Animations: long spans are refused before they are resampled.


def test_key_times_spanning_too_many_frames(tmp_path):
    doc, blob = tiny_gltf()
    blob = bytearray(blob)
    view = doc["bufferViews"][doc["accessors"][9]["bufferView"]]
    struct.pack_into("<f", blob, view["byteOffset"] + 4, 1e30)  # CUBICSPLINE times [0, 1e30]
    src = tmp_path / "long.gltf"
    src.write_text(json.dumps(_embedded(doc, bytes(blob))))
    assert_refused(
        tmp_path, src, r"animation 'bend': keys over 1e\+30 s at 24 fps: .*CCM_MAX_FRAMES"
    )


def test_sparse_godot_track_numbers_are_not_counted_through(tmp_path):
    src = tmp_path / "tracks.tscn"
    text = TINY_TSCN.read_text().replace("tracks/1/", "tracks/1000000000/")
    src.write_text(text)
    status, err = run_import(src, tmp_path / "out")
    assert status == 0, err
    assert (tmp_path / "out" / "tracks.wave.anim.json").exists()


# ---------------------------------------------------------------------------
# What an import writes.


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_are_written_with_the_users_umask(tmp_path, umask):
    src = write_gltf(tmp_path / "tiny.gltf")
    old = os.umask(umask)
    try:
        status, err = run_import(src, tmp_path / "out")
    finally:
        os.umask(old)
    assert status == 0, err
    written = sorted((tmp_path / "out").iterdir())
    assert len(written) == 3
    for path in written:
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert not list(tmp_path.rglob(".ccm-tmp-*"))
