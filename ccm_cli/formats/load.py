"""Reading rig and animation files (the README's Formats): strict JSON, limits, and every
finding worded with the file and a JSON path.

Validation happens here, once, at the boundary; the engine trusts what the
models hold. It runs in three passes, each reporting every problem it finds
with the file and a JSON path (``rig.json: parts[0].weights[7]: weights sum to
0.8, expected 1``): the header (a JSON object with the right ``format`` and
``version``, so that a wrong kind of file gives one clear line, not a page),
the shape of the data (the pydantic models of `models`: types, unknown fields,
ranges), and the semantics (`semantics`: names that must resolve, weights that
must sum to 1, a forest of bones, indices in range). A pass runs only when the
one before it found nothing, since its findings would be noise otherwise.
Before the models are built, the size limits of `ccm_cli.limits` are checked,
so an absurd file is refused in one line rather than in minutes.

JSON is read strictly: UTF-8 only, a key given twice in an object is an error
(Python's json keeps the last silently), and nesting too deep for the parser is
refused in words.
"""

from __future__ import annotations

import codecs
import json
import math
import os
import sys
from typing import Any

from pydantic import BaseModel, ValidationError

from ccm_cli import files, limits
from ccm_cli.errors import AnimError, InputError, RigError, json_path
from ccm_cli.formats.models import (
    ANIM_FORMAT,
    OWN_ERROR,
    RIG_FORMAT,
    VERSION,
    Animation,
    Problem,
    Rig,
    describe,
    num,
    plural,
)
from ccm_cli.formats.semantics import anim_semantics, check_anim_against_rig, rig_semantics

# ---------------------------------------------------------------------------
# Reading JSON.


class _JsonObject(dict):
    """A parsed JSON object that remembers keys given more than once (json keeps
    the last silently, and a typo'd duplicate must not pass). Objects without
    duplicates stay plain dicts."""

    duplicates: list[str]


def _object_pairs(pairs: list[tuple[str, Any]]) -> dict:
    obj = dict(pairs)
    if len(obj) == len(pairs):
        return obj
    obj = _JsonObject(pairs)
    obj.duplicates = []
    seen: set[str] = set()
    for key, _ in pairs:
        if key in seen and key not in obj.duplicates:
            obj.duplicates.append(key)
        seen.add(key)
    return obj


def _scan(data: Any) -> float | int | None:
    """The largest absolute value of a number in `data`, or None when `data`
    holds anything but what `json.loads` makes of a file without duplicate
    keys (plain dicts and lists, strings, numbers, booleans, null).

    One fast walk that lets the exact walks, `_duplicate_keys` and
    `_magnitude_problems`, run only when they have something to find: a
    duplicate key makes a `_JsonObject`, and a number over the limit (NaN
    counts as infinite) raises the peak over it.
    """
    if type(data) is not dict:
        return None
    peak: float = 0.0
    stack = [data]
    while stack:
        value = stack.pop()
        for item in value.values() if type(value) is dict else value:
            kind = type(item)
            if kind is float or kind is int:
                if not -peak <= item <= peak:
                    peak = abs(item) if item == item else math.inf
            elif kind is dict or kind is list:
                stack.append(item)
            elif not (kind is str or kind is bool or item is None):
                return None
    return peak


def _duplicate_keys(value: Any, loc: tuple = ()) -> list[Problem]:
    found: list[Problem] = []
    stack = [(value, loc)]
    while stack:
        value, loc = stack.pop()
        if isinstance(value, dict):
            for key in getattr(value, "duplicates", ()):
                found.append((loc, f"key {describe(key)} is given more than once"))
            stack.extend((v, (*loc, k)) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((v, (*loc, i)) for i, v in reversed(list(enumerate(value))))
    return found


def _file_name(path) -> str:
    return os.fsdecode(path) if isinstance(path, str | bytes | os.PathLike) else str(path)


def _read_json(path, error: type[InputError]) -> tuple[Any, list[InputError]]:
    """Parse a JSON file; on failure return ``(None, [the error])``."""
    file = _file_name(path)
    max_bytes = int(limits.FILE_MB.value() * 1e6)
    try:
        # A regular file only, its size checked before a byte is read: a FIFO
        # or a device would hang a render-farm job or fill its memory.
        raw = files.read_regular(path, limit=max_bytes, error=error, advice=limits.FILE_MB.advice)
    except InputError as exc:
        return None, [exc]
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8) :]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        where = f"line {line} column {column}"
        message = f"not valid UTF-8 (byte 0x{raw[exc.start]:02x}); JSON files must be UTF-8"
        return None, [error(message, file=file, path=where)]
    try:
        return json.loads(text, object_pairs_hook=_object_pairs), []
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno} column {exc.colno}"
        return None, [error(f"invalid JSON: {exc.msg}", file=file, path=where)]
    except RecursionError:
        message = (
            "invalid JSON: arrays or objects nested too deeply (ccm reads a few hundred levels)"
        )
        return None, [error(message, file=file)]
    except ValueError:  # an integer too long for Python to convert
        digits = sys.get_int_max_str_digits()
        return None, [error(f"invalid JSON: an integer of more than {digits} digits", file=file)]


