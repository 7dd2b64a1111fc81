"""DragonBones JSON (``*_ske.json``): an object with an ``armature`` list and
the file's ``frameRate`` or ``version``. Recognised so that `ccm import` names
the format when it refuses it; importing its armatures, meshes and timelines
is not written yet (``load`` is None until it is)."""

from __future__ import annotations

from ccm_cli.importers import Importer
from ccm_cli.importers.source import Source


def detect(source: Source) -> bool:
    doc = source.json_object()
    return (
        doc is not None
        and isinstance(doc.get("armature"), list)
        and ("frameRate" in doc or "version" in doc)
    )


IMPORTER = Importer("DragonBones JSON", (".json",), detect)
