"""Triangles for every part: the rig's own (docs/method.md §7.4), else a constrained
Delaunay triangulation of its outline by GEOS (`shapely.constrained_delaunay_triangles`).

GEOS keeps every outline vertex, collinear ones included (an outline's
straight runs are where the free vertices of CCM sit; ear clippers such as
earcut drop them as redundant corners, and a vertex in no triangle does not
belong to the mesh an engine draws). Triangles are turned counter-clockwise
in the bind pose, so the mesh faces +z, towards a viewer looking down -z.
"""

from __future__ import annotations

import numpy as np

from ccm_cli.errors import InputError
from ccm_cli.model import RigData


def counter_clockwise(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """``triangles`` (T, 3) with each clockwise one's last two corners swapped."""
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3).copy()
    if not len(tris):
        return tris
    a, b, c = (points[tris[:, k]] for k in range(3))
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    flip = cross < 0
    tris[flip, 1], tris[flip, 2] = tris[flip, 2].copy(), tris[flip, 1].copy()
    return tris


def triangulate_outline(outline: np.ndarray, *, name: str, file: str | None = None) -> np.ndarray:
    """A constrained Delaunay triangulation of a closed outline (n, 2),
    as index triples (T, 3) into it.

    Raises
    ------
    InputError
        when the outline is not a simple polygon (GEOS finds no triangulation).
    """
    import shapely

    polygon = shapely.Polygon(outline)
    try:
        result = shapely.constrained_delaunay_triangles(polygon)
    except shapely.errors.GEOSException as exc:
        raise InputError(
            f"part {name!r} has no triangles and its outline cannot be triangulated "
            f"({exc}); expected a simple outline, or triangles in the rig",
            file=file,
        ) from None
    index: dict = {}
    for i, point in enumerate(map(tuple, outline)):
        index.setdefault(point, i)  # a repeated point: its first vertex
    tris = []
    for triangle in shapely.get_parts(result):
        corners = shapely.get_coordinates(triangle)[:3]
        tris.append([index[tuple(c)] for c in corners])
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def part_triangles(rig: RigData) -> tuple[list, list]:
    """Per part, its triangles (T, 3), counter-clockwise; and warnings about
    vertices left in no triangle."""
    out, warnings = [], []
    for part in rig.parts:
        points = rig.rest[part.vertices]
        if len(part.triangles):
            tris = part.triangles
        else:
            tris = triangulate_outline(points[: part.n_outline], name=part.name, file=rig.file)
        tris = counter_clockwise(points, tris)
        unused = part.n - len(np.unique(tris))
        if unused:
            warnings.append(
                f"part {part.name!r}: {unused} of its {part.n} vertices are in no triangle "
                "(repeated outline points, or interior vertices of a part without triangles); "
                "they are exported but not drawn"
            )
        out.append(tris)
    return out, warnings
