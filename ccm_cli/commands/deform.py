"""`ccm deform RIG ANIM`: one method over an animation, frame by frame; one
call into `run.deform`."""

from __future__ import annotations

import click

from ccm_cli import run as runs
from ccm_cli.commands.options import run_options, run_settings
from ccm_cli.commands.progress import Progress


@click.command("deform")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
@click.option(
    "--method",
    "spec",
    default="ccm",
    show_default=True,
    help="Method spec: lbs, psd, dqs or ccm, with settings such as ccm:tension=0.5.",
)
@run_options(size_help="PNG size (longer side, px).")
def command(rig, anim, spec, **given):
    """Deform RIG by the animation ANIM with one method and write its frames.

    Writes OUT/<label>/frame_NNNNN.svg|png|csv (and vertices.npy), where the
    label is the method spec with ':' as '_' and '=' as '-', and
    OUT/manifest.json listing every file with its sha256.
    """
    run = runs.deform(rig, anim, spec, run_settings(given), report=Progress())
    start, stop = run.frames
    click.echo(f"ccm: wrote frames {start} to {stop - 1} of {spec} to {run.folders[0]}", err=True)
