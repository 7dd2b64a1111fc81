"""`ccm validate FILE...` and `ccm schema rig|anim`."""

from __future__ import annotations

import json

import click

from ccm_cli import formats


@click.command("validate")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
def command(files):
    """Check rig and animation FILES, reporting every problem found.

    A file is told a rig or an animation by its "format" field. An animation
    given after a rig is also checked against that rig's bones.
    """
    problems = 0
    rig = None
    for path in files:
        errors = formats.check_file(path)
        if not errors:
            kind = _kind(path)
            if kind == "rig":
                rig = formats.load_rig(path)
            elif kind == "anim" and rig is not None:
                errors = formats.check_anim(path, rig)
        for err in errors:
            click.echo(f"ccm: {err}", err=True)
        problems += len(errors)
        if not errors:
            click.echo(f"{path}: ok")
    if problems:
        raise click.exceptions.Exit(2)


def _kind(path) -> str | None:
    try:
        with open(path, "rb") as fh:
            fmt = json.load(fh).get("format")
    except (OSError, ValueError, AttributeError):
        return None
    return {formats.RIG_FORMAT: "rig", formats.ANIM_FORMAT: "anim"}.get(fmt)


@click.command("schema")
@click.argument("kind", type=click.Choice(["rig", "anim"]))
def schema(kind):
    """Print the JSON Schema of the rig or animation format."""
    data = formats.rig_schema() if kind == "rig" else formats.anim_schema()
    click.echo(json.dumps(data, indent=2))
