"""`ccm check BASELINE_DIR OUTPUT_DIR`: regression of rendered frames for CI
(the README's Commands). The comparisons live in `ccm_cli.check`; this module parses the
options, prints the table and turns the outcome into the exit status:
0 all match, 1 something differs, 2 bad input (via `CcmError` in `cli.main`)."""

from __future__ import annotations

import math
import sys

import click
from click.core import ParameterSource

from ccm_cli.check import compare, tree
from ccm_cli.check import report as reports
from ccm_cli.errors import UsageError

#: Differences (and update changes) listed on stdout before "... and N more".
LIST_LIMIT = 20
#: Order of units in the table's "worst" column.
UNIT_ORDER = [compare.DISTANCE, compare.RMS, compare.ABS]


def _non_negative(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"expected a finite number >= 0, got {value}")
    return value


@click.command("check")
@click.argument("baseline_dir", type=click.Path(file_okay=True, dir_okay=True))
@click.argument("output_dir", type=click.Path(file_okay=True, dir_okay=True))
@click.option(
    "--tol",
    type=float,
    default=1e-6,
    show_default=True,
    callback=_non_negative,
    help="Absolute tolerance for coordinates (vertex CSV/.npy, SVG geometry, metrics).",
)
@click.option(
    "--rtol",
    type=float,
    default=0.0,
    show_default=True,
    callback=_non_negative,
    help="Relative tolerance: a number b may move by tol + rtol*|b|.",
)
@click.option(
    "--tol-rms",
    type=float,
    default=0.0,
    show_default=True,
    callback=_non_negative,
    help="PNG tolerance: RMS over pixel channels, 0-255 (0: pixel-identical).",
)
@click.option(
    "--diff-dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Folder for diff images of failing PNGs [default: OUTPUT_DIR-check-diff, "
    "next to OUTPUT_DIR].",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(),
    default=None,
    help="Write a JSON report of every file compared.",
)
@click.option(
    "--junit",
    "junit_path",
    type=click.Path(),
    default=None,
    help="Write JUnit XML: one test case per file (classname = method folder).",
)
@click.option(
    "--html",
    "html_path",
    type=click.Path(),
    default=None,
    help="Write a page: each differing frame's baseline, output and amplified difference "
    "side by side, largest first, with its vertex table.",
)
@click.option(
    "--update",
    is_flag=True,
    help="Replace the baseline by the output (file by file, atomically) and list what "
    "changed; exit 0.",
)
@click.pass_context
def command(
    ctx,
    baseline_dir,
    output_dir,
    tol,
    rtol,
    tol_rms,
    diff_dir,
    report_path,
    junit_path,
    html_path,
    update,
):
    """Compare the output tree OUTPUT_DIR with the baseline tree BASELINE_DIR.

    Vertex CSVs and .npy arrays are compared by how far each vertex moved, SVGs
    by their structure and geometry, PNGs by RMS difference, metrics.csv cell by
    cell, other files by bytes; missing and extra files are differences.
    Exit status: 0 all match, 1 something differs, 2 bad input.
    """
    if update:
        given = [
            "--" + name.replace("_path", "").replace("_", "-")
            for name in (
                "tol",
                "rtol",
                "tol_rms",
                "diff_dir",
                "report_path",
                "junit_path",
                "html_path",
            )
            if ctx.get_parameter_source(name) is not ParameterSource.DEFAULT
        ]
        if given:
            raise UsageError(f"--update compares bytes and writes no reports; drop {given[0]}")
        _update(baseline_dir, output_dir)
        return

    base, out = tree.check_dirs(baseline_dir, output_dir)
    for option, path in (
        ("--report", report_path),
        ("--junit", junit_path),
        ("--html", html_path),
    ):
        if path is not None:
            reports.check_target(option, path, {"BASELINE_DIR": base, "OUTPUT_DIR": out})
    tolerance = compare.Tolerance(tol=tol, rtol=rtol, tol_rms=tol_rms)
    report = tree.compare_trees(base, out, tolerance=tolerance, diff_dir=diff_dir)
    if report_path:
        reports.write_json_report(report_path, report)
    if junit_path:
        reports.write_junit_report(junit_path, report)
    if html_path:
        reports.write_html_report(html_path, report)
    _print_report(report, report_path=report_path, junit_path=junit_path, html_path=html_path)
    if not report.ok:
        # `cli.main` runs click with standalone_mode=False, where click turns
        # `ctx.exit(1)` into a return value that `main` ignores; SystemExit
        # reaches the shell as status 1 in every way ccm is run.
        sys.exit(1)


def _print_report(report: reports.CheckReport, *, report_path, junit_path, html_path=None) -> None:
    groups = report.groups()
    rows = [("folder", "files", "differ", "worst")]
    for g in groups:
        if g.only_in:
            worst = f"only in {g.only_in}"
        else:
            units = sorted(g.worst, key=UNIT_ORDER.index)
            worst = ", ".join(f"{_num(g.worst[unit])} {unit}" for unit in units) or "-"
        rows.append((g.name, str(g.files), str(g.differ), worst))
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for name, files, differ, worst in rows:
        click.echo(
            f"{name:<{widths[0]}}  {files:>{widths[1]}}  {differ:>{widths[2]}}  {worst}".rstrip()
        )

    lines = list(report.notes())
    one_sided = {g.name: g for g in groups if g.only_in}
    for g in one_sided.values():
        lines.append(f"{g.name}/: method folder only in the {g.only_in} ({g.files} files)")
    for r in report.failures:
        if r.group in one_sided or r.cause == "view":
            continue
        line = f"{r.path}: {r.message}"
        if r.diff_image:
            line += f" [diff {r.diff_image}]"
        lines.append(line)
    if lines:
        click.echo("differences:")
        for line in lines[:LIST_LIMIT]:
            click.echo(f"  {line}")
        if len(lines) > LIST_LIMIT:
            more = len(lines) - LIST_LIMIT
            where = f" (all in {report_path})" if report_path else ""
            click.echo(f"  ... and {more} more{where}")
    if report.diff_dir:
        click.echo(f"diff images: {report.diff_dir}")
    for label, path in (("report", report_path), ("junit", junit_path), ("html", html_path)):
        if path:
            click.echo(f"{label}: {path}")

    total, failed, skipped = len(report.results), len(report.failures), len(report.skipped)
    note = f" ({skipped} not compared: manifest)" if skipped else ""
    if failed:
        click.echo(f"ccm check: {failed} of {total} files differ{note}")
    elif total:
        click.echo(f"ccm check: {total} files match{note}")
    else:
        click.echo("ccm check: both trees are empty")


def _update(baseline_dir, output_dir) -> None:
    plan = tree.plan_update(baseline_dir, output_dir)
    tree.apply_update(baseline_dir, output_dir, plan)
    lines = (
        [f"added    {p}" for p in plan.added]
        + [f"removed  {p}" for p in plan.removed]
        + [f"changed  {p}" for p in plan.changed]
    )
    for line in lines[:LIST_LIMIT]:
        click.echo(line)
    if len(lines) > LIST_LIMIT:
        click.echo(f"... and {len(lines) - LIST_LIMIT} more")
    click.echo(
        f"ccm check --update: {baseline_dir}: {len(plan.added)} added, {len(plan.removed)} "
        f"removed, {len(plan.changed)} changed, {plan.unchanged} unchanged"
    )


def _num(value: float) -> str:
    return f"{value:.3g}"
