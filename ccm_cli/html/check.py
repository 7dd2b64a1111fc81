"""The page of ``ccm check --html REPORT.html``: for each differing frame, the
baseline, the output and their difference amplified (changed pixels in
magenta, scaled so the largest change is full strength), side by side and
largest difference first, with the vertices that moved most; identical files
collapsed; a moved view box said once at the top. Pictures are embedded as
``data:`` URIs, so the page is one file; at most `MAX_FIGURES` frames get
pictures, the rest a line of the table."""

from __future__ import annotations

import base64
import re
from collections import defaultdict
from xml.sax.saxutils import escape

import numpy as np

from ccm_cli import html
from ccm_cli.check.compare import amplified

#: Differing frames shown with pictures, largest first; the rest are listed.
MAX_FIGURES = 60
#: Vertices listed per frame, farthest moved first.
MAX_ROWS = 12
#: Identical files listed by name (the rest counted).
MAX_IDENTICAL = 2000
_FRAME = re.compile(r"frame_(\d+)\.(png|svg|csv)$")


def _uri(mime: str, data: bytes) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _vertex_rows(base_csv: bytes, out_csv: bytes):
    """``(rows, worst)``: the vertices farthest moved, as table cells."""
    from ccm_cli.check.compare import _parse_vertex_csv, _split_key

    _, keys_b, xy_b = _parse_vertex_csv(base_csv)
    _, keys_o, xy_o = _parse_vertex_csv(out_csv)
    if keys_b != keys_o:
        return [], None, None
    dist = np.hypot(*(xy_o - xy_b).T)
    order = np.argsort(-dist, kind="stable")[:MAX_ROWS]
    rows = []
    for i in order.tolist():
        if not dist[i] > 0:
            break
        part, vertex = _split_key(keys_o[i])
        rows.append((part, vertex, *xy_b[i].tolist(), *xy_o[i].tolist(), float(dist[i])))
    return rows, (xy_b, xy_o), float(dist.max()) if len(dist) else 0.0


def _points_svg(xy_b: np.ndarray, xy_o: np.ndarray, side: int = 360) -> str:
    """Both frames' vertices (baseline grey, output red) and their moves,
    lengthened to be seen, as inline SVG."""
    both = np.concatenate([xy_b, xy_o])
    lo, hi = both.min(axis=0), both.max(axis=0)
    extent = float(max((hi - lo).max(), 1e-12))
    scale = (side - 20) / extent
    dist = np.hypot(*(xy_o - xy_b).T)
    gain = max(1.0, 0.06 * extent / float(dist.max())) if dist.max() > 0 else 1.0

    def to_px(p):
        return 10 + (p[:, 0] - lo[0]) * scale, side - 10 - (p[:, 1] - lo[1]) * scale

    bx, by = to_px(xy_b)
    ox, oy = to_px(xy_b + (xy_o - xy_b) * gain)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{side}" height="{side}">']
    parts.append(f'<rect width="{side}" height="{side}" fill="#fff"/>')
    for x, y in zip(bx.tolist(), by.tolist(), strict=True):
        parts.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="1.6" fill="#999"/>')
    for i in np.flatnonzero(dist > 0).tolist():
        parts.append(
            f'<line x1="{bx[i]:.1f}" y1="{by[i]:.1f}" x2="{ox[i]:.1f}" y2="{oy[i]:.1f}" '
            'stroke="#e600a0" stroke-width="1.4"/>'
            f'<circle cx="{ox[i]:.1f}" cy="{oy[i]:.1f}" r="2" fill="#e600a0"/>'
        )
    parts.append("</svg>")
    return "".join(parts), gain


