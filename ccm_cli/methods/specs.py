"""Method specs on the command line (README, "Method specs"):
``ccm:tension=0.5:detail=false`` parsed into a method, the settings it
overrides and the folder it writes.

A setting's type, choices, range and default live in one place, the rig
format's `formats.Settings` model. An override is read from its text
(``true``/``false``, ``null``, a number, else the word itself) and validated
by that model, so the command line accepts exactly what a rig file accepts; a
refusal says what the field accepts, in words taken from its constraints:
``method spec 'ccm:tension=2': tension='2': expected a tension in [-1, 1]``.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass
from typing import Annotated, Literal

import annotated_types
from pydantic import ValidationError
from pydantic.fields import FieldInfo

from ccm_cli.errors import UsageError
from ccm_cli.formats import Settings
from ccm_cli.formats.models import Noun, num
from ccm_cli.methods import REGISTRY, Method
from ccm_cli.model import RigData


@dataclass(frozen=True)
class MethodSpec:
    """``ccm:tension=0.5`` parsed: the method, its overrides and output label."""

    text: str
    name: str
    overrides: dict

    @property
    def label(self) -> str:
        return self.text.replace(":", "_").replace("=", "-")

    def settings(self, rig: RigData) -> dict:
        return {**rig.settings, **self.overrides}

    def build(self, rig: RigData) -> Method:
        return REGISTRY[self.name](rig, self.settings(rig))


def parse_spec(text: str) -> MethodSpec:
    """Parse one method spec (README, "Method specs"); `UsageError` when it makes no sense."""
    name, *items = text.strip().split(":")
    if name not in REGISTRY:
        raise UsageError(
            f"method spec {text!r}: unknown method {name!r}; expected one of "
            + ", ".join(sorted(REGISTRY))
        )
    applies = REGISTRY[name].settings_keys
    fields = Settings.model_fields
    overrides = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq:
            raise UsageError(f"method spec {text!r}: expected setting=value, got {item!r}")
        if key not in fields:
            raise UsageError(
                f"method spec {text!r}: unknown setting {key!r}; expected one of "
                + ", ".join(fields)
            )
        if key not in applies:
            raise UsageError(
                f"method spec {text!r}: setting {key!r} does not apply to {name}"
                + (f"; it takes {', '.join(applies)}" if applies else "; it takes no settings")
            )
        if key in overrides:
            raise UsageError(f"method spec {text!r}: setting {key!r} given twice")
        overrides[key] = _setting_value(text, key, value)
    return MethodSpec(text.strip(), name, overrides)


def parse_specs(texts) -> list[MethodSpec]:
    """Parse several specs, refusing two with the same label."""
    specs, labels = [], {}
    for text in texts:
        spec = parse_spec(text)
        if spec.label in labels:
            raise UsageError(
                f"method specs {labels[spec.label]!r} and {spec.text!r} both write "
                f"folder {spec.label!r}; expected distinct specs"
            )
        labels[spec.label] = spec.text
        specs.append(spec)
    if not specs:
        raise UsageError("expected at least one method spec")
    return specs


# -- settings from text ---------------------------------------------------------


def _from_text(value: str):
    """The JSON value a setting's text stands for: ``true``/``false``, ``null``
    (or ``none``), a number, else the text itself (a choice such as ``chord``)."""
    if value in ("true", "false"):
        return value == "true"
    if value in ("null", "none"):
        return None
    try:
        return float(value)
    except ValueError:
        return value


def _setting_value(text: str, key: str, value: str):
    """The value of setting ``key`` given as ``value`` in spec ``text``,
    validated by the `Settings` model."""
    try:
        return getattr(Settings.model_validate({key: _from_text(value)}), key)
    except ValidationError as exc:
        if any(e["type"] == "finite_number" for e in exc.errors()):
            expected = "a finite number"  # nan, inf: no range makes them one
        else:
            expected = expected_value(Settings.model_fields[key])
        raise UsageError(f"method spec {text!r}: {key}={value!r}: expected {expected}") from None


_BOUNDS = (
    (annotated_types.Ge, "ge", ">="),
    (annotated_types.Gt, "gt", ">"),
    (annotated_types.Le, "le", "<="),
    (annotated_types.Lt, "lt", "<"),
)


def expected_value(field: FieldInfo) -> str:
    """What a settings field accepts, in words: ``a tension in [-1, 1]``,
    ``true or false``, ``chord, centripetal or uniform``, ``a width > 0 or null``.

    Read from the field's annotation and constraints (and its `Noun`), so the
    words follow the model.
    """
    annotation, nullable = field.annotation, False
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        nullable = len(members) < len(typing.get_args(annotation))
        (annotation,) = members
    if typing.get_origin(annotation) is Annotated:
        annotation = typing.get_args(annotation)[0]
    if typing.get_origin(annotation) is Literal:
        *rest, last = map(str, typing.get_args(annotation))
        words = f"{', '.join(rest)} or {last}" if rest else last
    elif annotation is bool:
        words = "true or false"
    else:
        noun = next((m.text for m in field.metadata if isinstance(m, Noun)), "a number")
        bounds = {
            key: (op, getattr(m, key))
            for kind, key, op in _BOUNDS
            for m in field.metadata
            if isinstance(m, kind)
        }
        low = bounds.get("ge") or bounds.get("gt")
        high = bounds.get("le") or bounds.get("lt")
        if low and high:
            left = "[" if "ge" in bounds else "("
            right = "]" if "le" in bounds else ")"
            words = f"{noun} in {left}{num(low[1])}, {num(high[1])}{right}"
        elif low or high:
            op, bound = low or high
            words = f"{noun} {op} {num(bound)}"
        else:
            words = noun
    return words + (" or null" if nullable else "")
