"""`ccm batch JOBS.toml`: every job of a jobs file, on this machine's process
pool or a Dask cluster; one call into `ccm_cli.batch`."""

from __future__ import annotations

import click

from ccm_cli.commands.options import warn
from ccm_cli.commands.progress import Progress


@click.command("batch")
@click.argument("jobs_file", metavar="JOBS.toml", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--out",
    default="ccm-out",
    show_default=True,
    help="Output folder: job RIG/ANIM writes OUT/<rig>/<anim>/; OUT/batch.json lists the jobs.",
)
@click.option(
    "--scheduler",
    default="local",
    show_default=True,
    help="local (a process pool on this machine) or a Dask scheduler's address, "
    "tcp://HOST:8786, whose workers share the inputs' and OUT's paths.",
)
@click.option(
    "--workers",
    default=None,
    type=click.IntRange(min=1),
    help="local: worker processes [default: the number of cores]; a cluster: "
    "wait for this many workers to join [default: 1].",
)
@click.option(
    "--resume",
    is_flag=True,
    help="Skip the jobs whose manifest is complete; keep the frames that the "
    "incomplete ones already wrote.",
)
@click.option(
    "--keep-going",
    is_flag=True,
    help="Run the good jobs when some fail, report the bad ones, and exit 1.",
)
@click.option(
    "--overwrite",
    is_flag=True,
    help="Replace the files of another run in a job's folder (those its manifest "
    "lists) instead of refusing the job.",
)
def command(jobs_file, out, scheduler, workers, resume, keep_going, overwrite):
    """Run every job of JOBS.toml on this machine or a Dask cluster.

    Each rig × animation of a job table is one job, written into
    OUT/<rig>/<anim>/ exactly as `ccm deform` (one method spec) or `ccm
    compare` (several) writes it, manifest included. Every job is loaded and
    checked first: a bad one stops the batch before anything is written
    (with --keep-going the others run). Then every frame is checked and
    written, in tasks of frame ranges; OUT/batch.json lists each job's status
    and manifest.
    """
    from ccm_cli import batch

    jobs = batch.Batch(
        jobs_file,
        out,
        resume=resume,
        overwrite=overwrite,
        keep_going=keep_going,
        warn=warn,
        progress=Progress(),
    )
    report = jobs.run(batch.connect(scheduler, workers))
    for job in report.failures:
        click.echo(f"ccm: {job.status}: {job.error}", err=True)
    click.echo(_summary(report, out), err=True)
    if report.failures:
        raise click.exceptions.Exit(1)


def _summary(report, out) -> str:
    from ccm_cli.batch import client

    counts = [
        f"{report.count(status)} {status}"
        for status in (client.COMPLETE, client.SKIPPED, client.FAILED, client.INVALID)
        if report.count(status)
    ]
    rate = report.frames / report.seconds if report.seconds > 0 else 0.0
    n = report.restarts
    restarts = f"; workers died, the pool was started again {n} time{'s' * (n != 1)}" if n else ""
    return (
        f"ccm batch: {len(report.jobs)} jobs ({', '.join(counts)}); {report.frames} frames in "
        f"{report.seconds:.1f} s ({rate:,.1f} frames/s) on {report.scheduler}{restarts}; "
        f"wrote {out}/batch.json"
    )
