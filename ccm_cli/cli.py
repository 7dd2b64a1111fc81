"""The `ccm` command line. Commands are thin: they parse options, call the
library and map every `CcmError` to one line on stderr and exit status 2, in
`main` alone."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import click
import numpy as np

from ccm_cli import __version__, formats, pipeline, runner
from ccm_cli.commands import check as check_cmd
from ccm_cli.commands import compare as compare_cmd
from ccm_cli.commands import imports as import_cmd
from ccm_cli.commands.options import check_size, run_options, start_manifest, warn
from ccm_cli.errors import CcmError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ccm")
def cli():
    """Deform and check 2D character rigs: LBS, PSD, DQS and the control
    cluster method (CCM), frame by frame."""


@cli.command()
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
def deform(rig, anim, spec, out, fmt, frames, size, jobs, resume):
    """Deform RIG by the animation ANIM with one method and write its frames.

    Writes OUT/<label>/frame_NNNNN.svg|png|csv (and vertices.npy), where the
    label is the method spec with ':' as '_' and '=' as '-', and
    OUT/manifest.json listing every file with its sha256.
    """
    specs = pipeline.parse_specs([spec])
    formats_ = runner.parse_formats(fmt)
    size = check_size(size)
    job = runner.Job(rig, anim, specs, warn=warn)
    frame_range = runner.parse_frames(frames, job.count)
    out = Path(out)
    runner.check_outputs_apart(out, [s.label for s in specs], [rig, anim])
    show = runner.show_progress()
    views = job.scan(show=show)
    manifest, resuming = start_manifest(
        out,
        job,
        command="deform",
        frames=frame_range,
        options={"formats": list(formats_), "size": size},
        resume=resume,
        warn=warn,
    )
    files = runner.write_frames(
        job, out, views, formats_, frame_range, size=size, show=show, jobs=jobs, resume=resuming
    )
    manifest.finish(files)
    start, stop = frame_range
    click.echo(
        f"ccm: wrote frames {start} to {stop - 1} of {spec} to {out / specs[0].label}", err=True
    )


@cli.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
def validate(files):
    """Check rig and animation FILES, reporting every problem found.

    A file is told a rig or an animation by its "format" field. An animation
    given after a rig is also checked against that rig's bones.
    """
    problems = 0
    rig = None
    for path in files:
        errors = formats.check_file(path)
        if not errors:
            kind = _kind(path)
            if kind == "rig":
                rig = formats.load_rig(path)
            elif kind == "anim" and rig is not None:
                errors = formats.check_anim(path, rig)
        for err in errors:
            click.echo(f"ccm: {err}", err=True)
        problems += len(errors)
        if not errors:
            click.echo(f"{path}: ok")
    if problems:
        raise click.exceptions.Exit(2)


def _kind(path) -> str | None:
    try:
        with open(path, "rb") as fh:
            fmt = json.load(fh).get("format")
    except (OSError, ValueError, AttributeError):
        return None
    return {formats.RIG_FORMAT: "rig", formats.ANIM_FORMAT: "anim"}.get(fmt)


@cli.command()
@click.argument("kind", type=click.Choice(["rig", "anim"]))
def schema(kind):
    """Print the JSON Schema of the rig or animation format."""
    data = formats.rig_schema() if kind == "rig" else formats.anim_schema()
    click.echo(json.dumps(data, indent=2))


cli.add_command(compare_cmd.command)
cli.add_command(check_cmd.command)
cli.add_command(import_cmd.command)


class _Interrupted(BaseException):
    """SIGINT, raised as an exception click does not catch: click turns a
    KeyboardInterrupt into Abort after printing a blank line, a second line on
    stderr where the contract promises one."""


def _on_sigint(signum, frame):
    raise _Interrupted


def _interrupted() -> None:
    # On a terminal the ^C echo ends the line; in a log it does not need to.
    lead = "\n" if sys.stderr.isatty() else ""
    click.echo(f"{lead}ccm: interrupted", err=True)
    sys.exit(130)


def main(argv=None) -> None:
    """Entry point: run the CLI, turning errors into exit statuses
    (0 ok, 1 differences found by `check`, 2 bad input/usage/I-O, 130 interrupted)."""
    try:
        previous = signal.signal(signal.SIGINT, _on_sigint)
    except ValueError:  # not the main thread: leave SIGINT to Python
        previous = None
    try:
        # Without standalone mode click returns a command's ctx.exit(code).
        # Floating-point warnings would add lines to the one-line error
        # contract; every frame is checked for finite positions instead.
        with np.errstate(all="ignore"):
            status = cli.main(args=argv, prog_name="ccm", standalone_mode=False)
    except _Interrupted:
        _interrupted()
    except CcmError as exc:
        click.echo(f"ccm: {exc}", err=True)
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2)
    except (click.exceptions.Abort, KeyboardInterrupt):
        _interrupted()
    except OSError as exc:
        click.echo(f"ccm: {exc.filename or ''}: {exc.strerror or exc}", err=True)
        sys.exit(2)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    sys.exit(status if isinstance(status, int) else 0)


if __name__ == "__main__":
    main()
