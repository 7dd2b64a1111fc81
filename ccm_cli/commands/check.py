"""`ccm check BASELINE_DIR OUTPUT_DIR`: regression of rendered frames (stub)."""

import click


@click.command("check")
@click.argument("baseline_dir", type=click.Path())
@click.argument("output_dir", type=click.Path())
def command(baseline_dir, output_dir):
    """Compare an output tree with a baseline tree."""
    raise click.UsageError("ccm check is not implemented yet")
