"""`ccm export RIG ANIM -o OUT.glb`: the animation as a method computes it,
as one glTF 2.0 file an engine plays (the work is in `ccm_cli.exporters`;
this is the click layer)."""

from __future__ import annotations

import click

from ccm_cli.commands.options import method_option, warn


@click.command("export")
@click.argument("rig", type=click.Path(dir_okay=False))
@click.argument("anim", type=click.Path(dir_okay=False))
@method_option
@click.option(
    "-o", "--out", required=True, help="The .glb file to write (a .gltf file with --gltf)."
)
@click.option(
    "--gltf",
    "as_gltf",
    is_flag=True,
    help="Write OUT.gltf (JSON) and OUT.bin beside it instead of one binary .glb.",
)
@click.option(
    "--targets",
    default=None,
    metavar="N|auto",
    help="Morph targets: N from a truncated SVD of the per-frame corrections, or auto for "
    "the fewest within --tol [default: one per frame].",
)
@click.option(
    "--tol",
    type=float,
    default=None,
    help="Worst vertex error --targets auto may leave, in rig units "
    "[default: 1e-4 of the rig's size].",
)
@click.option("--force", is_flag=True, help="Replace OUT if it exists.")
def command(rig, anim, spec, out, as_gltf, targets, tol, force):
    """Export the animation ANIM on RIG, as a method computes it, to a glTF file.

    The rig's parts become one skinned mesh (4 joints per vertex), its bones
    nodes with their bind transforms, the animation's bone channels glTF
    samplers at every frame, and the method's correction over LBS morph
    targets in rest space with a weights track, so that a glTF runtime plays
    the method's frames. Reports the targets used, the worst error and the
    file size on stderr.
    """
    from ccm_cli import exporters

    report = exporters.export(
        rig,
        anim,
        out,
        spec=spec,
        gltf=as_gltf,
        targets=exporters.parse_targets(targets),
        tol=tol,
        force=force,
        warn=warn,
    )
    click.echo(f"ccm: {report.summary(spec)}", err=True)
