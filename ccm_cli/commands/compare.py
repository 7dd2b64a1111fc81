"""`ccm compare RIG ANIM --methods ...`: several method specs over one
animation, side by side, with quality metrics (the README's Commands, §7); one call into
`comparison.compare`."""

from __future__ import annotations

import click

from ccm_cli import comparison
from ccm_cli.commands.options import note, plural, progress, run_options, run_settings, wrote_line
from ccm_cli.errors import UsageError


@click.command("compare")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
@click.option(
    "--methods",
    default="lbs,psd,ccm",
    show_default=True,
    help="Comma-separated method specs, e.g. lbs,dqs,ccm:tension=0.5,ccm.",
)
@run_options(size_help="PNG size per panel (longer side, px).")
@click.option(
    "--overlay", is_flag=True, help="Draw every method's outline on one panel, one colour each."
)
@click.option("--gif", is_flag=True, help="Also write OUT/compare.gif of the compare frames.")
@click.option(
    "--merge",
    is_flag=True,
    help="Join the --frames shards already in OUT into what the whole run writes "
    "(metrics.csv, metrics.png, compare.gif, vertices.npy, manifest.json); give the "
    "shards' other options.",
)
def command(rig, anim, methods, overlay, gif, merge, **given):
    """Compare deformation methods on RIG and ANIM, side by side, with metrics.

    Writes each spec's frames as `ccm deform` does (OUT/<label>/), the methods
    side by side at one scale in OUT/compare/frame_NNNNN.png (with a close-up
    of every control cluster's joint), OUT/metrics.csv (area and perimeter
    ratios, simplicity, edge distortion and sample error per frame and
    method), OUT/metrics.png, OUT/index.html (the methods frame by frame in a
    browser, overlaid or side by side, coloured by their distance from LBS),
    and with --gif OUT/compare.gif of the frames written. Prints a summary
    per method at the end.
    """
    options = run_settings(given)
    outputs = comparison.CompareOutputs(overlay=overlay, gif=gif)
    if merge:
        if options.frames is not None or options.resume:
            raise UsageError(
                "--merge joins shards already written: give it no --frames or --resume"
            )
        summaries = comparison.merge(
            rig, anim, methods, options, outputs=outputs, report=progress(given)
        )
        click.echo(comparison.summary_table(summaries))
        note(given, f"merged the compare shards in {options.out}; open {options.out}/index.html")
        return
    run = comparison.compare(rig, anim, methods, options, outputs=outputs, report=progress(given))
    click.echo(comparison.summary_table(run.extras.summaries))
    where = (
        f"; open {run.out}/index.html to see them frame by frame, overlaid or side by "
        "side (--overlay overlays the PNG frames too)"
        if run.extras.collector is not None
        else " (a shard: compare --merge writes index.html, metrics.png and the GIF)"
    )
    note(
        given,
        f"compared {plural(len(run.job.specs), 'method')} over {wrote_line(run)}; "
        f"wrote {run.out}{where}",
    )
