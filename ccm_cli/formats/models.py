"""The rig and animation formats (README, "Formats"; docs/method.md) as
pydantic models, and the JSON Schema generated from them that ships in
``ccm_cli/schemas/``.

The models say what a valid file holds, field by field: types (strict: a JSON
string is not a number, nor a boolean, nor NaN), ranges, defaults and unknown
fields refused. They are the one place those facts live: `load` words their
findings for the user and `ccm_cli.methods.specs` validates command-line
settings through `Settings`. What needs more than one field (names that
resolve, weights that sum to 1) is in `semantics`.

Regenerate the shipped schemas with ``python -m ccm_cli.formats``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AllowInfNan,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
)
from pydantic_core import PydanticCustomError

RIG_FORMAT = "ccm-rig"
ANIM_FORMAT = "ccm-anim"
VERSION = 1

SCHEMA_DIR = Path(__file__).parent.parent / "schemas"
RIG_SCHEMA_FILE = SCHEMA_DIR / "rig.schema.json"
ANIM_SCHEMA_FILE = SCHEMA_DIR / "anim.schema.json"

#: Error type raised by the validators below; its message is already final.
OWN_ERROR = "ccm"


# ---------------------------------------------------------------------------
# Wording shared by every message about a file.

_LINE_BREAKS = {c: f"\\u{c:04x}" for c in (0x85, 0x2028, 0x2029)}


def describe(value: Any) -> str:
    """A value as a user would recognise it in their JSON file."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)}" + (" item" if len(value) == 1 else " items")
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Infinity" if value > 0 else "-Infinity"
        return num(value)
    if isinstance(value, int):
        text = str(value) if abs(value) < 10**30 else f"an integer of {len(str(abs(value)))} digits"
        return text
    if isinstance(value, str):
        # JSON escapes, and also the characters that end a line outside JSON
        # (NEL, U+2028, U+2029): a message is one line on stderr.
        text = json.dumps(value, ensure_ascii=False).translate(_LINE_BREAKS)
        return text if len(text) <= 60 else text[:56] + '..."'
    return type(value).__name__


def num(x: float) -> str:
    """A number without a spurious ``.0``: 0.0 -> ``0``, 0.8 -> ``0.8``."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e16 else f"{x:.10g}"


def plural(n: int, word: str) -> str:
    """``1 item``, ``3 items``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


#: A finding: (location as JSON path parts, message).
Problem = tuple[tuple, str]


def _own(message: str) -> PydanticCustomError:
    # The message goes through a template; pass it as context so braces survive.
    return PydanticCustomError(OWN_ERROR, "{message}", {"message": message})


# ---------------------------------------------------------------------------
# Value types. Strict: JSON strings are not numbers, booleans are not numbers,
# NaN and Infinity (which Python's json accepts) are not numbers either.


def _pair(value: Any) -> Any:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise _own(f"expected an array of 2 numbers, got {describe(value)}")
    return value


def _curve(value: Any) -> Any:
    expected = 'expected "linear", "step" or a Bézier easing [x1, y1, x2, y2]'
    if isinstance(value, str):
        if value in ("linear", "step"):
            return value
        raise _own(f"{expected}, got {describe(value)}")
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise _own(f"{expected}, got {describe(value)}")
    for i, c in enumerate(value):
        if isinstance(c, bool) or not isinstance(c, int | float):
            raise _own(f"{expected}; item {i} is {describe(c)}, not a number")
        if not math.isfinite(float(c)):
            raise _own(f"{expected}; item {i} is {describe(c)}, not a finite number")
    for i, name in ((0, "x1"), (2, "x2")):
        if not 0 <= value[i] <= 1:
            raise _own(f"Bézier {name} must be in [0, 1], got {describe(value[i])}")
    return tuple(float(c) for c in value)


Number = Annotated[float, Strict(), AllowInfNan(False)]
NonNegative = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]
Vec2 = Annotated[tuple[Number, Number], BeforeValidator(_pair)]
Index = Annotated[int, Strict(), Field(ge=0)]
Name = Annotated[str, Strict(), Field(min_length=1)]
Text = Annotated[str, Strict()]
Flag = Annotated[bool, Strict()]
Unit = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0, le=1)]
Bezier = tuple[Unit, Number, Unit, Number]
Curve = Annotated[Literal["linear", "step"] | Bezier, BeforeValidator(_curve)]


@dataclass(frozen=True)
class Noun:
    """What a message calls a field's value (``a tension``), as metadata of
    its annotation; pydantic and the JSON Schema ignore it."""

    text: str


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_default=False)


# ---------------------------------------------------------------------------
# The rig (README, "Formats"; meshes: docs/method.md §7.4).


