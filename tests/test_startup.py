"""What the command line loads: listing the commands imports none of them, so
`ccm --help` loads neither matplotlib nor the engine."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ccm_cli import cli

PROBE = """
import sys
from ccm_cli.cli import main
try:
    main({args!r})
except SystemExit:
    pass
WATCHED = ("matplotlib", "PIL", "ccm_cli.pipeline", "ccm_cli.panels")
print("loaded:" + ",".join(sorted(m for m in WATCHED if m in sys.modules)))
"""


def _loaded(args) -> set:
    out = (
        subprocess.run(
            [sys.executable, "-c", PROBE.format(args=args)],
            capture_output=True,
            text=True,
            check=True,
        )
        .stdout.strip()
        .splitlines()[-1]
    )
    return set(filter(None, out.removeprefix("loaded:").split(",")))


def test_help_imports_no_matplotlib_nor_the_engine():
    assert _loaded(["--help"]) == set()


@pytest.mark.parametrize("command", ["deform", "compare", "check", "validate"])
def test_a_commands_help_imports_no_matplotlib(command):
    assert "matplotlib" not in _loaded([command, "--help"])


def test_the_listed_help_lines_are_the_commands_own():
    for name, (_, line) in cli.COMMANDS.items():
        command = cli.cli.get_command(None, name)
        assert command.get_short_help_str(limit=300) == line, name
