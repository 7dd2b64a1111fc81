"""Size limits on inputs, so that an absurd file is refused with one clear line
instead of exhausting memory or time on a render farm.

Each limit has a default that no real rig or animation comes near, and an
environment variable that raises (or lowers) it for the run: the refusal says
both, as in ``anim.json: duration: 20000000 frames, over the limit of 1000000;
set CCM_MAX_FRAMES to raise it``. The variables are read when a check runs, not
at import, so a test or a wrapper script can set them per call.

The checks themselves live where the data is read (`formats`, `check`): the
file size before JSON parsing, counts and magnitudes after it, before the
engine builds its arrays; a PNG's pixels before it is decoded.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from ccm_cli.errors import UsageError


@dataclass(frozen=True)
class Limit:
    """One limit: its environment variable, default and the unit it counts.

    Attributes
    ----------
    env : str, the environment variable that overrides the default
    default : int or float
    unit : str, what is counted, plural ("frames", "vertices")
    integer : bool, whether the limit is a whole number
    """

    env: str
    default: float
    unit: str
    integer: bool = True

    def value(self) -> float:
        """The limit in force: the environment variable if set, else the default."""
        text = os.environ.get(self.env, "").strip()
        if not text:
            return self.default
        try:
            value = int(text) if self.integer else float(text)
        except ValueError:
            value = None
        if value is None or not (math.isfinite(value) and value > 0):
            kind = "a whole number > 0" if self.integer else "a number > 0"
            raise UsageError(f"environment variable {self.env}={text!r}: expected {kind}")
        return value

    def exceeded(self, amount: float) -> bool:
        """Whether ``amount`` (possibly inf) is over the limit."""
        return not amount <= self.value()

    def message(self, amount, *, shown: str | None = None) -> str:
        """``20000000 frames, over the limit of 1000000; set CCM_MAX_FRAMES to raise it``.

        ``shown`` replaces the default rendering of ``amount`` and its unit.
        """
        what = shown if shown is not None else f"{_show(amount)} {self.unit}".rstrip()
        unit = f" {self.unit}" if self.unit in _UNIT_AFTER_LIMIT else ""
        return f"{what}, over the limit of {_show(self.value())}{unit}; {self.advice}"

    @property
    def advice(self) -> str:
        """``set CCM_MAX_FRAMES to raise it``: how a refusal ends."""
        return f"set {self.env} to raise it"


_UNIT_AFTER_LIMIT = ("MB",)


def _show(x) -> str:
    if isinstance(x, int):
        return str(x)
    x = float(x)
    if not math.isfinite(x):
        return "more than 1e308"
    if x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return f"{x:.6g}"


#: Bytes of one input file, in MB (1e6 bytes): a JSON input, checked before
#: parsing, and every file `ccm check` reads, checked before reading.
FILE_MB = Limit("CCM_MAX_FILE_MB", 256, "MB", integer=False)
#: Vertices of a rig, outline and interior, over all parts.
VERTICES = Limit("CCM_MAX_VERTICES", 1_000_000, "vertices")
#: Bones of a rig.
BONES = Limit("CCM_MAX_BONES", 10_000, "bones")
#: Vertices times bones: the engine holds dense (vertices, bones) weight arrays.
WEIGHTS = Limit("CCM_MAX_WEIGHTS", 50_000_000, "weight entries (vertices × bones)")
#: Named poses of a rig (each sample pose is a row and column of the RBF system).
POSES = Limit("CCM_MAX_POSES", 1_000, "named poses")
#: Frames of an animation, ``floor(duration · fps + 0.5) + 1``.
FRAMES = Limit("CCM_MAX_FRAMES", 1_000_000, "frames")
#: Absolute value of any number in a rig or animation file. Coordinates beyond
#: it leave no headroom for products and view boxes in float64.
MAGNITUDE = Limit("CCM_MAX_MAGNITUDE", 1e9, "", integer=False)

#: Pixels of one PNG `ccm check` compares, read from its header before it is
#: decoded: 100 Mpx is 12 times a 4K frame (3840 x 2160) and 3 times an 8K one;
#: a pair at the limit takes about 2.5 GB to compare.
PIXELS = Limit("CCM_MAX_PIXELS", 100_000_000, "pixels")

ALL = (FILE_MB, VERTICES, BONES, WEIGHTS, POSES, FRAMES, MAGNITUDE, PIXELS)
