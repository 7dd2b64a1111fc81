"""`ccm deform RIG ANIM`: one method over an animation, frame by frame; one
call into `run.deform`."""

from __future__ import annotations

import click

from ccm_cli import run as runs
from ccm_cli.commands.options import (
    method_option,
    note,
    progress,
    run_options,
    run_settings,
    wrote_line,
)


@click.command("deform")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
@method_option
@run_options(size_help="PNG size (longer side, px).")
@click.option(
    "--html",
    is_flag=True,
    help="Also write OUT/index.html: the frames in a browser, with a slider, metrics and "
    "close-ups of the control clusters.",
)
@click.option(
    "--gif",
    is_flag=True,
    help="Also write OUT/<label>/animation.gif of the PNG frames (needs png in --format).",
)
def command(rig, anim, spec, html, gif, **given):
    """Deform RIG by the animation ANIM with one method and write its frames.

    Writes OUT/<label>/frame_NNNNN.svg|png|csv (and vertices.npy), where the
    label is the method spec with ':' as '_' and '=' as '-', and
    OUT/manifest.json listing every file with its digest; with --html
    OUT/index.html, with --gif OUT/<label>/animation.gif (a --frames A:B
    shard: index_AAAAA-BBBBB.html, animation_AAAAA-BBBBB.gif).
    """
    run = runs.deform(
        rig, anim, spec, run_settings(given), report=progress(given), html=html, gif=gif
    )
    note(given, f"wrote {wrote_line(run)} of {run.job.specs[0].text} to {run.folders[0]}")
