"""Self-contained HTML pages: ``OUT/index.html`` of ``ccm compare`` (and
``ccm deform --html``), and the report of ``ccm check --html``.

A page is one file that opens by double-click (``file://``) and works offline:
its script and style are inlined from the files beside this module
(`compare.js`, `check.js`, `page.css`), and its data is one JSON object in a
``<script type="application/json">`` element, never fetched. Vertex positions
travel as 16-bit integers on a grid of 1/65000 of the drawn box (base64), far
below a pixel at any size a page is drawn at; the page is bounded in size by
keeping every k-th frame (`PAGE_VERTEX_FRAMES`), and says so when it does.
"""

from __future__ import annotations

import base64
import json
import math
from importlib import resources

import numpy as np

#: Vertex-frames (methods x frames x vertices) a page holds at most: ~16 MB
#: of positions, ~21 MB as base64. Longer runs keep every k-th frame.
PAGE_VERTEX_FRAMES = 4_000_000
#: Grid steps of the 16-bit positions across the drawn box.
GRID = 65000


def asset(name: str) -> str:
    """The text of a file shipped beside this module."""
    return resources.files(__name__).joinpath(name).read_text(encoding="utf-8")


def stride(count: int, methods: int, vertices: int, *, budget: int | None = None) -> int:
    """Keep every k-th frame so that methods x frames x vertices fits ``budget``
    (default `PAGE_VERTEX_FRAMES`)."""
    budget = PAGE_VERTEX_FRAMES if budget is None else budget
    per_frame = max(1, methods * vertices)
    return max(1, math.ceil(count * per_frame / budget))


def ordinal(k: int) -> str:
    """``1st``, ``2nd``, ``3rd``, ``4th``, ``11th``, ``22nd``."""
    if 10 <= k % 100 <= 20:
        return f"{k}th"
    return f"{k}{ {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th') }"


def quantize(points: np.ndarray, box) -> tuple[str, list, list]:
    """``(base64 of int16 little-endian, origin, step)``: ``points`` (..., 2) on
    a `GRID` over ``box`` (x0, y0, x1, y1), read back as ``origin + q * step``."""
    x0, y0, x1, y1 = (float(v) for v in box)
    origin = [(x0 + x1) / 2.0, (y0 + y1) / 2.0]
    step = [max(x1 - x0, 1e-12) / GRID, max(y1 - y0, 1e-12) / GRID]
    q = np.rint((np.asarray(points, dtype=np.float64) - origin) / step)
    q = np.clip(q, -32767, 32767).astype("<i2")
    return base64.b64encode(q.tobytes()).decode("ascii"), origin, step


def embed(data: dict) -> str:
    """JSON safe inside a ``<script>`` element (no ``</`` can end it early)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False, sort_keys=True)
    return text.replace("</", "<\\/").replace("<!--", "\\u003c!--")


def page(title: str, data: dict, script: str, *, body: str = "") -> bytes:
    """One self-contained HTML page: ``data`` embedded, ``script`` (an asset
    name) and the shared style inlined; ``body``, HTML already escaped, in
    the page's ``#app`` (else the script draws it)."""
    from xml.sax.saxutils import escape

    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{escape(title)}</title>\n"
        f"<style>\n{asset('page.css')}</style>\n</head>\n<body>\n"
        + (
            f'<div id="app">{body}</div>\n'
            if body
            else '<div id="app"><p class="noscript">This page draws with JavaScript; '
            "open it in a browser with scripts allowed.</p></div>\n"
        )
        + f'<script type="application/json" id="ccm-data">{embed(data)}</script>\n'
        f"<script>\n{asset(script)}</script>\n</body>\n</html>\n"
    ).encode()


def finite_or_none(values) -> list:
    """Numbers for JSON: NaN and infinities as null."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]