# ---------------------------------------------------------------------------
# Pass 1: the header.


def _header(data: Any, fmt: str) -> list[Problem]:
    if not isinstance(data, dict):
        return [((), f"expected a JSON object (a {fmt} file), got {describe(data)}")]
    if "format" not in data:
        return [(("format",), f'missing required field, expected "{fmt}"')]
    if data["format"] != fmt:
        kinds = {RIG_FORMAT: "a rig", ANIM_FORMAT: "an animation"}
        # The value may be any JSON, an unhashable array or object among them.
        other = kinds.get(data["format"]) if isinstance(data["format"], str) else None
        hint = f" (this is {other} file)" if other else ""
        return [(("format",), f'expected "{fmt}", got {describe(data["format"])}{hint}')]
    version = data.get("version")
    if "version" not in data:
        return [(("version",), f"missing required field, expected {VERSION}")]
    if isinstance(version, bool) or not isinstance(version, int) or version != VERSION:
        return [(("version",), f"expected {VERSION}, got {describe(version)}")]
    return []


# ---------------------------------------------------------------------------
# Limits (`limits.py`): sizes before the models are built, magnitudes after.


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _limit_problems(data: dict, fmt: str) -> list[Problem]:
    found: list[Problem] = []
    if fmt == ANIM_FORMAT:
        fps, duration = data.get("fps"), data.get("duration")
        if not (_is_number(fps) and _is_number(duration)):
            return found  # pydantic will say what is wrong
        try:
            fps, duration = float(fps), float(duration)
        except OverflowError:  # an integer beyond float range: pydantic refuses it
            return found
        if not (math.isfinite(fps) and math.isfinite(duration) and fps > 0 and duration >= 0):
            return found
        product = duration * fps  # may overflow to inf
        count = math.floor(product + 0.5) + 1 if math.isfinite(product) else math.inf
        if limits.FRAMES.exceeded(count):
            shown = (
                f"{count} frames" if math.isfinite(count) else "more than 1e308 frames"
            ) + f" (duration {num(duration)} s at {num(fps)} fps)"
            found.append((("duration",), limits.FRAMES.message(count, shown=shown)))
        return found
    bones, parts, poses = data.get("bones"), data.get("parts"), data.get("poses")
    n_bones = len(bones) if isinstance(bones, list) else 0
    n_vertices = 0
    for part in parts if isinstance(parts, list) else ():
        if isinstance(part, dict):
            for key in ("outline", "interior"):
                if isinstance(part.get(key), list):
                    n_vertices += len(part[key])
    if limits.BONES.exceeded(n_bones):
        found.append((("bones",), limits.BONES.message(n_bones)))
    if limits.VERTICES.exceeded(n_vertices):
        found.append((("parts",), limits.VERTICES.message(n_vertices)))
    if not found and limits.WEIGHTS.exceeded(n_vertices * n_bones):
        entries = n_vertices * n_bones
        shown = f"{n_vertices} vertices × {n_bones} bones = {entries} weight entries"
        found.append((("parts",), limits.WEIGHTS.message(entries, shown=shown)))
    if isinstance(poses, dict) and limits.POSES.exceeded(len(poses)):
        found.append((("poses",), limits.POSES.message(len(poses))))
    return found