class Bone(_Model):
    """A bone: its bind-pose local transform T(x, y) · R(rotation) · S(sx, sy),
    relative to its parent bone."""

    name: Name = Field(description="Unique among the rig's bones.")
    parent: Text | None = Field(None, description="Name of the parent bone; null for a root.")
    x: Number = Field(0.0, description="Bind translation x, in the parent's frame.")
    y: Number = Field(0.0, description="Bind translation y, in the parent's frame (y up).")
    rotation: Number = Field(0.0, description="Bind rotation, degrees, counter-clockwise.")
    scale: Vec2 = Field((1.0, 1.0), description="Bind scale [sx, sy].")
    length: NonNegative = Field(0.0, description="Drawn length along the bone's x axis.")


class Cluster(_Model):
    """A control cluster: outline vertices whose positions the artist samples
    in `cluster_samples` (the paper's control-cluster vertices)."""

    name: Name = Field(description="Unique among the part's clusters.")
    vertices: list[Index] = Field(
        min_length=1,
        description="Indices into the part's outline, unique.",
        json_schema_extra={"uniqueItems": True},
    )
    tension: Annotated[Number | None, Noun("a tension")] = Field(
        None,
        ge=-1,
        le=1,
        description="Cardinal spline tension q at this cluster's vertices (CCM); null: the "
        "method's `tension`. Clusters that share a vertex set the same tension.",
    )


class Part(_Model):
    """A closed polygon outline bound to the bones, optionally a triangle mesh
    with interior vertices."""

    name: Name = Field(description="Unique among the rig's parts.")
    outline: list[Vec2] = Field(
        min_length=3, description="Bind positions [x, y], in order around the part."
    )
    weights: list[dict[Text, NonNegative]] = Field(
        description="One map bone name -> weight per outline vertex; weights sum to 1."
    )
    clusters: list[Cluster] = Field(default=[], description="Control clusters of this part.")
    interior: list[Vec2] = Field(
        default=[], description="Bind positions of mesh vertices inside the outline."
    )
    interior_weights: list[dict[Text, NonNegative]] = Field(
        default=[], description="One weight map per interior vertex; weights sum to 1."
    )
    triangles: list[tuple[Index, Index, Index]] = Field(
        default=[],
        description="Index triples over the outline vertices, then the interior ones; "
        "fills the part when drawing.",
    )

    @property
    def n_vertices(self) -> int:
        """Outline plus interior vertices (the index range of PSD shapes and CSV rows)."""
        return len(self.outline) + len(self.interior)


class PoseChannels(_Model):
    """Offsets of one bone from its bind values; channels not given keep their
    bind values."""

    rotation: Number | None = Field(None, description="Degrees added to the bind rotation.")
    translation: Vec2 | None = Field(None, description="[dx, dy] added to the bind (x, y).")
    scale: Vec2 | None = Field(None, description="[sx, sy] multiplying the bind scale.")


class Sample(_Model):
    """Artist-placed positions of some vertices of one part in one named pose:
    a cluster sample (CCM) or a PSD shape."""

    pose: Text = Field(description="Name of a pose in `poses`.")
    part: Text = Field(description="Name of a part.")
    positions: dict[Text, Vec2] = Field(
        description='Vertex index (a decimal string, "0", "12") -> position [x, y] in that '
        "pose. Cluster samples name cluster vertices of the outline; PSD shapes any vertex, "
        "outline first, then interior.",
        json_schema_extra={"propertyNames": {"pattern": "^[0-9]+$"}},
    )

    @property
    def vertex_positions(self) -> dict[int, tuple[float, float]]:
        """`positions` keyed by integer vertex index."""
        return {int(key): value for key, value in self.positions.items()}


# The one place a setting's type, choices, range and default are written: a rig
# file is validated by this model, and so is a command-line override
# (`ccm_cli.methods.specs`), whose refusal words the field's constraints and
# `Noun`. A new setting is a field here and a name in its method's
# `settings_keys`. (A comment, not the docstring: that is the schema's text.)
class Settings(_Model):
    """Method settings; `ccm deform --method ccm:tension=0.5` overrides them per run."""

    tension: Annotated[Number, Noun("a tension")] = Field(
        -0.5, ge=-1, le=1, description="Cardinal spline tension q (CCM); q < 0 is rounder."
    )
    parameterization: Literal["chord", "centripetal", "uniform"] = Field(
        "chord", description="Spline knot spacing |ΔP|^α: chord α = 1, centripetal 0.5, uniform 0."
    )
    free_parameter: Literal["bind", "lbs"] = Field(
        "bind",
        description="Arc length that places free vertices on the spline: the bind outline, "
        "or the current LBS outline (the paper's wording).",
    )
    pose_space: Literal["per_cluster", "global"] = Field(
        "per_cluster",
        description="Pose space of the sample interpolation (PSD, CCM): per_cluster, each "
        "control cluster and each part's PSD shapes over the joints that drive its vertices; "
        "global, one pose space of every sample pose for the whole rig.",
    )
    interpolation: Literal["gaussian", "linear"] = Field(
        "gaussian",
        description="Sample weights over pose space (PSD, CCM): a Gaussian RBF, or piecewise "
        "linear over a pose space of one rotation, holding the outermost sample beyond it.",
    )
    detail: Flag = Field(
        True, description="Keep each free vertex's bind offset from the bind-pose spline."
    )
    rbf_width: Annotated[Number | None, Noun("a width")] = Field(
        None,
        gt=0,
        description="Gaussian RBF width σ in pose space; null: the mean distance to the "
        "nearest other sample pose.",
    )
    rbf_regularization: Annotated[NonNegative, Noun("a regularization")] = Field(
        0.0, description="Ridge λ on the sample poses (never the rest pose)."
    )


