"""Options shared by the commands that run a job (`deform`, `compare`)."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from ccm_cli.errors import UsageError


def warn(message: str) -> None:
    """One warning line on stderr."""
    click.echo(f"ccm: warning: {message}", err=True)


#: ``--method SPEC``: the one method of `deform` and `export`.
method_option = click.option(
    "--method",
    "spec",
    default="ccm",
    show_default=True,
    help="Method spec: lbs, psd, dqs or ccm, with settings such as ccm:tension=0.5.",
)


def check_size(size: int) -> int:
    if not 16 <= size <= 8192:
        raise UsageError(f"--size {size}: expected a PNG size from 16 to 8192 pixels")
    return size


def parse_view(text: str | None):
    """``x0,y0,x1,y1`` -> a view box of four finite numbers with x0 < x1, y0 < y1."""
    if text is None:
        return None
    import math

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise UsageError(f"--view {text!r}: expected four numbers x0,y0,x1,y1 (rig units)")
    x0, y0, x1, y1 = values
    if not (x0 < x1 and y0 < y1):
        raise UsageError(f"--view {text!r}: expected x0 < x1 and y0 < y1")
    return (x0, y0, x1, y1)


def run_options(*, size_help: str):
    """-o/--out, --format, --frames, --size, --view, --no-markers, --jobs,
    --overwrite, --resume and --quiet."""

    def decorate(command):
        options = [
            click.option(
                "-o", "--out", default="ccm-out", show_default=True, help="Output folder."
            ),
            click.option(
                "--format",
                "fmt",
                default="svg,png,csv",
                show_default=True,
                help="Outputs per method, any of svg, png, csv, npy.",
            ),
            click.option(
                "--frames",
                default=None,
                help="Frames A:B to write (A <= n < B; either side optional), or one frame N.",
            ),
            click.option("--size", default=512, show_default=True, type=int, help=size_help),
            click.option(
                "--view",
                default=None,
                metavar="X0,Y0,X1,Y1",
                help="Pin the view box of every frame (rig units) instead of fitting it to "
                "the animation, so that baselines stay put when the animation changes.",
            ),
            click.option(
                "--no-markers",
                is_flag=True,
                help="Draw no vertex markers (they are left out by themselves where the "
                "outline is too dense for them).",
            ),
            click.option(
                "--jobs",
                "-j",
                default=None,
                type=click.IntRange(min=1),
                help="Worker processes drawing SVG/PNG/CSV frames [default: the number of cores].",
            ),
            click.option(
                "--overwrite",
                is_flag=True,
                help="Replace the files of another run in OUT (those its manifest lists) "
                "instead of refusing to mix two runs in one folder.",
            ),
            click.option(
                "--resume",
                is_flag=True,
                help="Keep the frames an interrupted run of the same inputs and options "
                "already wrote into OUT; write the rest.",
            ),
            click.option(
                "--quiet",
                "-q",
                is_flag=True,
                help="No progress and no closing line on stderr; warnings and errors still.",
            ),
        ]
        return functools.reduce(lambda c, option: option(c), reversed(options), command)

    return decorate


def run_settings(given: dict):
    """The options `run_options` adds (``given``: click's values by name) as
    `run.Options`, the PNG size and formats checked."""
    from ccm_cli import run

    return run.Options(
        out=Path(given["out"]),
        formats=run.parse_formats(given["fmt"]),
        frames=given["frames"],
        size=check_size(given["size"]),
        jobs=given["jobs"],
        resume=given["resume"],
        overwrite=given["overwrite"],
        view=parse_view(given["view"]),
        markers=not given["no_markers"],
    )


def progress(given: dict):
    """The `commands.progress.Progress` for the run: silent with --quiet."""
    from ccm_cli.commands.progress import Progress

    return Progress(quiet=given["quiet"])


def note(given: dict, message: str) -> None:
    """A closing line on stderr, unless --quiet."""
    if not given["quiet"]:
        click.echo(f"ccm: {message}", err=True)


def plural(n: int, noun: str) -> str:
    """``1 method``, ``3 methods``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def wrote_line(run) -> str:
    """What a run wrote: ``frames 0 to 84`` and, after --resume, how many it kept."""
    start, stop = run.frames
    text = f"frame {start}" if stop - start == 1 else f"frames {start} to {stop - 1}"
    if run.resuming:
        text += f" (kept {plural(run.kept, 'frame')} already written, wrote {run.written})"
    return text
