"""Comparing two versions of one file by what it means, not by its bytes
(the README's Commands, ``ccm check``).

Vertex CSVs and ``.npy`` arrays by the Euclidean distance each vertex moved
(absolute ``tol`` plus relative ``rtol`` per coordinate, as ``numpy.isclose``);
PNGs by the RMS over all pixel channels in 0-255 units, exactly as
``matplotlib.testing.compare.calculate_rms`` computes it, so a ``tol_rms``
means what it means in pytest-mpl; SVGs by their element structure and every
number in their geometry; other CSVs (``metrics.csv``) cell by cell; anything
else byte for byte. Each ``compare_*`` function takes the two files' bytes and
a `Tolerance` and returns a `Comparison`; `ccm_cli.frameformats` names the one
for each output format. No I/O here, and Pillow is imported only where PNGs
are decoded.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re
import struct
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ccm_cli import limits

VERTEX_HEADER = "part,vertex,x,y"

#: Units of a file's worst difference.
DISTANCE = "distance"  # Euclidean distance a vertex moved
RMS = "RMS"  # RMS over pixel channels, 0-255
ABS = "abs"  # absolute difference of one number (SVG geometry, metrics cells)
#: SVG attributes whose numbers are geometry, compared within the tolerance.
SVG_GEOMETRY = frozenset(
    "d points x y x1 y1 x2 y2 cx cy r rx ry width height transform viewBox".split()
)
#: Changed pixels of a diff image are drawn at least this strong, so one pixel shows.
MIN_STRENGTH = 0.4
#: The colour of changed pixels in a diff image.
DIFF_COLOUR = (230, 0, 160)
#: Grey pixels between the three pictures of a diff image.
DIFF_GAP = 4

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_SEPARATORS = re.compile(r"[\s,]+")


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


#: The tolerances of ``ccm check`` without options.
DEFAULT_TOLERANCE = Tolerance()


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


class FileError(ValueError):
    """One of the two files is unreadable or refused as it stands (a PNG of too
    many pixels, an ``.npy`` header declaring more data than the file holds),
    whatever the other holds.

    Attributes
    ----------
    side : str, ``"baseline"`` or ``"output"``
    """

    def __init__(self, side: str, message: str):
        super().__init__(message)
        self.side = side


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

    Raises ValueError (`FileError` naming the side) when a file is not a
    readable ``.npy`` array.
    """
    a_b = load_npy(baseline, "baseline")
    a_o = load_npy(output, "output")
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


def load_npy(data: bytes, side: str = "output") -> np.ndarray:
    """The array in an ``.npy`` file's bytes. Its header is read first and the
    shape it declares checked against the bytes that follow, so that a header
    claiming a huge array is refused before numpy allocates it.

    Raises `FileError` (``side``) when the file is not a readable ``.npy``
    array or its header and data disagree.
    """
    buffer = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buffer)
        # Versions 2 and 3 share a header layout (3 differs in text encoding).
        read_header = (
            np.lib.format.read_array_header_1_0
            if version == (1, 0)
            else np.lib.format.read_array_header_2_0
        )
        shape, _, dtype = read_header(buffer)
    except (ValueError, EOFError) as exc:
        raise FileError(side, f"not a readable .npy array ({exc})") from None
    needed = math.prod(shape) * dtype.itemsize
    held = len(data) - buffer.tell()
    if needed > held:
        raise FileError(
            side,
            f"header declares shape {_clip(str(shape))} {dtype} ({needed} bytes),"
            f" the file holds {held} bytes of data",
        )
    if limits.FILE_MB.exceeded(needed / 1e6):  # bytes not read from a file
        shown = f"an array of {needed / 1e6:.4g} MB"
        raise FileError(side, limits.FILE_MB.message(None, shown=shown))
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise FileError(side, f"not a readable .npy array ({exc})") from None


def compare_png(baseline: bytes, output: bytes, tolerance: Tolerance) -> Comparison:
    """PNGs: same size, RMS difference at most ``tol_rms``. The RMS runs over
    all channels of all pixels in 0-255 units, with RGBA images compared as
    RGB when both are fully opaque (as ``matplotlib.testing.compare``).

    Each file's size is read from its header and checked against
    `limits.PIXELS` before anything is decoded; files of different sizes are
    not decoded at all.

    Raises ValueError (`FileError` naming the side) when a file is not a
    readable PNG or has too many pixels.
    """
    (wb, hb), (wo, ho) = png_size(baseline, "baseline"), png_size(output, "output")
    if (wb, hb) != (wo, ho):
        return Comparison(False, message=f"image size {wo}x{ho}, baseline {wb}x{hb}")
    img_b, img_o = load_image_pair(baseline, output)
    if img_b.shape[:2] != img_o.shape[:2]:  # pragma: no cover - the headers said otherwise
        raise ValueError("decoded image sizes differ from the PNG headers")
    rms = math.sqrt(_sum_of_squares(img_b, img_o) / img_b.size) if img_b.size else 0.0
    if rms <= tolerance.tol_rms:
        return Comparison(True, worst=rms, unit=RMS)
    delta = img_o.astype(np.int16) - img_b.astype(np.int16)
    changed = np.any(delta != 0, axis=2)
    ys, xs = np.nonzero(changed)
    return Comparison(
        False,
        worst=rms,
        unit=RMS,
        message=f"RMS {_fmt(rms)} over {int(changed.sum())} changed pixels in"
        f" x {xs.min()}..{xs.max()}, y {ys.min()}..{ys.max()}",
        location={"box": [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())]},
        diff_image=side_by_side(img_b, img_o),
    )


