"""The `ccm` command line. Commands are thin: they parse options, call the
library and map every `CcmError` to one line on stderr and exit status 2, in
`main` alone."""

from __future__ import annotations

import sys

import click

from ccm_cli import __version__
from ccm_cli.commands import check as check_cmd
from ccm_cli.commands import imports as import_cmd
from ccm_cli.errors import CcmError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ccm")
def cli():
    """Deform and check 2D character rigs: LBS, PSD, DQS and the control
    cluster method (CCM), frame by frame."""


cli.add_command(check_cmd.command)
cli.add_command(import_cmd.command)


def main(argv=None) -> None:
    """Entry point: run the CLI, turning errors into exit statuses
    (0 ok, 1 differences found by `check`, 2 bad input/usage/I-O, 130 interrupted)."""
    try:
        cli.main(args=argv, prog_name="ccm", standalone_mode=False)
    except CcmError as exc:
        click.echo(f"ccm: {exc}", err=True)
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("ccm: interrupted", err=True)
        sys.exit(130)
    except KeyboardInterrupt:
        click.echo("ccm: interrupted", err=True)
        sys.exit(130)
    except OSError as exc:
        click.echo(f"ccm: {exc.filename or ''}: {exc.strerror or exc}", err=True)
        sys.exit(2)
    sys.exit(0)


if __name__ == "__main__":
    main()
