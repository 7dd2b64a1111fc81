"""Method specs (SPEC §5): a setting's type, choices, range and default are
written once, in `formats.Settings`; the command line and a rig file both
validate through it."""

from __future__ import annotations

import copy
import json
import typing

import annotated_types
import pytest
from test_formats import SPEC_RIG

from ccm_cli import formats, splines
from ccm_cli.errors import RigError, UsageError
from ccm_cli.formats import Rig, Settings
from ccm_cli.methods import REGISTRY
from ccm_cli.methods.specs import expected_value, parse_spec


def _method_for(key: str) -> str:
    return next(name for name, cls in sorted(REGISTRY.items()) if key in cls.settings_keys)


def _rig_with(**settings) -> dict:
    rig = copy.deepcopy(SPEC_RIG)
    rig["settings"] = settings
    return rig


def test_every_setting_belongs_to_a_method_and_every_method_setting_is_in_the_model():
    taken = set().union(*(cls.settings_keys for cls in REGISTRY.values()))
    assert taken == set(Settings.model_fields)


def test_every_parameterization_has_a_spline_alpha():
    choices = typing.get_args(Settings.model_fields["parameterization"].annotation)
    assert set(choices) == set(splines.ALPHA)


@pytest.fixture
def narrower_tension():
    """`Settings.tension` with its upper bound lowered from 1 to 0.5, in the
    model alone; restored afterwards."""
    field = Settings.model_fields["tension"]
    saved = field.metadata

    def rebuild():
        Settings.model_rebuild(force=True)
        Rig.model_rebuild(force=True)

    field.metadata = [
        annotated_types.Le(0.5) if isinstance(m, annotated_types.Le) else m for m in saved
    ]
    rebuild()
    try:
        yield
    finally:
        field.metadata = saved
        rebuild()


def test_the_tension_range_is_the_models_for_the_command_line_and_the_rig_file(
    narrower_tension,
):
    with pytest.raises(UsageError) as info:
        parse_spec("ccm:tension=0.75")
    assert str(info.value) == (
        "method spec 'ccm:tension=0.75': tension='0.75': expected a tension in [-1, 0.5]"
    )
    with pytest.raises(RigError) as info:
        formats.parse_rig(_rig_with(tension=0.75), file="rig.json")
    assert str(info.value) == "rig.json: settings.tension: expected a number <= 0.5, got 0.75"
    assert parse_spec("ccm:tension=0.5").overrides == {"tension": 0.5}


def test_the_model_is_restored_after_narrowing():
    assert parse_spec("ccm:tension=0.75").overrides == {"tension": 0.75}
    assert formats.parse_rig(_rig_with(tension=0.75)).settings.tension == 0.75


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("ccm:tension=2", "tension='2': expected a tension in [-1, 1]"),
        ("ccm:tension=soft", "tension='soft': expected a tension in [-1, 1]"),
        ("ccm:tension=nan", "tension='nan': expected a finite number"),
        ("ccm:detail=yes", "detail='yes': expected true or false"),
        (
            "ccm:parameterization=arc",
            "parameterization='arc': expected chord, centripetal or uniform",
        ),
        ("ccm:free_parameter=true", "free_parameter='true': expected bind or lbs"),
        ("psd:rbf_width=0", "rbf_width='0': expected a width > 0 or null"),
        ("psd:rbf_regularization=-1", "rbf_regularization='-1': expected a regularization >= 0"),
    ],
)
def test_a_refused_setting_says_what_the_model_accepts(spec, message):
    with pytest.raises(UsageError) as info:
        parse_spec(spec)
    assert str(info.value) == f"method spec {spec!r}: {message}"


def test_expected_value_follows_each_field():
    words = {key: expected_value(field) for key, field in Settings.model_fields.items()}
    assert words == {
        "tension": "a tension in [-1, 1]",
        "parameterization": "chord, centripetal or uniform",
        "free_parameter": "bind or lbs",
        "pose_space": "per_cluster or global",
        "interpolation": "gaussian or linear",
        "detail": "true or false",
        "rbf_width": "a width > 0 or null",
        "rbf_regularization": "a regularization >= 0",
    }


CANDIDATES = [-2, -1, -0.5, 0, 1e-9, 0.5, 1, 3, True, False, None]
CANDIDATES += ["chord", "centripetal", "uniform", "bind", "lbs", "arc"]
CANDIDATES += ["per_cluster", "global", "gaussian", "linear"]


@pytest.mark.parametrize("key", list(Settings.model_fields))
def test_the_command_line_accepts_what_a_rig_file_accepts(key):
    """Every candidate value, written in JSON and on the command line, is
    accepted by both or by neither, and gives the same setting."""
    for value in CANDIDATES:
        text = value if isinstance(value, str) else json.dumps(value)
        try:
            in_file = getattr(formats.parse_rig(_rig_with(**{key: value})).settings, key)
        except RigError:
            in_file = "refused"
        try:
            on_line = parse_spec(f"{_method_for(key)}:{key}={text}").overrides[key]
        except UsageError:
            on_line = "refused"
        assert on_line == in_file and type(on_line) is type(in_file), (key, value)


def test_defaults_come_from_the_model():
    rig = formats.parse_rig(_rig_with())
    assert rig.settings.model_dump() == {
        key: field.default for key, field in Settings.model_fields.items()
    }
