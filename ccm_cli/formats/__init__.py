"""Rig and animation files (the README's Formats): the models and their JSON Schema
(`models`), reading and validating files (`load`), and the checks beyond the
shape of each field (`semantics`).

Everything a caller needs is importable from here: ``formats.load_rig(path)``,
``formats.parse_anim(data, rig=rig)``, ``formats.Rig``, ``formats.rig_schema()``.
Importing it loads pydantic, never the engine or matplotlib.
"""

from ccm_cli.formats.load import (
    check_anim,
    check_file,
    check_rig,
    load_anim,
    load_rig,
    parse_anim,
    parse_rig,
    read_file,
)
from ccm_cli.formats.models import (
    ANIM_FORMAT,
    ANIM_SCHEMA_FILE,
    RIG_FORMAT,
    RIG_SCHEMA_FILE,
    SCHEMA_DIR,
    VERSION,
    Animation,
    Bone,
    Cluster,
    Key,
    Part,
    PoseChannels,
    Rig,
    Sample,
    ScalarKey,
    Settings,
    Track,
    VectorKey,
    anim_schema,
    rig_schema,
    schema_text,
    write_schemas,
)
from ccm_cli.formats.semantics import check_anim_against_rig

__all__ = [
    "ANIM_FORMAT",
    "ANIM_SCHEMA_FILE",
    "RIG_FORMAT",
    "RIG_SCHEMA_FILE",
    "SCHEMA_DIR",
    "VERSION",
    "Animation",
    "Bone",
    "Cluster",
    "Key",
    "Part",
    "PoseChannels",
    "Rig",
    "Sample",
    "ScalarKey",
    "Settings",
    "Track",
    "VectorKey",
    "anim_schema",
    "check_anim",
    "check_anim_against_rig",
    "check_file",
    "check_rig",
    "load_anim",
    "load_rig",
    "parse_anim",
    "parse_rig",
    "read_file",
    "rig_schema",
    "schema_text",
    "write_schemas",
]