def _magnitude_problems(data: Any) -> list[Problem]:
    """Numbers larger in absolute value than `limits.MAGNITUDE`."""
    found: list[Problem] = []
    bound = limits.MAGNITUDE.value()
    stack = [(data, ())]
    while stack:
        value, loc = stack.pop()
        if isinstance(value, dict):
            stack.extend((v, (*loc, k)) for k, v in reversed(value.items()))
        elif isinstance(value, list | tuple):
            stack.extend((v, (*loc, i)) for i, v in reversed(list(enumerate(value))))
        elif _is_number(value) and not abs(value) <= bound:
            shown = f"a number of size {describe(abs(value))}"
            found.append((loc, limits.MAGNITUDE.message(value, shown=shown)))
    return found


# ---------------------------------------------------------------------------
# Pass 2: pydantic's findings, in words.


def _translate(err: dict) -> Problem:
    """One pydantic error as (location, message)."""
    loc, kind, got = tuple(err["loc"]), err["type"], err.get("input")
    ctx = err.get("ctx") or {}
    if "[key]" in loc:  # a dict key of the wrong type (Python input only)
        at = loc.index("[key]")
        return loc[: at - 1], f"invalid key {describe(loc[at - 1])}: expected a string"
    if kind == OWN_ERROR:
        return loc, ctx.get("message", err["msg"])
    if kind == "missing":
        return loc[:-1], f"missing required field {describe(str(loc[-1]))}"
    if kind == "extra_forbidden":
        return loc[:-1], f"unknown field {describe(str(loc[-1]))}"
    simple = {
        "float_type": "a number",
        "int_type": "an integer",
        "string_type": "a string",
        "bool_type": "true or false",
        "list_type": "an array",
        "tuple_type": "an array",
        "dict_type": "an object",
        "model_type": "an object",
        "model_attributes_type": "an object",
    }
    if kind == "float_type" and isinstance(got, int) and not isinstance(got, bool):
        return loc, f"expected a number, got {describe(got)}, which is out of range"
    if kind in simple:
        return loc, f"expected {simple[kind]}, got {describe(got)}"
    if kind == "finite_number":
        return loc, f"expected a finite number, got {describe(got)}"
    bounds = {
        "greater_than": (">", "gt"),
        "greater_than_equal": (">=", "ge"),
        "less_than": ("<", "lt"),
        "less_than_equal": ("<=", "le"),
    }
    if kind in bounds:
        op, key = bounds[kind]
        return loc, f"expected a number {op} {num(ctx[key])}, got {describe(got)}"
    if kind == "literal_error":
        expected = str(ctx.get("expected", "")).replace("'", '"')
        return loc, f"expected {expected}, got {describe(got)}"
    if kind == "too_short":
        n = plural(ctx["min_length"], "item")
        return loc, f"expected an array of at least {n}, got {ctx['actual_length']}"
    if kind == "too_long":
        n = plural(ctx["max_length"], "item")
        return loc, f"expected an array of at most {n}, got {ctx['actual_length']}"
    if kind == "string_too_short":
        return loc, "expected a non-empty string"
    return loc, err["msg"]


def _validate(model: type[BaseModel], data: dict) -> tuple[Any, list[Problem]]:
    try:
        return model.model_validate(data), []
    except ValidationError as exc:
        return None, [_translate(e) for e in exc.errors(include_url=False)]


# ---------------------------------------------------------------------------
# The API.


class Problems(list):
    """The problems found in a file, and ``skipped``: which deeper checks a
    problem kept from running (empty when every check ran), for `ccm validate`."""

    skipped: str = ""


def _errors(
    problems: list[Problem], error: type[InputError], file: str, skipped: str = ""
) -> Problems:
    found = Problems(error(message, file=file, path=json_path(loc)) for loc, message in problems)
    found.skipped = skipped if found else ""
    return found


