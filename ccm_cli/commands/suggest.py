"""`ccm suggest RIG -o OUT.rig.json`: propose control clusters and cluster
samples for the joints of a rig that has none (docs/suggest.md; the work is in
`ccm_cli.suggest`, the writing in `write_rig`)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import click

from ccm_cli import files, formats, limits
from ccm_cli.errors import RigError, UsageError
from ccm_cli.suggest import DEFAULT_ANGLE, suggest


def read_rig(path) -> dict:
    """The rig document at ``path``, validated by the loader every rig goes
    through (so its errors are the usual one line)."""
    formats.load_rig(path)
    raw = files.read_regular(path, limit=int(limits.FILE_MB.value() * 1e6), error=RigError)
    return json.loads(raw.decode("utf-8-sig"))


def check_target(out, *, source=None, force: bool = False) -> Path:
    """Refuse to write the source file (whatever ``force`` says), a folder,
    and an existing file unless ``force``."""
    out = Path(out)
    if source is not None and _same_file(out, source):
        raise UsageError(f"{out}: is the input rig; expected a new file for the suggested rig")
    if out.is_dir():
        raise UsageError(f"{out}: is a folder; expected the path of the rig file to write")
    if os.path.lexists(out) and not force:
        raise UsageError(f"{out}: exists; expected a new file (--force replaces it)")
    return out


def write_rig(doc: dict, out, *, source=None, force: bool = False) -> Path:
    """Validate ``doc`` as a rig file, then write it to ``out`` atomically
    (refusing what `check_target` refuses)."""
    from ccm_cli.importers import dumps

    out = check_target(out, source=source, force=force)
    text = dumps(doc)
    formats.parse_rig(json.loads(text), file=str(out))
    files.make_folder(out.parent)
    files.atomic_write(out, text.encode("utf-8"))
    return out


def _same_file(a: Path, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(os.path.abspath(a)) == Path(os.path.abspath(b))


def _angle(value: str) -> float:
    try:
        angle = float(value)
    except ValueError:
        angle = float("nan")
    if not 0 < angle <= 150:
        raise UsageError(f"--angle {value}: expected a bend in degrees, > 0 and at most 150")
    return angle


@click.command("suggest")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.option(
    "-o", "--out", default=None, metavar="OUT", help="The rig file to write (never RIG itself)."
)
@click.option(
    "--angle",
    default=None,
    metavar="DEG",
    help=f"Bend of the two sample poses per joint, degrees [default: {DEFAULT_ANGLE:g}].",
)
@click.option(
    "--anim",
    "anim_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Sample each joint at the largest bends this animation reaches either way instead.",
)
@click.option(
    "--part",
    "parts",
    multiple=True,
    metavar="NAME",
    help="Only this part (repeatable; default: every part).",
)
@click.option("--dry-run", is_flag=True, help="Print what would be suggested; write nothing.")
@click.option("--force", is_flag=True, help="Replace OUT if it exists.")
def command(rig, out, angle, anim_path, parts, dry_run, force):
    """Suggest control clusters and samples for the joints of RIG that have none.

    For every joint band (outline vertices weighted between a bone and its
    parent) without a cluster: one or two cluster vertices, the band vertices
    nearest to half weight on each side of the limb, sampled at a bend of
    +ANGLE and -ANGLE (or at the bends --anim reaches) in a round bend that
    keeps the joint's width. Existing clusters and samples are kept. Prints one
    line per suggested cluster and a summary; the new rig is validated before
    it is written to OUT.
    """
    if out is None and not dry_run:
        raise UsageError("missing -o OUT.rig.json (or --dry-run to write nothing)")
    if angle is not None and anim_path is not None:
        raise UsageError("--angle and --anim both set the sample bends; expected one of them")
    bend = DEFAULT_ANGLE if angle is None else _angle(angle)
    if not dry_run:
        check_target(out, source=rig, force=force)
    doc = read_rig(rig)
    anim = None
    if anim_path is not None:
        anim = formats.load_anim(anim_path, rig=formats.parse_rig(doc, file=str(rig)))
    result, report = suggest(doc, angle=bend, anim=anim, parts=parts or None, file=str(rig))
    written = None if dry_run else write_rig(result, out, source=rig, force=force)
    for line in report.lines():
        click.echo(line)
    if written is not None:
        click.echo(f"wrote {written}")
