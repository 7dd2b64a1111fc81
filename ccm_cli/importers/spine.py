"""Spine JSON (Esoteric Software's skeleton export): an object with a
``skeleton`` object and a ``bones`` list. Recognised so that `ccm import`
names the format when it refuses it; importing its bones, skins and
animations is not written yet (``load`` is None until it is)."""

from __future__ import annotations

from ccm_cli.importers import Importer
from ccm_cli.importers.source import Source


def detect(source: Source) -> bool:
    doc = source.json_object()
    return (
        doc is not None
        and isinstance(doc.get("skeleton"), dict)
        and isinstance(doc.get("bones"), list)
    )


IMPORTER = Importer("Spine JSON", (".json",), detect)