def _table(head, rows) -> str:
    out = ["<table><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _num(x) -> str:
    return f"{x:.6g}" if isinstance(x, float) else str(x)


def findings(report) -> tuple[list, list]:
    """``(frames, others)``: the differing frames as ``(group, frame, {kind:
    FileResult})``, largest difference first (the farthest a vertex moved,
    then the RMS of the pictures), and the other differing files. Frames that
    differ by a moved view box alone are left out (one note says it)."""
    frames: dict = defaultdict(dict)
    others = []
    for r in report.failures:
        match = _FRAME.search(r.path)
        if match and r.group != "(top level)":
            if r.cause == "view":
                continue
            frames[(r.group, int(match.group(1)))][r.kind] = r
        else:
            others.append(r)

    def size(item):
        (group, frame), kinds = item
        csv = kinds.get("vertices")
        distance = csv.worst if csv is not None and csv.worst is not None else -1.0
        rms = kinds["png"].worst if "png" in kinds and kinds["png"].worst is not None else -1.0
        return (-distance, -rms, group, frame)

    ordered = sorted(frames.items(), key=size)
    return [(g, f, kinds) for (g, f), kinds in ordered], others


def _figure(report, group: str, frame: int, kinds: dict) -> str:
    from pathlib import Path

    from ccm_cli.check.compare import load_image_pair
    from ccm_cli.check.tree import _read
    from ccm_cli.render import encode_png

    base, out = Path(report.baseline), Path(report.output)
    any_result = next(iter(kinds.values()))
    stem = any_result.path.rsplit(".", 1)[0]
    lines = [f'<div class="finding" data-group="{escape(group)}" data-frame="{frame}">']
    what = "; ".join(f"{escape(r.name)}: {escape(r.message)}" for r in kinds.values())
    lines.append(f"<h3>{escape(group)}/ frame {frame}</h3><p class='sub'>{what}</p>")
    figures = []
    png = kinds.get("png")
    if png is not None and png.status == "differ":
        data_b, data_o = _read(base / png.path), _read(out / png.path)
        try:
            img_b, img_o = load_image_pair(data_b, data_o)
        except ValueError:
            img_b = img_o = None
        if img_b is not None and img_b.shape == img_o.shape:
            diff, gain = amplified(img_b, img_o)
            width = max(img_b.shape[1], 360)
            for caption, uri in (
                ("baseline", _uri("image/png", data_b)),
                ("output", _uri("image/png", data_o)),
                (
                    f"difference, amplified x{gain:.3g} (changed pixels in magenta)",
                    _uri("image/png", encode_png(diff)),
                ),
            ):
                figures.append(
                    f'<figure><img alt="{escape(caption)}" src="{uri}" style="width:{width}px">'
                    f"<figcaption>{escape(caption)}</figcaption></figure>"
                )
        else:
            figures.append(f"<p>{escape(png.message)}</p>")
    csv = kinds.get("vertices")
    csv_path = stem + ".csv"
    rows, pair, worst = [], None, None
    if (base / csv_path).is_file() and (out / csv_path).is_file():
        try:
            rows, pair, worst = _vertex_rows(_read(base / csv_path), _read(out / csv_path))
        except ValueError:
            rows = []
    if not figures and pair is not None:
        svg, gain = _points_svg(*pair)
        figures.append(
            f"<figure>{svg}<figcaption>vertices: baseline grey, output magenta, moves "
            f"lengthened x{gain:.3g}</figcaption></figure>"
        )
    svg_result = kinds.get("svg")
    if not figures and svg_result is not None:
        for caption, root in (("baseline", base), ("output", out)):
            uri = _uri("image/svg+xml", _read(root / svg_result.path))
            figures.append(
                f'<figure><img alt="{caption}" src="{uri}"><figcaption>{caption}</figcaption>'
                "</figure>"
            )
    if figures:
        lines.append('<div class="triple">' + "".join(figures) + "</div>")
    if rows:
        head = ["part", "vertex", "baseline x", "baseline y", "output x", "output y", "moved"]
        lines.append(_table(head, [[_num(c) for c in row] for row in rows]))
    elif csv is None and worst == 0.0:
        lines.append("<p class='sub'>its vertex CSV matches: the picture changed, not the rig</p>")
    lines.append("</div>")
    return "\n".join(lines)


def report_page(report) -> bytes:
    """The whole page of a `check.report.CheckReport`."""
    frames, others = findings(report)
    total, failed = len(report.results), len(report.failures)
    identical = [r for r in report.results if r.status == "match"]
    body = [
        f"<h1>ccm check: {'no differences' if report.ok else f'{failed} of {total} files differ'}"
        "</h1>",
        f"<p class='sub'>baseline {escape(report.baseline)}<br>output {escape(report.output)}"
        f"<br>tolerance: --tol {report.tolerance.tol:g} --rtol {report.tolerance.rtol:g} "
        f"--tol-rms {report.tolerance.tol_rms:g}</p>",
    ]
    for line in report.notes():
        body.append(f'<p class="note view-note">{escape(line)}</p>')
    groups = [
        (
            g.name,
            g.files,
            g.differ,
            ", ".join(f"{v:.3g} {u}" for u, v in sorted(g.worst.items())) or "-",
        )
        for g in report.groups()
    ]
    body.append(_table(["folder", "files", "differ", "worst"], groups))
    body.append(f"<h2>Differing frames ({len(frames)}), largest difference first</h2>")
    if frames:
        body.append(
            '<p><label>filter <input id="filter" type="search" placeholder="folder or frame">'
            '</label> <span id="shown"></span></p>'
        )
    for k, (group, frame, kinds) in enumerate(frames):
        if k < MAX_FIGURES:
            body.append(_figure(report, group, frame, kinds))
    if len(frames) > MAX_FIGURES:
        rest = [
            (f"{g}/ frame {f}", "; ".join(f"{r.name}: {r.message}" for r in kinds.values()))
            for g, f, kinds in frames[MAX_FIGURES:]
        ]
        body.append(f"<h2>{len(rest)} more differing frames (no pictures)</h2>")
        body.append(_table(["frame", "what differs"], rest))
    if others:
        body.append("<h2>Other differing files</h2>")
        body.append(_table(["file", "what differs"], [(r.path, r.message) for r in others]))
    body.append(
        f"<details id='identical'><summary>{len(identical)} files identical (within the "
        "tolerance)</summary>"
        + "<br>".join(escape(r.path) for r in identical[:MAX_IDENTICAL])
        + (
            f"<br>... and {len(identical) - MAX_IDENTICAL} more"
            if len(identical) > MAX_IDENTICAL
            else ""
        )
        + "</details>"
    )
    data = {"findings": len(frames), "ok": report.ok, "notes": report.notes()}
    title = "ccm check: " + ("ok" if report.ok else f"{failed} files differ")
    return html.page(title, data, "check.js", body="\n".join(body))