def amplified(baseline: np.ndarray, output: np.ndarray) -> tuple[np.ndarray, float]:
    """The difference of two ``(h, w, c)`` uint8 images, to be seen:
    ``(h, w, 3)`` uint8, the baseline faded to light grey and every changed
    pixel blended toward `DIFF_COLOUR` by its change over the largest change
    (at least `MIN_STRENGTH`, so a single pixel shows). Returns the image and
    the gain (255 / the largest change of a channel)."""
    b = baseline[..., :3].astype(np.float64)
    o = output[..., :3].astype(np.float64)
    delta = np.abs(o - b).max(axis=2)
    top = float(delta.max())
    grey = b.mean(axis=2, keepdims=True)
    faded = np.repeat(215.0 + grey * (40.0 / 255.0), 3, axis=2)
    if top == 0:
        return faded.astype(np.uint8), 1.0
    t = np.where(delta > 0, MIN_STRENGTH + (1 - MIN_STRENGTH) * delta / top, 0.0)[..., None]
    image = faded * (1 - t) + np.array(DIFF_COLOUR, dtype=np.float64) * t
    return np.clip(np.rint(image), 0, 255).astype(np.uint8), 255.0 / top


def side_by_side(baseline: np.ndarray, output: np.ndarray) -> np.ndarray:
    """The diff image of a failing PNG: baseline, output and their `amplified`
    difference side by side, ``(h, 3 w + 2 gap, 3)`` uint8."""
    h = baseline.shape[0]
    gap = np.full((h, DIFF_GAP, 3), 0xBB, dtype=np.uint8)
    rgb = [np.ascontiguousarray(img[..., :3]) for img in (baseline, output)]
    return np.concatenate([rgb[0], gap, rgb[1], gap, amplified(baseline, output)[0]], axis=1)


def load_image_pair(baseline: bytes, output: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Decode two PNGs as ``(h, w, 3)`` or, when either has any transparency,
    ``(h, w, 4)`` uint8 arrays; each is checked as `png_size` checks it first.

    Raises ValueError (`FileError` naming the side) when a file is not a
    readable PNG or has too many pixels.
    """
    from PIL import Image

    images = []
    for side, data in (("baseline", baseline), ("output", output)):
        png_size(data, side)
        try:
            with _pillow_pixel_limit(), Image.open(io.BytesIO(data), formats=["PNG"]) as img:
                img.load()
                images.append(img.convert("RGBA"))
        except (OSError, ValueError, EOFError, Image.DecompressionBombError) as exc:
            raise FileError(side, f"not a readable PNG ({exc})") from None
    opaque = all(img.getextrema()[3][0] == 255 for img in images)
    arrays = [np.asarray(img.convert("RGB") if opaque else img) for img in images]
    return arrays[0], arrays[1]


#: The eight bytes every PNG starts with.
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(data: bytes, side: str = "output") -> tuple[int, int]:
    """``(width, height)`` of a PNG, from its IHDR chunk (which the format puts
    first), refusing more pixels than `limits.PIXELS` before any is decoded.

    Raises `FileError` (``side``) when the data does not start as a PNG or the
    image is too large.
    """
    if len(data) < 24 or data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise FileError(side, "not a PNG file (no PNG signature and IHDR chunk)")
    width, height = struct.unpack(">II", data[16:24])
    if limits.PIXELS.exceeded(width * height):
        shown = f"image of {width}x{height} = {width * height} pixels"
        raise FileError(side, limits.PIXELS.message(None, shown=shown))
    return width, height


@contextlib.contextmanager
def _pillow_pixel_limit():
    """Pillow's own guard against decompression bombs, set to ccm's limit for
    the duration (its default, 89 Mpx, would warn on stderr below ccm's)."""
    from PIL import Image

    previous = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = int(limits.PIXELS.value())
    try:
        yield
    finally:
        Image.MAX_IMAGE_PIXELS = previous


#: Channel values per block when summing squared differences: bounds the
#: temporary int64 arrays to 32 MB whatever the image size.
_BLOCK = 1 << 22


def _sum_of_squares(img_b: np.ndarray, img_o: np.ndarray) -> int:
    """The sum over all channels of all pixels of the squared difference,
    exactly, in blocks of rows. Divided by the count it is bit for bit the
    mean matplotlib's ``calculate_rms`` takes: every partial sum is an integer
    below 2**53, which float64 holds exactly."""
    rows = max(1, _BLOCK // max(1, img_b[0].size if len(img_b) else 1))
    total = 0
    for start in range(0, img_b.shape[0], rows):
        delta = img_o[start : start + rows].astype(np.int64) - img_b[start : start + rows]
        flat = delta.ravel()
        total += int(flat @ flat)
    return total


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