def _check(data: Any, model, fmt: str, semantics, error, file: str):
    """All three passes over parsed data: ``(model or None, errors)``; the
    errors' ``skipped`` says which passes a problem kept from running."""
    problems = _header(data, fmt)
    if problems:
        return None, _errors(problems, error, file, "every check of the fields")
    # Counts before the models are built: a file of ten million vertices is
    # refused before pydantic spends minutes and gigabytes on it.
    problems = _limit_problems(data, fmt)
    if problems:
        return None, _errors(problems, error, file, "every check of the fields")
    # One quick walk tells whether the exact walks for duplicate keys and
    # magnitudes can find anything; on a large valid rig they cannot.
    peak = _scan(data)
    problems = _duplicate_keys(data) if peak is None else []
    value, shape = _validate(model, data)
    problems += shape
    if value is not None and not problems:
        if peak is None or not peak <= limits.MAGNITUDE.value():
            problems += _magnitude_problems(data)
    if value is not None and not problems:
        problems += semantics(value)
        return (None if problems else value), _errors(problems, error, file)
    across = "the checks across fields (names, weights, samples, key times)"
    return None, _errors(problems, error, file, across)


def _rig(data: Any, file: str) -> tuple[Rig | None, list[RigError]]:
    return _check(data, Rig, RIG_FORMAT, rig_semantics, RigError, file)


def _anim(data: Any, file: str, rig: Rig | None) -> tuple[Animation | None, list[AnimError]]:
    anim, errors = _check(data, Animation, ANIM_FORMAT, anim_semantics, AnimError, file)
    if anim is not None and rig is not None:
        errors = check_anim_against_rig(anim, rig, file=file)
        if errors:
            anim = None
    return anim, errors


def parse_rig(data: dict, *, file: str = "<rig>") -> Rig:
    """Validate an already-parsed rig; raise the first problem as a `RigError`."""
    rig, errors = _rig(data, file)
    if errors:
        raise errors[0]
    return rig


def parse_anim(data: dict, *, file: str = "<anim>", rig: Rig | None = None) -> Animation:
    """Validate an already-parsed animation (against `rig` if given); raise the
    first problem as an `AnimError`."""
    anim, errors = _anim(data, file, rig)
    if errors:
        raise errors[0]
    return anim


def load_rig(path) -> Rig:
    """Read and validate a rig file; raise the first problem as a `RigError`."""
    file = _file_name(path)
    data, errors = _read_json(path, RigError)
    rig = None
    if not errors:
        rig, errors = _rig(data, file)
    if errors:
        raise errors[0]
    return rig


def load_anim(path, rig: Rig | None = None) -> Animation:
    """Read and validate an animation file, checking its tracks against `rig`
    when given; raise the first problem as an `AnimError`."""
    file = _file_name(path)
    data, errors = _read_json(path, AnimError)
    if errors:
        raise errors[0]
    return parse_anim(data, file=file, rig=rig)


def check_rig(path) -> list[RigError]:
    """Every problem found in a rig file (empty when it is valid), for `ccm validate`."""
    data, errors = _read_json(path, RigError)
    if errors:
        return errors
    return _rig(data, _file_name(path))[1]


def check_anim(path, rig: Rig | None = None) -> list[AnimError]:
    """Every problem found in an animation file (against `rig` if given)."""
    data, errors = _read_json(path, AnimError)
    if errors:
        return errors
    return _anim(data, _file_name(path), rig)[1]


def check_file(path) -> list[InputError]:
    """Every problem in a rig or animation file, told apart by its "format" field."""
    return read_file(path)[2]


def read_file(path, rig: Rig | None = None) -> tuple[str | None, Any, list[InputError]]:
    """Read a rig or an animation, told apart by its "format" field, in one
    parse: ``(kind, model, problems)``, kind "rig", "anim" or None, the model
    None unless there are no problems. An animation is also checked against
    ``rig`` when given."""
    file = _file_name(path)
    data, errors = _read_json(path, InputError)
    if errors:
        return None, None, errors
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt == RIG_FORMAT:
        return "rig", *_rig(data, file)
    if fmt == ANIM_FORMAT:
        return "anim", *_anim(data, file, rig)
    return None, None, _unknown_format(data, file)


def _unknown_format(data: Any, file: str) -> list[InputError]:
    if not isinstance(data, dict):
        message = f"expected a JSON object (a ccm-rig or ccm-anim file), got {describe(data)}"
        return [InputError(message, file=file)]
    got = describe(data["format"]) if "format" in data else "nothing"
    return [InputError(f'expected "ccm-rig" or "ccm-anim", got {got}', file=file, path="format")]
