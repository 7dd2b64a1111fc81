"""Rig and animation files (SPEC §4): the examples parse, defaults apply, and
every kind of bad input is refused with the file, the JSON path and what was
expected."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys

import pytest

from ccm_cli import formats
from ccm_cli.errors import AnimError, InputError, RigError
from ccm_cli.formats import (
    Animation,
    Rig,
    ScalarKey,
    VectorKey,
    anim_schema,
    check_anim,
    check_anim_against_rig,
    check_file,
    check_rig,
    load_anim,
    load_rig,
    parse_anim,
    parse_rig,
    rig_schema,
)

# The examples of SPEC §4, verbatim.
SPEC_RIG = {
    "format": "ccm-rig",
    "version": 1,
    "name": "cylinder",
    "bones": [
        {"name": "upper", "parent": None, "x": 0, "y": 0, "rotation": 0, "scale": [1, 1],
         "length": 100},
        {"name": "lower", "parent": "upper", "x": 100, "y": 0, "rotation": 0, "length": 100},
    ],
    "parts": [
        {
            "name": "arm",
            "outline": [[0, 10], [75, 10], [100, 10], [125, 10], [200, 10],
                        [200, -10], [125, -10], [100, -10], [75, -10], [0, -10]],
            "weights": [{"upper": 1}, {"upper": 0.75, "lower": 0.25},
                        {"upper": 0.5, "lower": 0.5}, {"upper": 0.25, "lower": 0.75},
                        {"lower": 1}, {"lower": 1}, {"upper": 0.25, "lower": 0.75},
                        {"upper": 0.5, "lower": 0.5}, {"upper": 0.75, "lower": 0.25},
                        {"upper": 1}],
            "clusters": [{"name": "elbow", "vertices": [2, 7]}],
        }
    ],
    "poses": {"bend90": {"lower": {"rotation": 90}}},
    "cluster_samples": [
        {"pose": "bend90", "part": "arm", "positions": {"2": [92, 18], "7": [107, -7]}}
    ],
    "psd_shapes": [
        {"pose": "bend90", "part": "arm",
         "positions": {"1": [75, 12], "2": [92, 18], "3": [97, 25]}}
    ],
    "settings": {"tension": -0.5, "parameterization": "chord", "free_parameter": "bind",
                 "detail": True, "rbf_width": None, "rbf_regularization": 0},
}  # fmt: skip

SPEC_ANIM = {
    "format": "ccm-anim",
    "version": 1,
    "fps": 24,
    "duration": 2.0,
    "tracks": {
        "lower": {
            "rotation": [
                {"t": 0, "value": 0},
                {"t": 1, "value": 90, "curve": [0.42, 0, 0.58, 1]},
                {"t": 2, "value": 150},
            ]
        }
    },
}

MINIMAL_RIG = {
    "format": "ccm-rig",
    "version": 1,
    "bones": [{"name": "root"}],
    "parts": [{"name": "tri", "outline": [[0, 0], [1, 0], [0, 1]], "weights": [{"root": 1}] * 3}],
}


def rig_with(change) -> dict:
    """A copy of the SPEC rig, changed in place by ``change(data)``."""
    data = copy.deepcopy(SPEC_RIG)
    change(data)
    return data


def anim_with(change) -> dict:
    data = copy.deepcopy(SPEC_ANIM)
    change(data)
    return data


def bad_rig(change, path: str, message: str = ""):
    """Assert that the changed SPEC rig is refused at `path` (a JSON path, plain
    text) with a message containing `message`."""
    with pytest.raises(RigError) as info:
        parse_rig(rig_with(change), file="rig.json")
    text = str(info.value)
    assert text.startswith(f"rig.json: {path}: "), text
    assert message in text
    return info.value


def write(tmp_path, name: str, data) -> str:
    path = tmp_path / name
    if isinstance(data, bytes):
        path.write_bytes(data)
    elif isinstance(data, str):
        path.write_text(data, encoding="utf-8")
    else:
        path.write_text(json.dumps(data), encoding="utf-8")
    return str(path)


# --- The examples and defaults


def test_spec_rig_parses():
    rig = parse_rig(SPEC_RIG)
    assert isinstance(rig, Rig)
    assert [b.name for b in rig.bones] == ["upper", "lower"]
    assert rig.bones[1].parent == "upper"
    assert rig.parts[0].outline[4] == (200.0, 10.0)
    assert rig.parts[0].clusters[0].vertices == [2, 7]
    assert rig.poses["bend90"]["lower"].rotation == 90
    assert rig.poses["bend90"]["lower"].translation is None
    assert rig.cluster_samples[0].vertex_positions == {2: (92.0, 18.0), 7: (107.0, -7.0)}
    assert rig.psd_shapes[0].vertex_positions[3] == (97.0, 25.0)


def test_spec_anim_parses_against_the_spec_rig():
    anim = parse_anim(SPEC_ANIM, rig=parse_rig(SPEC_RIG))
    assert isinstance(anim, Animation)
    assert anim.fps == 24 and anim.duration == 2.0
    keys = anim.tracks["lower"].rotation
    assert [k.t for k in keys] == [0, 1, 2]
    assert all(isinstance(k, ScalarKey) for k in keys)
    assert keys[0].curve == "linear"
    assert keys[1].curve == (0.42, 0.0, 0.58, 1.0)
    assert anim.tracks["lower"].translation is None


def test_defaults_are_applied():
    rig = parse_rig(MINIMAL_RIG)
    bone = rig.bones[0]
    assert (bone.parent, bone.x, bone.y, bone.rotation, bone.scale, bone.length) == (
        None, 0, 0, 0, (1, 1), 0
    )  # fmt: skip
    part = rig.parts[0]
    assert part.clusters == [] and part.interior == [] and part.triangles == []
    assert part.interior_weights == [] and part.n_vertices == 3
    assert rig.poses == {} and rig.cluster_samples == [] and rig.psd_shapes == []
    assert rig.name == "" and rig.note is None
    s = rig.settings
    assert (s.tension, s.parameterization, s.free_parameter, s.detail) == (
        -0.5, "chord", "bind", True
    )  # fmt: skip
    assert s.rbf_width is None and s.rbf_regularization == 0
    # Defaults are not shared between rigs.
    assert parse_rig(MINIMAL_RIG).settings is not s


def test_defaults_match_spec_settings_block():
    assert parse_rig(MINIMAL_RIG).settings == parse_rig(SPEC_RIG).settings


def test_anim_key_defaults_and_vector_keys():
    anim = parse_anim(
        {"format": "ccm-anim", "version": 1, "fps": 30, "duration": 0,
         "note": "made by hand",
         "tracks": {"b": {"translation": [{"t": 0, "value": [1, 2], "curve": "step"}],
                          "scale": [{"t": 0, "value": [2, 2]}]}}}
    )  # fmt: skip
    key = anim.tracks["b"].translation[0]
    assert isinstance(key, VectorKey) and key.value == (1.0, 2.0) and key.curve == "step"
    assert anim.tracks["b"].scale[0].curve == "linear"
    assert anim.note == "made by hand"
    assert parse_anim({"format": "ccm-anim", "version": 1, "fps": 1, "duration": 1}).tracks == {}


def test_mesh_part_parses():
    data = copy.deepcopy(MINIMAL_RIG)
    data["parts"][0].update(
        interior=[[0.2, 0.2]], interior_weights=[{"root": 1}], triangles=[[0, 1, 3], [1, 2, 3]]
    )
    data["bones"].append({"name": "tip", "parent": "root"})
    data["poses"] = {"p": {"tip": {"rotation": 10}}}
    data["psd_shapes"] = [{"pose": "p", "part": "tri", "positions": {"3": [0.3, 0.3]}}]
    part = parse_rig(data).parts[0]
    assert part.n_vertices == 4 and part.triangles == [(0, 1, 3), (1, 2, 3)]


# --- Files


def test_load_files(tmp_path):
    rig = load_rig(write(tmp_path, "rig.json", SPEC_RIG))
    anim = load_anim(write(tmp_path, "anim.json", SPEC_ANIM), rig)
    assert rig.name == "cylinder" and "lower" in anim.tracks
    assert check_rig(tmp_path / "rig.json") == []
    assert check_anim(tmp_path / "anim.json", rig) == []
    assert check_file(tmp_path / "rig.json") == [] and check_file(tmp_path / "anim.json") == []


def test_error_names_the_file_as_given(tmp_path):
    data = rig_with(lambda d: d["parts"][0]["weights"][7].update(upper=0.3))
    path = write(tmp_path, "rig.json", data)
    with pytest.raises(RigError, match=r"parts\[0\]\.weights\[7\]") as info:
        load_rig(path)
    assert str(info.value) == f"{path}: parts[0].weights[7]: weights sum to 0.8, expected 1"
    assert info.value.file == path and info.value.path == "parts[0].weights[7]"


def test_invalid_json_gives_line_and_column(tmp_path):
    path = write(tmp_path, "rig.json", '{\n  "format": "ccm-rig",\n    "version": 1,,\n}')
    with pytest.raises(RigError) as info:
        load_rig(path)
    assert re.fullmatch(rf"{re.escape(path)}: line 3 column 18: invalid JSON: .+", str(info.value))


def test_non_utf8_is_refused(tmp_path):
    path = write(tmp_path, "rig.json", b'{"format": "ccm-rig",\n "name": "\xff"}')
    with pytest.raises(RigError, match=r"line 2 column 11: not valid UTF-8") as info:
        load_rig(path)
    assert str(info.value).startswith(path)


def test_utf8_bom_is_accepted(tmp_path):
    path = write(tmp_path, "rig.json", b"\xef\xbb\xbf" + json.dumps(MINIMAL_RIG).encode())
    assert load_rig(path).bones[0].name == "root"


def test_unreadable_file_is_an_input_error_naming_it(tmp_path):
    missing = str(tmp_path / "nope.json")
    with pytest.raises(InputError, match=re.escape(missing)):
        load_rig(missing)
    with pytest.raises(AnimError, match="cannot read"):
        load_anim(tmp_path)  # a directory
    (err,) = check_file(missing)
    assert isinstance(err, InputError) and err.file == missing


def test_nan_and_infinity_literals_are_refused_with_a_path(tmp_path):
    text = json.dumps(MINIMAL_RIG).replace('"name": "root"', '"name": "root", "x": NaN')
    with pytest.raises(RigError, match=r"bones\[0\]\.x: expected a finite number, got NaN"):
        load_rig(write(tmp_path, "rig.json", text))
    anim = json.dumps(SPEC_ANIM).replace('"value": 150', '"value": -Infinity')
    with pytest.raises(AnimError, match=r"tracks\.lower\.rotation\[2\]\.value: .*-Infinity"):
        load_anim(write(tmp_path, "anim.json", anim))
    with pytest.raises(RigError, match=r"parts\[0\]\.outline\[1\]\[0\]: expected a finite"):
        parse_rig(rig_with(lambda d: d["parts"][0]["outline"][1].__setitem__(0, float("inf"))))


def test_duplicate_json_keys_are_refused(tmp_path):
    text = json.dumps(SPEC_RIG).replace('"length": 100}', '"length": 100, "length": 1}', 1)
    (err,) = check_rig(write(tmp_path, "rig.json", text))
    assert err.path == "bones[0]" and 'key "length" is given more than once' in str(err)


def test_check_rig_reports_every_problem(tmp_path):
    def break_it(d):
        d["bones"][0]["x"] = "abc"
        d["bones"][1]["colour"] = "red"
        d["parts"][0].pop("outline")
        d["settings"]["parameterization"] = "arc"

    errors = check_rig(write(tmp_path, "rig.json", rig_with(break_it)))
    assert all(isinstance(e, RigError) for e in errors)
    assert [str(e).split(": ", 1)[1] for e in errors] == [
        'bones[0].x: expected a number, got "abc"',
        'bones[1]: unknown field "colour"',
        'parts[0]: missing required field "outline"',
        'settings.parameterization: expected "chord", "centripetal" or "uniform", got "arc"',
    ]


def test_check_rig_reports_every_semantic_problem(tmp_path):
    def break_it(d):
        d["parts"][0]["weights"][7] = {"upper": 0.5}
        d["parts"][0]["weights"][8] = {"upper": 0.75, "elbow": 0.25}
        d["poses"]["bend90"]["lowr"] = {"rotation": 1}
        d["cluster_samples"][0]["part"] = "leg"

    paths = [e.path for e in check_rig(write(tmp_path, "rig.json", rig_with(break_it)))]
    assert paths == [
        "parts[0].weights[7]",
        "parts[0].weights[8].elbow",
        "poses.bend90.lowr",
        "cluster_samples[0].part",
    ]


# --- Header


@pytest.mark.parametrize(
    ("data", "path", "message"),
    [
        ([1, 2], "", "expected a JSON object (a ccm-rig file), got an array of 2 items"),
        ({"version": 1}, "format", 'missing required field, expected "ccm-rig"'),
        (
            {"format": "ccm-anim", "version": 1},
            "format",
            'expected "ccm-rig", got "ccm-anim" (this is an animation file)',
        ),
        ({"format": "rig", "version": 1}, "format", 'expected "ccm-rig", got "rig"'),
        ({"format": "ccm-rig"}, "version", "missing required field, expected 1"),
        ({"format": "ccm-rig", "version": 2}, "version", "expected 1, got 2"),
        ({"format": "ccm-rig", "version": "1"}, "version", 'expected 1, got "1"'),
        ({"format": "ccm-rig", "version": True}, "version", "expected 1, got true"),
    ],
)
def test_header(data, path, message):
    with pytest.raises(RigError) as info:
        parse_rig(data, file="rig.json")
    assert info.value.path == path
    assert str(info.value) == ": ".join(p for p in ("rig.json", path, message) if p)


def test_check_file_tells_the_formats_apart(tmp_path):
    rig_err = check_file(write(tmp_path, "r.json", rig_with(lambda d: d.update(fps=1))))
    assert [type(e) for e in rig_err] == [RigError] and "unknown field" in str(rig_err[0])
    anim_err = check_file(write(tmp_path, "a.json", anim_with(lambda d: d.update(fps=-1))))
    assert [type(e) for e in anim_err] == [AnimError] and anim_err[0].path == "fps"
    (err,) = check_file(write(tmp_path, "x.json", {"format": "ccm-scene"}))
    assert str(err).endswith('format: expected "ccm-rig" or "ccm-anim", got "ccm-scene"')
    (err,) = check_file(write(tmp_path, "y.json", "3"))
    assert "expected a JSON object" in str(err)


# --- Shape (the pydantic pass)


def test_unknown_fields_are_refused():
    bad_rig(lambda d: d["parts"][0].update(colour="red"), "parts[0]", 'unknown field "colour"')
    with pytest.raises(RigError, match=r'^<rig>: unknown field "bone"$'):
        parse_rig(rig_with(lambda d: d.update(bone=[])))
    bad_rig(lambda d: d["settings"].update(tensoin=0), "settings", 'unknown field "tensoin"')
    bad_rig(
        lambda d: d["poses"]["bend90"]["lower"].update(rotate=1),
        "poses.bend90.lower",
        'unknown field "rotate"',
    )
    with pytest.raises(AnimError, match=r'tracks\.lower: unknown field "rotations"'):
        parse_anim(anim_with(lambda d: d["tracks"]["lower"].update(rotations=[])))


def test_missing_required_fields():
    bad_rig(lambda d: d["parts"][0].pop("outline"), "parts[0]", 'missing required field "outline"')
    bad_rig(lambda d: d["bones"][1].pop("name"), "bones[1]", 'missing required field "name"')
    with pytest.raises(AnimError, match=r'^<anim>: missing required field "fps"$'):
        parse_anim(anim_with(lambda d: d.pop("fps")))


@pytest.mark.parametrize(
    ("value", "got"),
    [("abc", '"abc"'), (True, "true"), (None, "null"), ([1], "an array of 1 item"),
     ({}, "an object")],
)  # fmt: skip
def test_numbers_are_strict(value, got):
    bad_rig(lambda d: d["bones"][0].update(x=value), "bones[0].x", f"expected a number, got {got}")


def test_pairs_and_integers():
    bad_rig(
        lambda d: d["bones"][0].update(scale=[1]),
        "bones[0].scale",
        "expected an array of 2 numbers, got an array of 1 item",
    )
    bad_rig(
        lambda d: d["parts"][0]["outline"].__setitem__(3, [1, 2, 3]),
        "parts[0].outline[3]",
        "expected an array of 2 numbers",
    )
    bad_rig(
        lambda d: d["parts"][0]["outline"].__setitem__(3, [1, "2"]),
        "parts[0].outline[3][1]",
        'expected a number, got "2"',
    )
    bad_rig(
        lambda d: d["parts"][0]["clusters"][0].update(vertices=[2, 7.0]),
        "parts[0].clusters[0].vertices[1]",
        "expected an integer, got 7",
    )
    bad_rig(
        lambda d: d["parts"][0]["clusters"][0].update(vertices=[True]),
        "parts[0].clusters[0].vertices[0]",
        "expected an integer, got true",
    )
    bad_rig(lambda d: d.update(name=5), "name", "expected a string, got 5")
    bad_rig(
        lambda d: d["settings"].update(detail="true"),
        "settings.detail",
        'expected true or false, got "true"',
    )


def test_ranges():
    bad_rig(
        lambda d: d["bones"][1].update(length=-1),
        "bones[1].length",
        "expected a number >= 0, got -1",
    )
    bad_rig(
        lambda d: d["settings"].update(tension=1.5),
        "settings.tension",
        "expected a number <= 1, got 1.5",
    )
    bad_rig(
        lambda d: d["settings"].update(rbf_width=0),
        "settings.rbf_width",
        "expected a number > 0",
    )
    bad_rig(
        lambda d: d["settings"].update(rbf_regularization=-0.1),
        "settings.rbf_regularization",
        "expected a number >= 0",
    )
    bad_rig(
        lambda d: d["parts"][0]["weights"][3].update(lower=-0.25),
        "parts[0].weights[3].lower",
        "expected a number >= 0, got -0.25",
    )
    bad_rig(lambda d: d.update(bones=[]), "bones", "expected an array of at least 1 item, got 0")
    bad_rig(
        lambda d: d["parts"][0].update(outline=[[0, 0], [1, 1]], weights=[{"upper": 1}] * 2),
        "parts[0].outline",
        "expected an array of at least 3 items, got 2",
    )
    bad_rig(
        lambda d: d["parts"][0]["clusters"][0].update(vertices=[]),
        "parts[0].clusters[0].vertices",
        "at least 1 item",
    )
    bad_rig(lambda d: d["bones"][0].update(name=""), "bones[0].name", "non-empty string")


def test_anim_shape():
    def bad(change, path, message):
        with pytest.raises(AnimError) as info:
            parse_anim(anim_with(change), file="anim.json")
        assert str(info.value) == f"anim.json: {path}: {message}"

    bad(lambda d: d.update(fps=0), "fps", "expected a number > 0, got 0")
    bad(lambda d: d.update(duration=-1), "duration", "expected a number >= 0, got -1")
    bad(
        lambda d: d["tracks"]["lower"]["rotation"][1].update(value=[1, 2]),
        "tracks.lower.rotation[1].value",
        "expected a number, got an array of 2 items",
    )
    bad(
        lambda d: d["tracks"]["lower"].update(translation=[{"t": 0, "value": 5}]),
        "tracks.lower.translation[0].value",
        "expected an array of 2 numbers, got 5",
    )
    bad(
        lambda d: d["tracks"]["lower"].update(scale=[]),
        "tracks.lower.scale",
        "expected an array of at least 1 item, got 0",
    )


@pytest.mark.parametrize(
    ("curve", "message"),
    [
        ("cubic", 'expected "linear", "step" or a Bézier easing [x1, y1, x2, y2], got "cubic"'),
        ([0.1, 0.2, 0.3], "got an array of 3 items"),
        ([0.1, "a", 0.3, 1], 'item 1 is "a", not a number'),
        ([1.5, 0, 0.5, 1], "Bézier x1 must be in [0, 1], got 1.5"),
        ([0.5, 0, -0.1, 1], "Bézier x2 must be in [0, 1], got -0.1"),
        (7, "got 7"),
    ],
)
def test_curve_gives_one_message(curve, message):
    data = anim_with(lambda d: d["tracks"]["lower"]["rotation"][1].update(curve=curve))
    errors = formats.load._anim(data, "anim.json", None)[1]
    assert len(errors) == 1  # not one per branch of the union
    assert errors[0].path == "tracks.lower.rotation[1].curve"
    assert message in str(errors[0])


def test_bezier_y_may_leave_unit_range():
    data = anim_with(lambda d: d["tracks"]["lower"]["rotation"][1].update(curve=[0.3, -1, 0.7, 2]))
    assert parse_anim(data).tracks["lower"].rotation[1].curve == (0.3, -1.0, 0.7, 2.0)


# --- Semantics


def test_weights_sum_to_one():
    bad_rig(
        lambda d: d["parts"][0]["weights"][7].update(upper=0.3),
        "parts[0].weights[7]",
        "weights sum to 0.8, expected 1",
    )
    bad_rig(
        lambda d: d["parts"][0]["weights"].__setitem__(0, {}),
        "parts[0].weights[0]",
        "weights sum to 0, expected 1",
    )
    # Within WEIGHT_SUM passes; the values are kept as written.
    rig = parse_rig(rig_with(lambda d: d["parts"][0]["weights"][0].update(upper=1 + 5e-7)))
    assert rig.parts[0].weights[0]["upper"] == 1 + 5e-7
    bad_rig(
        lambda d: d["parts"][0]["weights"][0].update(upper=1 + 2e-6),
        "parts[0].weights[0]",
        "weights sum to 1.000002, expected 1",
    )


def test_weights_name_known_bones_and_match_the_outline():
    bad_rig(
        lambda d: d["parts"][0]["weights"][3].update(lower=0.5, lowerr=0.25),
        "parts[0].weights[3].lowerr",
        'unknown bone "lowerr" (did you mean "lower"?)',
    )
    bad_rig(
        lambda d: d["parts"][0]["weights"].pop(),
        "parts[0].weights",
        "expected 10 weight maps, one per outline vertex, got 9",
    )
    bad_rig(
        lambda d: d["parts"][0].update(interior=[[100, 0]]),
        "parts[0].interior_weights",
        "expected 1 weight map, one per interior vertex, got 0",
    )


def test_bone_names_unique_and_parents_known():
    bad_rig(
        lambda d: d["bones"].append({"name": "lower"}),
        "bones[2].name",
        'duplicate bone name "lower" (also bones[1])',
    )
    bad_rig(
        lambda d: d["bones"][1].update(parent="uper"),
        "bones[1].parent",
        'unknown bone "uper" (did you mean "upper"?)',
    )


def test_bones_may_be_listed_in_any_order():
    rig = parse_rig(rig_with(lambda d: d["bones"].reverse()))
    assert [b.name for b in rig.bones] == ["lower", "upper"]


def test_cycles_name_their_bones():
    bad_rig(
        lambda d: d["bones"][0].update(parent="lower"),
        "bones[0].parent",
        "parents form a cycle: upper -> lower -> upper",
    )
    bad_rig(
        lambda d: d["bones"][0].update(parent="upper"),
        "bones[0].parent",
        "parents form a cycle: upper -> upper",
    )

    def longer(d):
        d["bones"] += [
            {"name": "a", "parent": "c"},
            {"name": "b", "parent": "a"},
            {"name": "c", "parent": "b"},
            {"name": "tail", "parent": "c"},
        ]

    errors = formats.load._rig(rig_with(longer), "rig.json")[1]
    assert [str(e) for e in errors] == [
        "rig.json: bones[2].parent: parents form a cycle: a -> c -> b -> a"
    ]


def test_part_and_cluster_names_unique():
    bad_rig(
        lambda d: d["parts"].append(copy.deepcopy(d["parts"][0])),
        "parts[1].name",
        'duplicate part name "arm" (also parts[0])',
    )
    bad_rig(
        lambda d: d["parts"][0]["clusters"].append({"name": "elbow", "vertices": [0]}),
        "parts[0].clusters[1].name",
        'duplicate cluster name "elbow"',
    )


def test_cluster_vertices_in_range_and_unique():
    bad_rig(
        lambda d: d["parts"][0]["clusters"][0].update(vertices=[2, 10]),
        "parts[0].clusters[0].vertices[1]",
        "vertex index 10 is out of range: the part has 10 outline vertices (0 to 9)",
    )
    bad_rig(
        lambda d: d["parts"][0]["clusters"][0].update(vertices=[2, 7, 2]),
        "parts[0].clusters[0].vertices[2]",
        "vertex 2 is listed twice",
    )
    # Clusters index outline vertices only, even when the part has interior ones.
    bad_rig(
        lambda d: (
            d["parts"][0].update(interior=[[100, 0]], interior_weights=[{"upper": 1}]),
            d["parts"][0]["clusters"][0].update(vertices=[10]),
        ),
        "parts[0].clusters[0].vertices[0]",
        "out of range",
    )


def test_triangles_in_range():
    def mesh(d, triangle):
        d["parts"][0].update(
            interior=[[100, 0]], interior_weights=[{"upper": 1}], triangles=[[0, 1, 10], triangle]
        )

    bad_rig(
        lambda d: mesh(d, [0, 11, 1]),
        "parts[0].triangles[1][1]",
        "vertex index 11 is out of range: the part has 11 outline and interior vertices",
    )
    bad_rig(lambda d: mesh(d, [0, -1, 1]), "parts[0].triangles[1][1]", "expected a number >= 0")
    bad_rig(lambda d: mesh(d, [0, 1]), "parts[0].triangles[1]", "")


def test_pose_channels_name_known_bones():
    bad_rig(
        lambda d: d["poses"]["bend90"].update(lowr={"rotation": 5}),
        "poses.bend90.lowr",
        'unknown bone "lowr"',
    )
    bad_rig(
        lambda d: d["poses"]["bend90"]["lower"].update(translation=[1, 2, 3]),
        "poses.bend90.lower.translation",
        "expected an array of 2 numbers",
    )


def test_sample_pose_scale_must_be_positive():
    bad_rig(
        lambda d: d["poses"]["bend90"]["lower"].update(scale=[1, 0]),
        "poses.bend90.lower.scale",
        "expected scales > 0 in a sample pose",
    )
    # A pose no sample uses is not in pose space.
    rig = parse_rig(rig_with(lambda d: d["poses"].update(flat={"lower": {"scale": [0, 1]}})))
    assert rig.poses["flat"]["lower"].scale == (0, 1)


def test_samples_name_known_poses_and_parts():
    bad_rig(
        lambda d: d["cluster_samples"][0].update(pose="bend45"),
        "cluster_samples[0].pose",
        'unknown pose "bend45"',
    )
    bad_rig(
        lambda d: d["psd_shapes"][0].update(part="leg"),
        "psd_shapes[0].part",
        'unknown part "leg"',
    )


def test_sample_vertex_keys():
    bad_rig(
        lambda d: d["psd_shapes"][0]["positions"].update({"-1": [0, 0]}),
        "psd_shapes[0].positions['-1']",
        'expected a vertex index (digits, as in "7"), got "-1"',
    )
    bad_rig(
        lambda d: d["psd_shapes"][0]["positions"].update({"10": [0, 0]}),
        "psd_shapes[0].positions['10']",
        "vertex index 10 is out of range: the part has 10 outline vertices (0 to 9)",
    )
    bad_rig(
        lambda d: d["cluster_samples"][0]["positions"].update({"12": [0, 0]}),
        "cluster_samples[0].positions['12']",
        "out of range",
    )


def test_psd_shapes_may_name_interior_vertices():
    def mesh(d):
        d["parts"][0].update(interior=[[100, 0]], interior_weights=[{"upper": 1}])
        d["psd_shapes"][0]["positions"]["10"] = [95, 5]

    assert parse_rig(rig_with(mesh)).psd_shapes[0].vertex_positions[10] == (95, 5)


def test_cluster_sample_vertex_must_be_in_a_cluster():
    bad_rig(
        lambda d: d["cluster_samples"][0]["positions"].update({"3": [1, 1]}),
        "cluster_samples[0].positions['3']",
        'vertex 3 is in no cluster of part "arm"',
    )


def test_same_pose_part_vertex_twice():
    bad_rig(
        lambda d: d["cluster_samples"].append(
            {"pose": "bend90", "part": "arm", "positions": {"7": [0, 0]}}
        ),
        "cluster_samples[1].positions['7']",
        "is already given at cluster_samples[0].positions['7']",
    )
    bad_rig(
        lambda d: d["psd_shapes"].append(
            {"pose": "bend90", "part": "arm", "positions": {"03": [0, 0]}}
        ),
        "psd_shapes[1].positions['03']",
        'vertex 3 of part "arm" in pose "bend90" is already given',
    )
    # The same vertex in a cluster sample and a PSD shape is fine (they are two methods).
    assert parse_rig(SPEC_RIG).psd_shapes[0].vertex_positions[2] == (92, 18)


def test_key_times_increase_strictly():
    with pytest.raises(AnimError, match=r"tracks\.lower\.rotation\[2\]\.t: .*1 follows 1"):
        parse_anim(anim_with(lambda d: d["tracks"]["lower"]["rotation"][2].update(t=1)))
    with pytest.raises(AnimError, match=r"tracks\.lower\.rotation\[1\]\.t"):
        parse_anim(anim_with(lambda d: d["tracks"]["lower"]["rotation"][1].update(t=-1)))


def test_tracks_name_rig_bones(tmp_path):
    rig = parse_rig(SPEC_RIG)
    data = anim_with(lambda d: d["tracks"].update(lowr={"rotation": [{"t": 0, "value": 1}]}))
    anim = parse_anim(data)  # without a rig the names are not checked
    (err,) = check_anim_against_rig(anim, rig, file="anim.json")
    assert str(err) == 'anim.json: tracks.lowr: unknown bone "lowr" (did you mean "lower"?)'
    with pytest.raises(AnimError, match=r"^anim\.json: tracks\.lowr: unknown bone"):
        parse_anim(data, file="anim.json", rig=rig)
    path = write(tmp_path, "anim.json", data)
    with pytest.raises(AnimError, match=r"tracks\.lowr"):
        load_anim(path, rig)
    assert [e.path for e in check_anim(path, rig)] == ["tracks.lowr"]
    assert check_anim(path) == []


# --- Schema


@pytest.mark.parametrize(
    ("schema", "shipped"),
    [(rig_schema, formats.RIG_SCHEMA_FILE), (anim_schema, formats.ANIM_SCHEMA_FILE)],
)
def test_shipped_schema_is_current(schema, shipped):
    expected = formats.schema_text(schema())
    assert shipped.read_text(encoding="utf-8") == expected, (
        f"{shipped.name} is stale: run `python -m ccm_cli.formats`"
    )


def test_schema_documents_the_format():
    schema = rig_schema()
    assert schema["title"] == "ccm rig" and schema["additionalProperties"] is False
    assert set(schema["required"]) == {"format", "version", "bones", "parts"}
    bone = schema["$defs"]["Bone"]
    assert bone["additionalProperties"] is False and bone["description"]
    assert all("description" in p for p in bone["properties"].values())
    assert anim_schema()["properties"]["fps"]["exclusiveMinimum"] == 0


def test_a_vertex_key_of_thousands_of_digits_is_out_of_range_in_one_short_line():
    # Python refuses to turn a string of over 4,300 digits into an int.
    key = "7" * 5000

    def change(d):
        d["cluster_samples"][0]["positions"][key] = [0, 0]

    shown = "7" * 40 + "...(5000 characters)"
    err = bad_rig(change, f"cluster_samples[0].positions['{shown}']", "out of range")
    assert len(str(err)) < 200


def test_leading_zeros_in_a_vertex_key_name_the_same_vertex():
    def change(d):
        d["psd_shapes"][0]["positions"]["0" * 40 + "3"] = [97, 25]

    path = "psd_shapes[0].positions['" + "0" * 40 + "3']"
    bad_rig(change, path, 'vertex 3 of part "arm" in pose "bend90" is already given')


def test_importing_formats_loads_neither_the_engine_nor_matplotlib():
    # Validation runs in CI and in importers: it needs pydantic, not the deformers.
    code = (
        "import sys, ccm_cli.formats\n"
        "heavy = ('matplotlib', 'shapely', 'ccm_cli.methods', 'ccm_cli.pipeline',"
        " 'ccm_cli.model')\n"
        "print(sorted(m for m in sys.modules if m.startswith(heavy)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
