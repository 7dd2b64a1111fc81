"""How a rig's vertices sit in the flat arrays the engine produces.

Every method returns positions of shape ``(F, n, 2)`` for all vertices of all
parts: parts in rig order, within a part the outline vertices first, then the
interior ones (the vertex CSV order of the README's Commands). `PartLayout` says where each
part lives in that array; `kinds` says what role each vertex plays, for drawing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Vertex roles (``kinds`` arrays, shape ``(n,)`` int8).
RIGID = 0  #: an outline vertex bound to one bone (fixed, moved by LBS)
FREE = 1  #: an outline vertex placed on the cardinal spline by CCM
CLUSTER = 2  #: a control-cluster vertex (fixed, corrected by samples)
INTERIOR = 3  #: an interior mesh vertex (docs/method.md §7.4)


@dataclass(frozen=True)
class PartLayout:
    """One part's slice of the flat vertex array.

    Attributes
    ----------
    name : str
    start : int
        Index of the part's first vertex in the flat ``(n, 2)`` array.
    n_outline, n_interior : int
    triangles : (T, 3) int
        Index triples within the part (outline first, then interior), empty
        when the part is filled by its outline alone.
    """

    name: str
    start: int
    n_outline: int
    n_interior: int = 0
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    @property
    def n(self) -> int:
        return self.n_outline + self.n_interior

    @property
    def outline(self) -> slice:
        return slice(self.start, self.start + self.n_outline)

    @property
    def interior(self) -> slice:
        return slice(self.start + self.n_outline, self.start + self.n)

    @property
    def vertices(self) -> slice:
        return slice(self.start, self.start + self.n)
