"""Options shared by the commands that run a job (`deform`, `compare`)."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from ccm_cli.errors import UsageError


def warn(message: str) -> None:
    """One warning line on stderr."""
    click.echo(f"ccm: warning: {message}", err=True)


def check_size(size: int) -> int:
    if not 16 <= size <= 8192:
        raise UsageError(f"--size {size}: expected a PNG size from 16 to 8192 pixels")
    return size


def run_options(*, size_help: str):
    """-o/--out, --format, --frames, --size, --jobs, --overwrite and --resume."""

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
                help="Frames A:B to write (A <= n < B); either side optional.",
            ),
            click.option("--size", default=512, show_default=True, type=int, help=size_help),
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
    )
