"""The `ccm` command line. Commands are thin: they parse options, call the
library and map every `CcmError` to one line on stderr and exit status 2, in
`main` alone."""

from __future__ import annotations

import importlib
import os
import signal
import sys

# One BLAS thread, whatever the environment says, set before numpy loads
# OpenBLAS: the number of threads changes the order of a product's sums and so
# the last bits of the outputs (43 files of the samples differed with 2), and
# ccm promises the same bytes for the same inputs. The engine's products are
# small and many anyway, and on a shared 2-core machine BLAS threads stall one
# another (an LBS pass 4 M instead of 160 M vertex-frames/s); the render
# workers are the parallelism. See docs/performance.md.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import click  # noqa: E402
import numpy as np  # noqa: E402

from ccm_cli import __version__  # noqa: E402
from ccm_cli.errors import CcmError  # noqa: E402

#: Command name -> (the module defining it as ``command``, or ``module:attr``;
#: its one-line help). A module is imported only when its command runs, so
#: `ccm --help`, `ccm check` or `ccm validate` do not pay for matplotlib and
#: the engine; the help lines are here for the same reason (a test keeps them
#: equal to the commands' own).
COMMANDS = {
    "batch": (
        "ccm_cli.commands.batch",
        "Run every job of JOBS.toml on this machine or a Dask cluster.",
    ),
    "check": (
        "ccm_cli.commands.check",
        "Compare the output tree OUTPUT_DIR with the baseline tree BASELINE_DIR.",
    ),
    "compare": (
        "ccm_cli.commands.compare",
        "Compare deformation methods on RIG and ANIM, side by side, with metrics.",
    ),
    "deform": (
        "ccm_cli.commands.deform",
        "Deform RIG by the animation ANIM with one method and write its frames.",
    ),
    "export": (
        "ccm_cli.commands.export",
        "Export the animation ANIM on RIG, as a method computes it, to a glTF file.",
    ),
    "import": (
        "ccm_cli.commands.imports",
        "Import a glTF skin (.gltf, .glb), a Godot Skeleton2D scene (.tscn) or a DragonBones "
        "armature (_ske.json) as a ccm rig and one animation file per animation.",
    ),
    "schema": (
        "ccm_cli.commands.validate:schema",
        "Print the JSON Schema of the rig or animation format.",
    ),
    "suggest": (
        "ccm_cli.commands.suggest",
        "Suggest control clusters and samples for the joints of RIG that have none.",
    ),
    "validate": (
        "ccm_cli.commands.validate",
        "Check rig and animation FILES, reporting every problem found.",
    ),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, _, attr = COMMANDS[name][0].partition(":")
        return getattr(importlib.import_module(module), attr or "command")

    def format_commands(self, ctx, formatter):
        # The table's help lines: listing the commands imports none of them.
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ccm")
def cli():
    """Deform and check 2D character rigs: LBS, PSD, DQS and the control
    cluster method (CCM), frame by frame."""


class _Interrupted(BaseException):
    """SIGINT, raised as an exception click does not catch: click turns a
    KeyboardInterrupt into Abort after printing a blank line, a second line on
    stderr where the contract promises one."""


#: Set once SIGINT has arrived in `main`. An exception that a C extension
#: made of the interrupt (matplotlib's Agg turns an exception raised in its
#: Python callbacks into "ValueError: Invalid affine transformation matrix")
#: is then the interrupt on its way out, not an error of its own.
_SIGINT_SEEN = False


def _on_sigint(signum, frame):
    global _SIGINT_SEEN
    _SIGINT_SEEN = True
    raise _Interrupted


def _interrupted() -> None:
    # On a terminal the ^C echo ends the line; in a log it does not need to.
    lead = "\n" if sys.stderr.isatty() else ""
    click.echo(f"{lead}ccm: interrupted", err=True)
    sys.exit(130)


def entry() -> None:
    """The ``ccm`` console script: `main`, and after it, while the interpreter
    shuts down (pools joined, files closed), a Ctrl-C still ends the process
    with one line and status 130 instead of a traceback."""
    try:
        main(restore_sigint=False)
    finally:
        signal.signal(signal.SIGINT, _exit_interrupted)


def _exit_interrupted(signum, frame):
    try:
        _interrupted()
    finally:
        os._exit(130)


def main(argv=None, *, restore_sigint: bool = True) -> None:
    """Entry point: run the CLI, turning errors into exit statuses
    (0 ok, 1 differences found by `check`, 2 bad input/usage/I-O, 130 interrupted)."""
    global _SIGINT_SEEN
    _SIGINT_SEEN = False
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
        if _SIGINT_SEEN:  # e.g. a frame a worker could not finish
            _interrupted()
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
        if _SIGINT_SEEN:
            _interrupted()
        click.echo(f"ccm: {exc.filename or ''}: {exc.strerror or exc}", err=True)
        sys.exit(2)
    except Exception:
        if _SIGINT_SEEN:
            _interrupted()
        raise
    finally:
        if previous is not None and restore_sigint:
            signal.signal(signal.SIGINT, previous)
    sys.exit(status if isinstance(status, int) else 0)


if __name__ == "__main__":
    entry()
