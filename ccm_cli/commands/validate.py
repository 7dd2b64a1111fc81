"""`ccm validate FILE...` and `ccm schema rig|anim`."""

from __future__ import annotations

import json

import click

from ccm_cli import formats
from ccm_cli import run as runs
from ccm_cli.commands.options import warn
from ccm_cli.commands.progress import Progress
from ccm_cli.errors import InputError


@click.command("validate")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option(
    "--methods",
    default=None,
    help="Also deform every frame of each animation (given after its rig) with "
    "these method specs, e.g. lbs,ccm, and check what a run checks before writing.",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print one JSON object on stdout (every file, its problems and the checks "
    "skipped) instead of lines.",
)
def command(files, methods, as_json):
    """Check rig and animation FILES, reporting every problem found.

    A file is told a rig or an animation by its "format" field. An animation
    given after a rig is also checked against that rig's bones; with
    --methods, its every frame is also evaluated by each method, as `ccm
    deform` does before it writes (finite positions, each method's
    preconditions), and nothing is written. Every file is checked in one
    pass; where a problem keeps deeper checks from running (the checks
    across fields of a file whose fields are malformed, an animation's
    check against a rig that has problems), the line says what was skipped.
    """
    specs = runs.parse_methods(methods) if methods is not None else None
    results = []
    rig = rig_path = None
    broken_rig = None
    for path in files:
        kind, model, errors = formats.read_file(path, rig)
        skipped = [errors.skipped] if getattr(errors, "skipped", "") else []
        frames = None
        if kind == "rig":
            if model is not None:
                rig, rig_path, broken_rig = model, path, None
            else:
                rig, rig_path, broken_rig = None, None, path
        elif kind == "anim":
            if broken_rig is not None:
                skipped.append(f"the check against {broken_rig}, which has problems")
            elif rig is not None and errors:
                skipped.append(f"the check against {rig_path}'s bones")
            if specs is not None:
                if model is not None and rig is not None:
                    deform_errors, frames = _deform(rig_path, rig, path, specs)
                    errors = list(errors) + deform_errors
                elif errors or broken_rig is not None:
                    skipped.append(f"deforming its frames by {methods}")
                else:
                    skipped.append(f"deforming its frames by {methods}: no rig given before it")
        results.append(
            {
                "file": str(path),
                "kind": kind,
                "ok": not errors,
                "problems": errors,
                "skipped": skipped,
                "frames_deformed": frames,
            }
        )
    problems = sum(len(r["problems"]) for r in results)
    if as_json:
        _print_json(results, methods)
    else:
        for r in results:
            _print_lines(r, methods)
    if problems or any(r["kind"] is None for r in results):
        raise click.exceptions.Exit(2)


def _print_lines(r: dict, methods) -> None:
    for err in r["problems"]:
        click.echo(f"ccm: {err}", err=True)
    skipped = "; skipped " + " and ".join(r["skipped"]) if r["skipped"] else ""
    if r["problems"]:
        count = len(r["problems"])
        noun = "problem" if count == 1 else "problems"
        if skipped:
            click.echo(f"ccm: {r['file']}: {count} {noun}{skipped} until they are fixed", err=True)
        return
    checked = (
        f" ({r['frames_deformed']} frames deformed by {methods})"
        if r["frames_deformed"] is not None
        else ""
    )
    where = f" by itself{skipped}" if skipped else ""
    click.echo(f"{r['file']}: ok{checked}{where}")


def _print_json(results: list, methods) -> None:
    out = {
        "format": "ccm-validate",
        "version": 1,
        "ok": all(r["ok"] for r in results),
        "methods": methods,
        "files": [
            {
                "file": r["file"],
                "kind": r["kind"],
                "ok": r["ok"],
                "problems": [
                    {"file": e.file, "path": e.path, "message": e.message, "text": str(e)}
                    for e in r["problems"]
                ],
                "skipped": r["skipped"],
                "frames_deformed": r["frames_deformed"],
            }
            for r in results
        ],
    }
    click.echo(json.dumps(out, indent=2))


def _deform(rig_path, rig, anim_path, specs) -> tuple[list, int | None]:
    """Evaluate every frame of the animation: ``(errors, frames checked)``."""
    try:
        job = runs.Job(rig_path, anim_path, specs, warn=warn, loaded_rig=rig)
        job.scan((0, job.count), views=False, progress=Progress())
    except InputError as exc:
        return [exc], None
    return [], job.count


@click.command("schema")
@click.argument("kind", type=click.Choice(["rig", "anim"]))
def schema(kind):
    """Print the JSON Schema of the rig or animation format."""
    data = formats.rig_schema() if kind == "rig" else formats.anim_schema()
    click.echo(json.dumps(data, indent=2))
