"""`ccm import SOURCE -o DIR`: bring rigs and animations from glTF 2.0 skins
and Godot 4 Skeleton2D scenes into ccm's formats (the work is in
`ccm_cli.importers`; this is the click layer)."""

from __future__ import annotations

import click

from ccm_cli.commands.options import warn
from ccm_cli.importers import import_file, write_result


@click.command("import")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=".",
    show_default=True,
    help="Folder for <name>.rig.json and <name>.<animation>.anim.json.",
)
@click.option("--animation", "animation", default=None, help="Import only this animation.")
@click.option(
    "--fps",
    type=float,
    default=None,
    help="Frame rate of the animations (default: the source's sampling, else 24).",
)
@click.option(
    "--suggest",
    is_flag=True,
    help="Also suggest control clusters and samples for the rig's joints, as `ccm suggest` does.",
)
@click.option(
    "--armature",
    default=None,
    help="DragonBones: import this armature (a file with several needs it).",
)
def command(source, out_dir, animation, fps, suggest, armature):
    """Import a glTF skin (.gltf, .glb), a Godot Skeleton2D scene (.tscn) or a
    DragonBones armature (_ske.json) as a ccm rig and one animation file per
    animation. What ccm cannot represent is reported as warnings on stderr."""
    result = import_file(source, animation=animation, fps=fps, armature=armature)
    for line in result.warnings:
        warn(line)
    suggested = []
    if suggest:
        from ccm_cli.suggest import suggest as suggest_rig

        result.rig, report = suggest_rig(result.rig, file=f"{result.name}.rig.json")
        suggested = report.lines()
    for path in write_result(result, out_dir, source=source):
        click.echo(str(path))
    for line in suggested:
        click.echo(f"ccm: suggest: {line}", err=True)
