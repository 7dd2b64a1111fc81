"""`ccm compare RIG ANIM --methods ...`: methods side by side (stub)."""

import click


@click.command("compare")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
def command(rig, anim):
    """Compare deformation methods side by side, with quality metrics."""
    raise click.UsageError("ccm compare is not implemented yet")
