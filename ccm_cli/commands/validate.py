"""`ccm validate FILE...` and `ccm schema rig|anim`."""

from __future__ import annotations

import json

import click

from ccm_cli import formats
from ccm_cli import run as runs
from ccm_cli.commands.options import warn
from ccm_cli.commands.progress import Progress
from ccm_cli.errors import InputError


@click.command("validate")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option(
    "--methods",
    default=None,
    help="Also deform every frame of each animation (given after its rig) with "
    "these method specs, e.g. lbs,ccm, and check what a run checks before writing.",
)
def command(files, methods):
    """Check rig and animation FILES, reporting every problem found.

    A file is told a rig or an animation by its "format" field. An animation
    given after a rig is also checked against that rig's bones; with
    --methods, its every frame is also evaluated by each method, as `ccm
    deform` does before it writes (finite positions, each method's
    preconditions), and nothing is written.
    """
    specs = runs.parse_methods(methods) if methods is not None else None
    problems = 0
    rig = rig_path = None
    for path in files:
        kind, model, errors = formats.read_file(path, rig)
        frames = None
        if kind == "rig" and model is not None:
            rig, rig_path = model, path
        elif kind == "anim" and model is not None and rig is not None and specs is not None:
            errors, frames = _deform(rig_path, rig, path, specs)
        for err in errors:
            click.echo(f"ccm: {err}", err=True)
        problems += len(errors)
        if not errors:
            checked = f" ({frames} frames deformed by {methods})" if frames is not None else ""
            click.echo(f"{path}: ok{checked}")
    if problems:
        raise click.exceptions.Exit(2)


def _deform(rig_path, rig, anim_path, specs) -> tuple[list, int | None]:
    """Evaluate every frame of the animation: ``(errors, frames checked)``."""
    try:
        job = runs.Job(rig_path, anim_path, specs, warn=warn, loaded_rig=rig)
        job.scan((0, job.count), views=False, progress=Progress())
    except InputError as exc:
        return [exc], None
    return [], job.count


@click.command("schema")
@click.argument("kind", type=click.Choice(["rig", "anim"]))
def schema(kind):
    """Print the JSON Schema of the rig or animation format."""
    data = formats.rig_schema() if kind == "rig" else formats.anim_schema()
    click.echo(json.dumps(data, indent=2))
