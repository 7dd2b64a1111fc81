"""`ccm import SOURCE -o DIR`: bring rigs from glTF and Godot scenes (stub)."""

import click


@click.command("import")
@click.argument("source", type=click.Path())
@click.option("-o", "--out", "out_dir", type=click.Path(), default=".")
def command(source, out_dir):
    """Import a glTF skin or a Godot Skeleton2D scene as a ccm rig."""
    raise click.UsageError("ccm import is not implemented yet")
