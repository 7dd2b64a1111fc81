"""Baseline comparison for `ccm check` (SPEC §5): is an output tree the same as
a baseline tree, within tolerances, file by file?

Each file kind is compared by what it means, not by its bytes (byte-identical
files are equal without parsing them): vertex CSVs and ``.npy`` arrays by the
Euclidean distance each vertex moved (absolute ``tol`` plus relative ``rtol``
per coordinate, as ``numpy.isclose``); PNGs by the RMS over all pixel channels in
0-255 units, exactly as ``matplotlib.testing.compare.calculate_rms`` computes it,
so a ``tol_rms`` means what it means in pytest-mpl; SVGs by their element
structure and every number in their geometry; other CSVs (``metrics.csv``) cell
by cell. The ``compare_*`` functions take the two files' bytes and return a
`Comparison`; `compare_trees` walks both trees, and `plan_update` /
`apply_update` replace a baseline by an output, atomically file by file.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import time
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli import files
from ccm_cli.errors import InputError, OutputError, UsageError

#: The vertex CSV header (SPEC §5).
VERTEX_HEADER = "part,vertex,x,y"
#: Group name for files at the top of a tree (metrics.csv, manifest.json, ...).
TOP = "(top level)"
#: Units of a file's worst difference.
DISTANCE = "distance"  # Euclidean distance a vertex moved
RMS = "RMS"  # RMS over pixel channels, 0-255
ABS = "abs"  # absolute difference of one number (SVG geometry, metrics cells)
#: SVG attributes whose numbers are geometry, compared within the tolerance.
SVG_GEOMETRY = frozenset(
    "d points x y x1 y1 x2 y2 cx cy r rx ry width height transform viewBox".split()
)
#: Statuses of a `FileResult`; the last three are failures.
MATCH, SKIPPED, DIFFER, MISSING, EXTRA = "match", "skipped", "differ", "missing", "extra"
FAILED = frozenset({DIFFER, MISSING, EXTRA})
#: matplotlib's `save_diff_image` scales differences by this to make them visible.
DIFF_GAIN = 10

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_SEPARATORS = re.compile(r"[\s,]+")
_FRAME = re.compile(r"frame_(\d+)")
_SHARD = re.compile(r"vertices_(\d+)-(\d+)\.npy$")


@dataclass(frozen=True)
class Tolerance:
    """How far an output may be from its baseline and still match.

    A coordinate ``a`` (output) matches ``b`` (baseline) when
    ``|a - b| <= tol + rtol * |b|``; an image matches when its RMS difference is
    at most ``tol_rms`` (0: pixel-identical).
    """

    tol: float = 1e-6
    rtol: float = 0.0
    tol_rms: float = 0.0


@dataclass
class Comparison:
    """What comparing two files found.

    Attributes
    ----------
    equal : bool
    worst : float or None
        The largest difference seen (in `unit`), also when within tolerance;
        None when the files could not be compared number by number.
    unit : str or None
    message : str
        One line saying what differs (empty when equal).
    location : dict
        Where the worst difference is: ``frame``, ``part``, ``vertex``, ...
    diff_image : (h, w, c) uint8 or None
        For PNGs that differ, the visible difference (matplotlib's style).
    """

    equal: bool
    worst: float | None = None
    unit: str | None = None
    message: str = ""
    location: dict = field(default_factory=dict)
    diff_image: np.ndarray | None = None


@dataclass
class FileResult:
    """One file of the union of both trees, as `compare_trees` judged it."""

    path: str  # relative to the tree roots, with "/" separators
    status: str
    kind: str
    worst: float | None = None
    unit: str | None = None
    message: str = ""
    location: dict = field(default_factory=dict)
    diff_image: str | None = None
    seconds: float = 0.0

    @property
    def group(self) -> str:
        """The method folder the file lies in (`TOP` for top-level files)."""
        head, sep, _ = self.path.partition("/")
        return head if sep else TOP

    @property
    def name(self) -> str:
        """The path within its method folder."""
        head, sep, rest = self.path.partition("/")
        return rest if sep else head

    @property
    def failed(self) -> bool:
        return self.status in FAILED


@dataclass
class GroupSummary:
    """One method folder: how many files, how many differ, the worst per unit."""

    name: str
    files: int
    differ: int
    worst: dict[str, float]
    only_in: str | None = None  # "baseline" / "output" when on one side only


@dataclass
class CheckReport:
    """Everything `compare_trees` found, in path order."""

    baseline: str
    output: str
    tolerance: Tolerance
    results: list[FileResult]
    diff_dir: str | None = None  # where diff images went, if any was written
    seconds: float = 0.0

    @property
    def failures(self) -> list[FileResult]:
        return [r for r in self.results if r.failed]

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def skipped(self) -> list[FileResult]:
        return [r for r in self.results if r.status == SKIPPED]

    def groups(self) -> list[GroupSummary]:
        """Per method folder, sorted, top-level files last."""
        by_group: dict[str, list[FileResult]] = {}
        for result in self.results:
            by_group.setdefault(result.group, []).append(result)
        summaries = []
        for name in sorted(by_group, key=lambda g: (g == TOP, g)):
            results = by_group[name]
            worst: dict[str, float] = {}
            for r in results:
                if r.worst is not None and r.unit is not None:
                    worst[r.unit] = max(worst.get(r.unit, 0.0), r.worst)
            statuses = {r.status for r in results}
            only_in = None
            if name != TOP and statuses == {MISSING}:
                only_in = "baseline"
            elif name != TOP and statuses == {EXTRA}:
                only_in = "output"
            summaries.append(
                GroupSummary(name, len(results), sum(r.failed for r in results), worst, only_in)
            )
        return summaries

    def to_json(self) -> dict:
        """A machine-readable report (``--report``)."""
        return {
            "format": "ccm-check-report",
            "version": 1,
            "baseline": self.baseline,
            "output": self.output,
            "ok": self.ok,
            "tolerance": {
                "tol": self.tolerance.tol,
                "rtol": self.tolerance.rtol,
                "tol_rms": self.tolerance.tol_rms,
            },
            "diff_dir": self.diff_dir,
            "summary": {
                "files": len(self.results),
                "differ": len(self.failures),
                "skipped": len(self.skipped),
            },
            "groups": [
                {
                    "name": g.name,
                    "files": g.files,
                    "differ": g.differ,
                    "worst": {unit: _json_number(v) for unit, v in g.worst.items()},
                    "only_in": g.only_in,
                }
                for g in self.groups()
            ],
            "files": [
                {
                    "path": r.path,
                    "group": r.group,
                    "kind": r.kind,
                    "status": r.status,
                    "worst": _json_number(r.worst),
                    "unit": r.unit,
                    "message": r.message,
                    "location": r.location,
                    "diff_image": r.diff_image,
                }
                for r in self.results
            ],
        }

    def to_junit(self) -> bytes:
        """JUnit XML (``--junit``): one test suite per method folder, one test
        case per file (classname = folder, name = file within it)."""
        suites = ET.Element("testsuites", name="ccm check")
        by_group: dict[str, list[FileResult]] = {}
        for result in self.results:
            by_group.setdefault(result.group, []).append(result)
        total_failures = 0
        for group in sorted(by_group, key=lambda g: (g == TOP, g)):
            results = by_group[group]
            failures = sum(r.failed for r in results)
            total_failures += failures
            suite = ET.SubElement(
                suites,
                "testsuite",
                name=group,
                tests=str(len(results)),
                failures=str(failures),
                errors="0",
                skipped=str(sum(r.status == SKIPPED for r in results)),
                time=f"{sum(r.seconds for r in results):.6f}",
            )
            for r in results:
                case = ET.SubElement(
                    suite, "testcase", classname=group, name=r.name, time=f"{r.seconds:.6f}"
                )
                if r.failed:
                    failure = ET.SubElement(case, "failure", message=r.message, type=r.status)
                    details = [f"{r.path}: {r.message}"]
                    if r.diff_image:
                        details.append(f"diff image: {r.diff_image}")
                    failure.text = "\n".join(details)
                elif r.status == SKIPPED:
                    ET.SubElement(case, "skipped", message=r.message)
        suites.set("tests", str(len(self.results)))
        suites.set("failures", str(total_failures))
        suites.set("errors", "0")
        ET.indent(suites)
        return ET.tostring(suites, encoding="utf-8", xml_declaration=True) + b"\n"


# --------------------------------------------------------------------------
# Comparing two files' contents


def compare_vertex_csv(baseline: bytes, output: bytes, tolerance: Tolerance) -> Comparison:
    """Vertex CSVs (header ``part,vertex,x,y``): same rows, each vertex within
    the tolerance; the worst is the largest Euclidean distance a vertex moved.

    Raises ValueError when a file is not a readable vertex CSV.
    """
    header_b, keys_b, xy_b = _parse_vertex_csv(baseline)
    header_o, keys_o, xy_o = _parse_vertex_csv(output)
    if header_b != header_o:
        return Comparison(False, message=f"header {header_o!r}, baseline {header_b!r}")
    if keys_b != keys_o:
        return Comparison(False, message=_describe_rows(keys_b, keys_o))
    dist, beyond = _vertex_distances(xy_b, xy_o, tolerance)
    if not beyond.any():
        return Comparison(True, worst=_max(dist), unit=DISTANCE)
    i = int(np.argmax(np.where(beyond, dist, -1.0)))
    part, vertex = _split_key(keys_o[i])
    return Comparison(
        False,
        worst=float(dist[i]),
        unit=DISTANCE,
        message=f"part {part} vertex {vertex} moved {_fmt(dist[i])}"
        f" ({int(beyond.sum())} of {len(dist)} vertices beyond tolerance)",
        location={"part": part, "vertex": vertex},
    )


def compare_npy(
    baseline: bytes, output: bytes, tolerance: Tolerance, *, first_frame: int = 0
) -> Comparison:
    """``.npy`` arrays: same shape and dtype, values within the tolerance. For
    vertex arrays ``(frames, vertices, 2)`` the worst is the largest distance a
    vertex moved, located by frame (counted from `first_frame`) and vertex.

    Raises ValueError when a file is not a readable ``.npy`` array.
    """
    a_b = np.load(io.BytesIO(baseline), allow_pickle=False)
    a_o = np.load(io.BytesIO(output), allow_pickle=False)
    if a_b.shape != a_o.shape:
        return Comparison(False, message=f"shape {a_o.shape}, baseline {a_b.shape}")
    if a_b.dtype != a_o.dtype:
        return Comparison(False, message=f"dtype {a_o.dtype}, baseline {a_b.dtype}")
    if a_b.dtype.kind not in "iuf" or a_b.size == 0:
        equal = bool(np.array_equal(a_b, a_o))
        return Comparison(equal, message="" if equal else "array contents differ")
    a_b = a_b.astype(np.float64)
    a_o = a_o.astype(np.float64)
    vertex_array = a_b.ndim >= 2 and a_b.shape[-1] == 2
    if vertex_array:
        points_b, points_o = a_b.reshape(-1, 2), a_o.reshape(-1, 2)
        dist, beyond = _vertex_distances(points_b, points_o, tolerance)
        shape, unit, what = a_b.shape[:-1], DISTANCE, "positions"
    else:
        dist, beyond = _number_differences(a_b.ravel(), a_o.ravel(), tolerance)
        shape, unit, what = a_b.shape, ABS, "values"
    if not beyond.any():
        return Comparison(True, worst=_max(dist), unit=unit)
    flat = int(np.argmax(np.where(beyond, dist, -1.0)))
    index = tuple(int(i) for i in np.unravel_index(flat, shape))
    if vertex_array and len(index) == 2:
        location = {"frame": first_frame + index[0], "vertex": index[1]}
        where = f"frame {location['frame']} vertex {index[1]} moved"
    else:
        location = {"index": list(index)}
        where = f"index {list(index)} differs by"
    return Comparison(
        False,
        worst=float(dist[flat]),
        unit=unit,
        message=f"{where} {_fmt(dist[flat])}"
        f" ({int(beyond.sum())} of {dist.size} {what} beyond tolerance)",
        location=location,
    )


def compare_png(baseline: bytes, output: bytes, tolerance: Tolerance) -> Comparison:
    """PNGs: same size, RMS difference at most ``tol_rms``. The RMS runs over
    all channels of all pixels in 0-255 units, with RGBA images compared as
    RGB when both are fully opaque (as ``matplotlib.testing.compare``).

    Raises ValueError when a file is not a readable image.
    """
    img_b, img_o = load_image_pair(baseline, output)
    if img_b.shape[:2] != img_o.shape[:2]:
        (hb, wb), (ho, wo) = img_b.shape[:2], img_o.shape[:2]
        return Comparison(False, message=f"image size {wo}x{ho}, baseline {wb}x{hb}")
    delta = img_o.astype(np.int16) - img_b.astype(np.int16)
    rms = float(np.sqrt(np.mean(delta.astype(np.float64) ** 2)))
    if rms <= tolerance.tol_rms:
        return Comparison(True, worst=rms, unit=RMS)
    changed = np.any(delta != 0, axis=2)
    ys, xs = np.nonzero(changed)
    diff = np.clip(np.abs(delta) * DIFF_GAIN, 0, 255).astype(np.uint8)
    if diff.shape[2] == 4:
        diff[..., 3] = 255
    return Comparison(
        False,
        worst=rms,
        unit=RMS,
        message=f"RMS {_fmt(rms)} over {int(changed.sum())} changed pixels in"
        f" x {xs.min()}..{xs.max()}, y {ys.min()}..{ys.max()}",
        location={"box": [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())]},
        diff_image=diff,
    )


def load_image_pair(baseline: bytes, output: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Decode two PNGs as ``(h, w, 3)`` or, when either has any transparency,
    ``(h, w, 4)`` uint8 arrays."""
    from PIL import Image

    images = []
    for data in (baseline, output):
        with Image.open(io.BytesIO(data)) as img:
            img.load()
            images.append(img.convert("RGBA"))
    opaque = all(img.getextrema()[3][0] == 255 for img in images)
    arrays = [np.asarray(img.convert("RGB") if opaque else img) for img in images]
    return arrays[0], arrays[1]


def compare_svg(baseline: bytes, output: bytes, tolerance: Tolerance) -> Comparison:
    """SVGs by geometry: the same elements in the same order with the same
    attributes and text (whitespace aside), and every number in a geometric
    attribute (`SVG_GEOMETRY`; also any attribute that is one number) within
    the tolerance. Formatting (``1.50`` vs ``1.5``, separators) does not count.

    Raises ValueError when a file is not well-formed XML.
    """
    try:
        elems_b = list(ET.fromstring(baseline).iter())
        elems_o = list(ET.fromstring(output).iter())
    except ET.ParseError as exc:
        raise ValueError(f"not well-formed SVG: {exc}") from None
    worst = 0.0
    first = None  # (|Δ|, element label, attribute, baseline value, output value)
    n_beyond = 0
    for index, (eb, eo) in enumerate(zip(elems_b, elems_o, strict=False)):
        label = _element_label(eo, index)
        if eb.tag != eo.tag:
            return Comparison(
                False, message=f"element {index}: <{_tag(eo)}>, baseline <{_tag(eb)}>"
            )
        if set(eb.attrib) != set(eo.attrib):
            added = sorted(set(eo.attrib) - set(eb.attrib))
            removed = sorted(set(eb.attrib) - set(eo.attrib))
            return Comparison(
                False, message=f"{label}: attributes added {added}, removed {removed}"
            )
        for what, tb, to in (("text", eb.text, eo.text), ("tail text", eb.tail, eo.tail)):
            if _words(tb) != _words(to):
                return Comparison(False, message=f"{label}: {what} {to!r}, baseline {tb!r}")
        for name in sorted(eb.attrib):
            vb, vo = eb.attrib[name], eo.attrib[name]
            if vb == vo:
                continue
            numeric = name in SVG_GEOMETRY or (
                _NUMBER.fullmatch(vb.strip()) and _NUMBER.fullmatch(vo.strip())
            )
            if not numeric:
                if _words(vb) != _words(vo):
                    return Comparison(False, message=f"{label}: {name}={vo!r}, baseline {vb!r}")
                continue
            nums_b, nums_o = _numbers(vb), _numbers(vo)
            if _skeleton(vb) != _skeleton(vo) or len(nums_b) != len(nums_o):
                return Comparison(False, message=f"{label}: {name} has another form: {_clip(vo)!r}")
            delta, beyond = _number_differences(nums_b, nums_o, tolerance)
            if delta.size:
                worst = max(worst, _max(delta))
            if beyond.any():
                n_beyond += int(beyond.sum())
                k = int(np.argmax(np.where(beyond, delta, -1.0)))
                if first is None or delta[k] > first[0]:
                    first = (float(delta[k]), label, name, nums_b[k], nums_o[k])
    if len(elems_b) != len(elems_o):
        return Comparison(False, message=f"{len(elems_o)} elements, baseline {len(elems_b)}")
    if first is None:
        return Comparison(True, worst=worst, unit=ABS)
    delta, label, name, vb, vo = first
    return Comparison(
        False,
        worst=delta,
        unit=ABS,
        message=f"{label} {name}: {vo:.10g}, baseline {vb:.10g} (|Δ| {_fmt(delta)};"
        f" {_count(n_beyond, 'number')} beyond tolerance)",
        location={"element": label, "attribute": name},
    )


def compare_table_csv(baseline: bytes, output: bytes, tolerance: Tolerance) -> Comparison:
    """Other CSVs (``metrics.csv``): the same header and rows; cells that are
    numbers on both sides within the tolerance, empty cells equal only to empty
    cells, any other cell equal as text.

    Raises ValueError when a file is not UTF-8 text.
    """
    rows_b = list(csv.reader(io.StringIO(_text(baseline))))
    rows_o = list(csv.reader(io.StringIO(_text(output))))
    header_b = rows_b[0] if rows_b else []
    header_o = rows_o[0] if rows_o else []
    if header_b != header_o:
        return Comparison(False, message=f"columns {header_o}, baseline {header_b}")
    if len(rows_b) != len(rows_o):
        return Comparison(False, message=f"{len(rows_o) - 1} rows, baseline {len(rows_b) - 1}")
    worst = 0.0
    first = None
    n_beyond = 0
    for r, (row_b, row_o) in enumerate(zip(rows_b[1:], rows_o[1:], strict=True), start=1):
        if len(row_b) != len(row_o):
            return Comparison(False, message=f"row {r}: {len(row_o)} cells, baseline {len(row_b)}")
        for c, (cb, co) in enumerate(zip(row_b, row_o, strict=True)):
            if cb == co:
                continue
            column = header_o[c] if c < len(header_o) else str(c)
            where = f"row {r} ({_row_label(header_o, row_o)}) column {column}"
            fb, fo = _float(cb), _float(co)
            if fb is None or fo is None:
                return Comparison(False, message=f"{where}: {co!r}, baseline {cb!r}")
            delta, beyond = _number_differences(np.array([fb]), np.array([fo]), tolerance)
            worst = max(worst, _max(delta))
            if beyond[0]:
                n_beyond += 1
                if first is None or delta[0] > first[0]:
                    first = (float(delta[0]), where, cb, co, r, column)
    if first is None:
        return Comparison(True, worst=worst, unit=ABS)
    delta, where, cb, co, r, column = first
    return Comparison(
        False,
        worst=delta,
        unit=ABS,
        message=f"{where}: {co}, baseline {cb} (|Δ| {_fmt(delta)};"
        f" {_count(n_beyond, 'cell')} beyond tolerance)",
        location={"row": r, "column": column},
    )


def compare_bytes(baseline: bytes, output: bytes) -> Comparison:
    """Any other file (GIF, JSON, ...): byte for byte."""
    if baseline == output:
        return Comparison(True)
    return Comparison(
        False, message=f"contents differ ({len(output)} bytes, baseline {len(baseline)})"
    )


def file_kind(rel: str, baseline: bytes | None = None, output: bytes | None = None) -> str:
    """How a file is compared: ``vertices`` (vertex CSV), ``table`` (other CSV),
    ``npy``, ``png``, ``svg``, ``manifest`` (not compared) or ``bytes``; ``csv``
    for a CSV whose contents are not given."""
    name = rel.rsplit("/", 1)[-1].lower()
    if name == "manifest.json" or re.fullmatch(r"manifest_\d+-\d+\.json", name):
        return "manifest"
    suffix = name.rsplit(".", 1)[-1] if "." in name else ""
    if suffix == "csv":
        if baseline is None and output is None:
            return "csv"  # a file on one side only: not parsed
        heads = [
            d.split(b"\n", 1)[0].decode("utf-8-sig", "replace").strip()
            for d in (baseline, output)
            if d
        ]
        return "vertices" if VERTEX_HEADER in heads else "table"
    return suffix if suffix in ("npy", "png", "svg") else "bytes"


def compare_contents(
    rel: str, baseline: bytes, output: bytes, tolerance: Tolerance
) -> tuple[str, Comparison]:
    """Compare two versions of the file at `rel` by its kind; byte-identical
    contents are equal without parsing. Returns ``(kind, comparison)``.

    Raises ValueError when a file cannot be parsed as its kind.
    """
    kind = file_kind(rel, baseline, output)
    if kind == "manifest":
        return kind, Comparison(True)
    if baseline == output:
        unit = {"vertices": DISTANCE, "npy": DISTANCE, "png": RMS, "svg": ABS, "table": ABS}
        return kind, Comparison(True, worst=0.0 if kind in unit else None, unit=unit.get(kind))
    if kind == "vertices":
        comparison = compare_vertex_csv(baseline, output, tolerance)
    elif kind == "table":
        comparison = compare_table_csv(baseline, output, tolerance)
    elif kind == "npy":
        shard = _SHARD.search(rel)
        first = int(shard.group(1)) if shard else 0
        comparison = compare_npy(baseline, output, tolerance, first_frame=first)
    elif kind == "png":
        comparison = compare_png(baseline, output, tolerance)
    elif kind == "svg":
        comparison = compare_svg(baseline, output, tolerance)
    else:
        comparison = compare_bytes(baseline, output)
    return kind, comparison


# --------------------------------------------------------------------------
# Trees


def check_dirs(baseline: str | os.PathLike, output: str | os.PathLike, *, create_baseline=False):
    """Validate the two tree roots: both directories (the baseline may be
    missing when `create_baseline`), neither inside the other. Returns both,
    resolved."""
    base, out = Path(baseline).resolve(), Path(output).resolve()
    for label, given, path, may_miss in (
        ("BASELINE_DIR", baseline, base, create_baseline),
        ("OUTPUT_DIR", output, out, False),
    ):
        if not path.exists():
            if may_miss:
                continue
            raise InputError(f"{label} {str(given)!r} does not exist")
        if not path.is_dir():
            raise InputError(f"{label} {str(given)!r} is not a directory")
    if base == out:
        raise UsageError("BASELINE_DIR and OUTPUT_DIR are the same directory")
    if _inside(out, base) or _inside(base, out):
        raise UsageError(f"one tree lies inside the other: {str(base)!r} and {str(out)!r}")
    return base, out


def list_files(root: Path, *, exclude=()) -> set[str]:
    """Relative paths (with "/") of the files under `root`, leaving out hidden
    files and folders (``.gitattributes``, temp files) and anything in `exclude`
    (absolute paths of files or folders: diff images, reports)."""
    root = Path(root)
    excluded = {Path(p).resolve() for p in exclude}
    found = set()
    if not root.is_dir():
        return found

    def on_error(exc):
        raise InputError(f"cannot read folder: {exc.strerror}", file=exc.filename)

    for dirpath, dirnames, filenames in os.walk(root, onerror=on_error):
        here = Path(dirpath)
        dirnames[:] = sorted(
            d for d in dirnames if not d.startswith(".") and (here / d).resolve() not in excluded
        )
        for name in filenames:
            if name.startswith(".") or (here / name).resolve() in excluded:
                continue
            found.add((here / name).relative_to(root).as_posix())
    return found


def default_diff_dir(output: Path) -> Path:
    """Where diff images go unless ``--diff-dir`` says: a folder next to the
    output named after it (``out`` -> ``out-check-diff``)."""
    output = Path(output).resolve()
    return output.parent / f"{output.name}-check-diff"


def compare_trees(
    baseline: str | os.PathLike,
    output: str | os.PathLike,
    *,
    tolerance: Tolerance = Tolerance(),
    diff_dir: str | os.PathLike | None = None,
    exclude=(),
) -> CheckReport:
    """Compare every file of two trees.

    Missing files (in the baseline only) and extra ones (in the output only)
    are failures; so is a method folder on one side only. Diff images of
    failing PNGs go to `diff_dir` (default `default_diff_dir`), mirroring the
    tree, as ``<frame>-diff.png``; stale ones from an earlier run are removed.

    Raises InputError when a directory is missing or a file cannot be read or
    parsed, UsageError when `diff_dir` lies inside either tree.
    """
    start = time.perf_counter()
    base, out = check_dirs(baseline, output)
    diff_root = Path(diff_dir).resolve() if diff_dir is not None else default_diff_dir(out)
    for label, root in (("BASELINE_DIR", base), ("OUTPUT_DIR", out)):
        if diff_root == root or _inside(diff_root, root):
            raise UsageError(f"the diff folder {str(diff_root)!r} lies inside {label}")
    exclude = [*exclude, diff_root]
    files_b = list_files(base, exclude=exclude)
    files_o = list_files(out, exclude=exclude)
    _remove_stale_diffs(diff_root)
    results = []
    wrote_diff = False
    for rel in sorted(files_b | files_o):
        t0 = time.perf_counter()
        if rel not in files_o:
            result = FileResult(rel, MISSING, file_kind(rel), message="missing from the output")
        elif rel not in files_b:
            result = FileResult(rel, EXTRA, file_kind(rel), message="not in the baseline")
        else:
            data_b, data_o = _read(base / rel), _read(out / rel)
            try:
                kind, comparison = compare_contents(rel, data_b, data_o, tolerance)
            except (ValueError, OSError, EOFError) as exc:
                raise InputError(
                    f"cannot compare: {exc}", file=f"{base / rel} or {out / rel}"
                ) from None
            status = MATCH if comparison.equal else DIFFER
            if kind == "manifest":
                status = SKIPPED
                comparison.message = "not compared: it holds hashes of files compared themselves"
            location = dict(comparison.location)
            frame = _FRAME.search(rel)
            if frame and "frame" not in location:
                location = {"frame": int(frame.group(1)), **location}
            result = FileResult(
                rel,
                status,
                kind,
                worst=comparison.worst,
                unit=comparison.unit,
                message=comparison.message,
                location=location,
            )
            if comparison.diff_image is not None:
                target = diff_root / (rel[: -len(".png")] + "-diff.png")
                write_png(target, comparison.diff_image)
                result.diff_image = str(target)
                wrote_diff = True
        result.seconds = time.perf_counter() - t0
        results.append(result)
    return CheckReport(
        str(base),
        str(out),
        tolerance,
        results,
        diff_dir=str(diff_root) if wrote_diff else None,
        seconds=time.perf_counter() - start,
    )


# --------------------------------------------------------------------------
# Updating a baseline


@dataclass
class UpdatePlan:
    """What `apply_update` will do to the baseline (relative paths)."""

    added: list[str]
    removed: list[str]
    changed: list[str]
    unchanged: int


def plan_update(baseline: str | os.PathLike, output: str | os.PathLike) -> UpdatePlan:
    """Compare two trees byte by byte to plan replacing the baseline by the
    output. The baseline may not exist yet."""
    base, out = check_dirs(baseline, output, create_baseline=True)
    files_b, files_o = list_files(base), list_files(out)
    changed, unchanged = [], 0
    for rel in sorted(files_b & files_o):
        if _same_file(base / rel, out / rel):
            unchanged += 1
        else:
            changed.append(rel)
    return UpdatePlan(sorted(files_o - files_b), sorted(files_b - files_o), changed, unchanged)


def apply_update(baseline: str | os.PathLike, output: str | os.PathLike, plan: UpdatePlan) -> None:
    """Make the baseline a copy of the output: each added or changed file is
    written atomically (temp file + rename), removed files are deleted and
    folders left empty by that are removed."""
    base, out = check_dirs(baseline, output, create_baseline=True)
    for rel in [*plan.added, *plan.changed]:
        copy_atomic(out / rel, base / rel)
    for rel in plan.removed:
        target = base / rel
        try:
            target.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputError(f"cannot remove: {exc.strerror}", file=str(target)) from None
        parent = target.parent
        while parent != base and _inside(parent, base):
            try:
                parent.rmdir()
            except OSError:
                break
            parent = parent.parent


# --------------------------------------------------------------------------
# Writing files


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """`files.atomic_write`, making the folder first."""
    files.make_folder(Path(path).parent)
    files.atomic_write(path, data)


def copy_atomic(source: Path, target: Path) -> None:
    """Copy a file as `write_atomic` writes one."""
    files.make_folder(Path(target).parent)
    files.copy_atomic(source, target)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write an ``(h, w, 3|4)`` uint8 image as PNG, atomically."""
    from PIL import Image

    buffer = io.BytesIO()
    # Diff images are for eyes, not for baselines: fast compression is enough.
    Image.fromarray(image).save(buffer, format="PNG", compress_level=1)
    write_atomic(path, buffer.getvalue())


def write_json_report(path: str | os.PathLike, report: CheckReport) -> None:
    write_atomic(path, (json.dumps(report.to_json(), indent=2) + "\n").encode())


def write_junit_report(path: str | os.PathLike, report: CheckReport) -> None:
    write_atomic(path, report.to_junit())


# --------------------------------------------------------------------------
# Helpers


def _parse_vertex_csv(data: bytes) -> tuple[str, list[str], np.ndarray]:
    """Header, row keys (the raw ``part,vertex`` text) and ``(n, 2)`` x, y."""
    lines = _text(data).splitlines()
    if not lines:
        raise ValueError("empty file")
    keys, values = [], []
    for line in lines[1:]:
        if not line:
            continue
        # x and y are the last two cells: splitting from the right keeps any
        # quoted comma in a part name inside the key.
        rest, _, y = line.rpartition(",")
        key, _, x = rest.rpartition(",")
        keys.append(key)
        values.append(x)
        values.append(y)
    try:
        xy = np.array(values, dtype=np.float64).reshape(-1, 2)
    except ValueError as exc:
        raise ValueError(f"not a vertex CSV ({exc})") from None
    return lines[0].strip(), keys, xy


def _vertex_distances(xy_b: np.ndarray, xy_o: np.ndarray, tolerance: Tolerance):
    """Per vertex: Euclidean distance ``(n,)`` and whether x or y is beyond the
    tolerance ``(n,)``. Two NaNs are equal; NaN against a number is infinitely far."""
    delta, beyond = _number_differences(xy_b, xy_o, tolerance)
    dist = np.hypot(delta[..., 0], delta[..., 1])
    return dist, beyond.any(axis=-1)


def _number_differences(b: np.ndarray, o: np.ndarray, tolerance: Tolerance):
    """Elementwise ``|o - b|`` and whether it exceeds ``tol + rtol |b|``."""
    b = np.asarray(b, dtype=np.float64)
    o = np.asarray(o, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        delta = np.abs(o - b)
        nan_b, nan_o = np.isnan(b), np.isnan(o)
        delta = np.where(nan_b & nan_o, 0.0, delta)
        delta = np.where(nan_b ^ nan_o, np.inf, delta)
        # Equal infinities subtract to NaN: they match.
        delta = np.where(np.isnan(delta), 0.0, delta)
        beyond = delta > tolerance.tol + tolerance.rtol * np.abs(np.nan_to_num(b))
    return delta, beyond


def _describe_rows(keys_b: list[str], keys_o: list[str]) -> str:
    counts_b = Counter(_split_key(k)[0] for k in keys_b)
    counts_o = Counter(_split_key(k)[0] for k in keys_o)
    if counts_b != counts_o:
        parts = list(dict.fromkeys([*counts_b, *counts_o]))
        changes = [
            f"{p} {counts_o.get(p, 0)} vertices, baseline {counts_b.get(p, 0)}"
            for p in parts
            if counts_b.get(p, 0) != counts_o.get(p, 0)
        ]
        return "vertex rows differ: " + "; ".join(changes)
    for i, (kb, ko) in enumerate(zip(keys_b, keys_o, strict=True)):
        if kb != ko:
            return f"vertex rows differ: row {i + 1} is {ko!r}, baseline {kb!r}"
    return "vertex rows differ"  # pragma: no cover - the lists differ somewhere


def _split_key(key: str) -> tuple[str, int | str]:
    """``'arm,7'`` (or ``'"a,b",7'``) -> ``('arm', 7)``."""
    cells = next(csv.reader([key]), ["", ""])
    part = ",".join(cells[:-1]) if len(cells) > 1 else cells[0] if cells else ""
    vertex = cells[-1] if len(cells) > 1 else ""
    try:
        return part, int(vertex)
    except ValueError:
        return part, vertex


def _row_label(header: list[str], row: list[str]) -> str:
    return ", ".join(f"{h}={v}" for h, v in list(zip(header, row, strict=False))[:2])


def _element_label(elem: ET.Element, index: int) -> str:
    ident = elem.get("id")
    return (
        f"<{_tag(elem)} id={ident!r}> (element {index})"
        if ident
        else f"<{_tag(elem)}> (element {index})"
    )


def _tag(elem: ET.Element) -> str:
    tag = elem.tag if isinstance(elem.tag, str) else str(elem.tag)
    return tag.rsplit("}", 1)[-1]


def _numbers(value: str) -> np.ndarray:
    return np.array([float(m) for m in _NUMBER.findall(value)], dtype=np.float64)


def _skeleton(value: str) -> str:
    """What is left of an attribute without its numbers and separators
    (``'M 1,2 L 3 4'`` -> ``'M##L##'``)."""
    return _SEPARATORS.sub("", _NUMBER.sub("#", value))


def _words(text: str | None) -> list[str]:
    return (text or "").split()


def _float(cell: str) -> float | None:
    try:
        return float(cell)
    except ValueError:
        return None


def _text(data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _max(values: np.ndarray) -> float:
    return float(np.max(values)) if np.size(values) else 0.0


def _fmt(value: float) -> str:
    return f"{float(value):.3g}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _clip(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _json_number(value: float | None):
    if value is None or math.isfinite(value):
        return value
    return str(value)  # JSON has no infinity


def _inside(path: Path, root: Path) -> bool:
    return path != root and path.is_relative_to(root)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=str(path)) from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.stat().st_size != b.stat().st_size:
            return False
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=exc.filename) from None
    return _read(a) == _read(b)


def _remove_stale_diffs(diff_root: Path) -> None:
    """Delete ``*-diff.png`` left by an earlier check (only those, and folders
    they leave empty), so the folder shows this run's failures alone."""
    if not diff_root.is_dir():
        return
    for path in sorted(diff_root.rglob("*-diff.png"), reverse=True):
        with contextlib.suppress(OSError):
            path.unlink()
    for path in sorted((p for p in diff_root.rglob("*") if p.is_dir()), reverse=True):
        with contextlib.suppress(OSError):
            path.rmdir()