class Rig(_Model):
    """A ccm rig: bones, parts bound to them, sample poses and sculpted samples."""

    model_config = ConfigDict(title="ccm rig", json_schema_extra={"$id": "ccm-rig.schema.json"})

    format: Literal["ccm-rig"] = Field(description='Always "ccm-rig".')
    version: Literal[1] = Field(description="Format version; this ccm reads 1.")
    name: Text = Field("", description="The rig's name.")
    note: Text | None = Field(None, description="Free text: provenance, what an import did.")
    bones: list[Bone] = Field(min_length=1, description="The skeleton, a forest, in any order.")
    parts: list[Part] = Field(min_length=1, description="Drawn in order.")
    poses: dict[Text, dict[Text, PoseChannels]] = Field(
        default={}, description="Named sample poses: pose name -> bone name -> offsets."
    )
    cluster_samples: list[Sample] = Field(
        default=[], description="Control-cluster vertex positions in sample poses (CCM)."
    )
    psd_shapes: list[Sample] = Field(
        default=[], description="Sculpted vertex positions in sample poses (PSD)."
    )
    settings: Settings = Field(default=Settings(), description="Method settings.")


# ---------------------------------------------------------------------------
# The animation.


class ScalarKey(_Model):
    """A rotation key: degrees of offset at time `t`."""

    t: Number = Field(description="Time in seconds.")
    value: Number = Field(description="Rotation offset, degrees (no wrapping).")
    curve: Curve = Field(
        "linear",
        description='Shape of the interval to the next key: "linear", "step" or a CSS '
        "cubic-bezier easing [x1, y1, x2, y2] with x1, x2 in [0, 1].",
    )


class VectorKey(_Model):
    """A translation or scale key: an [x, y] offset at time `t`."""

    t: Number = Field(description="Time in seconds.")
    value: Vec2 = Field(description="[dx, dy] for translation, [sx, sy] for scale.")
    curve: Curve = Field(
        "linear",
        description='Shape of the interval to the next key: "linear", "step" or a CSS '
        "cubic-bezier easing [x1, y1, x2, y2] with x1, x2 in [0, 1].",
    )


Key = ScalarKey | VectorKey


class Track(_Model):
    """Keys of one bone's channels, each list in strictly increasing time."""

    rotation: list[ScalarKey] | None = Field(None, min_length=1, description="Rotation keys.")
    translation: list[VectorKey] | None = Field(None, min_length=1, description="Translation keys.")
    scale: list[VectorKey] | None = Field(None, min_length=1, description="Scale keys.")


class Animation(_Model):
    """A ccm animation: keyframed pose offsets per bone."""

    model_config = ConfigDict(
        title="ccm animation", json_schema_extra={"$id": "ccm-anim.schema.json"}
    )

    format: Literal["ccm-anim"] = Field(description='Always "ccm-anim".')
    version: Literal[1] = Field(description="Format version; this ccm reads 1.")
    note: Text | None = Field(None, description="Free text: provenance.")
    fps: Number = Field(gt=0, description="Frames per second.")
    duration: NonNegative = Field(
        description="Seconds; the animation has floor(duration · fps + 0.5) + 1 frames."
    )
    tracks: dict[Text, Track] = Field(default={}, description="Bone name -> its keys.")


# ---------------------------------------------------------------------------
# Schemas.


def _schema(model: type[BaseModel]) -> dict:
    schema = model.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def rig_schema() -> dict:
    """JSON Schema of the rig format (shipped as ``ccm_cli/schemas/rig.schema.json``)."""
    return _schema(Rig)


def anim_schema() -> dict:
    """JSON Schema of the animation format (``ccm_cli/schemas/anim.schema.json``)."""
    return _schema(Animation)


def schema_text(schema: dict) -> str:
    """The exact text of a shipped schema file."""
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


def write_schemas(directory: Path = SCHEMA_DIR) -> None:
    """Regenerate the shipped schema files."""
    from ccm_cli import files

    files.make_folder(directory)
    files.atomic_write(directory / RIG_SCHEMA_FILE.name, schema_text(rig_schema()).encode())
    files.atomic_write(directory / ANIM_SCHEMA_FILE.name, schema_text(anim_schema()).encode())
