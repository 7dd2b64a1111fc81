"""Progress on the command line, for `run.Report` callbacks: a bar on a
terminal; elsewhere (a CI log, a pipe) a plain line now and then, so a long
run is not silent, and nothing at all for a run shorter than `PLAIN_SECONDS`.
A stage that starts once a run has gone on that long says so in a line of its
own (``ccm: drawing metrics / GIF / page``), so the seconds after ``writing``
reached its last frame are not silent either."""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager

import click

#: Seconds between plain progress lines when stderr is not a terminal.
PLAIN_SECONDS = 10.0


def on_terminal() -> bool:
    """Progress bars on a terminal only: not when piped, not in CI logs."""
    return sys.stderr.isatty() and not os.environ.get("CI")


class Progress:
    """`run.Report` for the command line: progress on stderr, and warnings
    as ``ccm: warning: ...`` lines."""

    def __init__(self, *, quiet: bool = False):
        self.quiet = quiet
        self.started = time.monotonic()

    def warn(self, message: str) -> None:
        from ccm_cli.commands.options import warn

        warn(message)

    @contextmanager
    def stage(self, label: str, total: int):
        if self.quiet:
            yield _Plain(label, total, None)
        elif on_terminal():
            with click.progressbar(length=total, label=label, file=sys.stderr) as bar:
                yield bar
        else:
            if time.monotonic() - self.started >= PLAIN_SECONDS:
                click.echo(f"ccm: {label} ...", err=True)
            yield _Plain(label, total, PLAIN_SECONDS)


class _Plain:
    """``ccm: writing 412/1000 frames (41%)`` every ``every`` seconds (never if None)."""

    def __init__(self, label: str, total: int, every: float | None):
        self.label, self.total, self.every = label, total, every
        self.done = 0
        self.last = time.monotonic()

    def update(self, n: int) -> None:
        self.done += n
        if self.every is None:
            return
        now = time.monotonic()
        if now - self.last >= self.every and self.done < self.total:
            self.last = now
            share = 100 * self.done // max(self.total, 1)
            click.echo(f"ccm: {self.label} {self.done}/{self.total} frames ({share}%)", err=True)
