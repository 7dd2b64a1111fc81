"""Walking two trees for ``ccm check``: which files there are, what kind each
is, and comparing each with its counterpart (`compare_trees`); and replacing a
baseline by an output, file by file (`plan_update`, `apply_update`).

A frame file's comparator comes from the registry of output formats
(`ccm_cli.frameformats`, by extension); metrics tables, manifests and other
files are this module's own business. Files are read only through
`ccm_cli.files.read_regular` and written only through `ccm_cli.files`.
"""

from __future__ import annotations

import json
import os
import re
import stat
import time
from dataclasses import dataclass
from pathlib import Path

from ccm_cli import files, frameformats, limits
from ccm_cli.check import compare
from ccm_cli.check.compare import Comparison, Tolerance
from ccm_cli.check.report import (
    DIFFER,
    EXTRA,
    MATCH,
    MISSING,
    SKIPPED,
    CheckReport,
    FileResult,
    default_diff_dir,
    remove_stale_diffs,
    write_png,
)
from ccm_cli.errors import InputError, OutputError, UsageError
from ccm_cli.manifest import FORMAT as MANIFEST_FORMAT

_FRAME = re.compile(r"frame_(\d+)")
_SHARD = re.compile(r"vertices_(\d+)-(\d+)\.npy$")


#: Kinds of file that are not frame files (`ccm_cli.frameformats`): compared here.
TABLE, MANIFEST, BYTES = "table", "manifest", "bytes"
#: The kind of a frame format's files where it is not the format's name.
_KIND_OF_FORMAT = {"csv": "vertices"}
#: The unit of each kind's worst difference, for files equal byte for byte.
_UNITS = {
    "vertices": compare.DISTANCE,
    "npy": compare.DISTANCE,
    "png": compare.RMS,
    "svg": compare.ABS,
    TABLE: compare.ABS,
}


def file_kind(rel: str, baseline: bytes | None = None, output: bytes | None = None) -> str:
    """How a file is compared: as its frame format's files (``vertices`` for a
    vertex CSV, ``npy``, ``png``, ``svg``), ``table`` (another CSV:
    ``metrics.csv``), ``manifest`` (not compared) or ``bytes``; ``csv`` for a
    CSV whose contents are not given."""
    name = rel.rsplit("/", 1)[-1].lower()
    if _is_manifest_name(name):
        return MANIFEST
    suffix = _suffix(name)
    if suffix == "csv":
        # Vertex CSVs and metrics tables share the extension: the header tells.
        if baseline is None and output is None:
            return "csv"  # a file on one side only: not parsed
        heads = [
            d.split(b"\n", 1)[0].decode("utf-8-sig", "replace").strip()
            for d in (baseline, output)
            if d
        ]
        if compare.VERTEX_HEADER not in heads:
            return TABLE
    fmt = frameformats.by_extension(suffix)
    if fmt is None:
        return BYTES
    return _KIND_OF_FORMAT.get(fmt.name, fmt.name)


def compare_contents(
    rel: str, baseline: bytes, output: bytes, tolerance: Tolerance
) -> tuple[str, Comparison]:
    """Compare two versions of the file at `rel` by its kind; byte-identical
    contents are equal without parsing. Returns ``(kind, comparison)``.

    Raises ValueError when a file cannot be parsed as its kind.
    """
    kind = file_kind(rel, baseline, output)
    if kind == MANIFEST:
        return kind, Comparison(True)
    if baseline == output:
        unit = _UNITS.get(kind)
        return kind, Comparison(True, worst=0.0 if unit else None, unit=unit)
    if kind == TABLE:
        return kind, compare.compare_table_csv(baseline, output, tolerance)
    if kind == BYTES:
        return kind, compare.compare_bytes(baseline, output)
    comparator = frameformats.by_extension(_suffix(rel.lower())).comparator()
    return kind, comparator(baseline, output, tolerance, **_where(rel))


def _where(rel: str) -> dict:
    """What a file's name says of where it lies in the animation, for its
    comparator: a shard ``vertices_AAAAA-BBBBB.npy`` starts at frame A."""
    shard = _SHARD.search(rel)
    return {"first_frame": int(shard.group(1))} if shard else {}


def _is_manifest_name(name: str) -> bool:
    return name == "manifest.json" or re.fullmatch(r"manifest_\d+-\d+\.json", name) is not None


def _suffix(name: str) -> str:
    name = name.rsplit("/", 1)[-1]
    return name.rsplit(".", 1)[-1] if "." in name else ""


# --------------------------------------------------------------------------
# Trees


def check_dirs(baseline: str | os.PathLike, output: str | os.PathLike, *, create_baseline=False):
    """Validate the two tree roots: both directories (the baseline may be
    missing when `create_baseline`), neither inside the other. Returns both,
    resolved."""
    base, out = _resolve(Path(baseline)), _resolve(Path(output))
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


def list_files(root: Path, *, exclude=(), real_folders: bool = False) -> set[str]:
    """Relative paths (with "/") of the files under `root`, leaving out hidden
    files and folders (``.gitattributes``, temp files) and anything in `exclude`
    (absolute paths of files or folders: diff images).

    Every file listed is a regular file within the size limit
    (`limits.FILE_MB`), or a symlink to one inside `root`; a symlink to a
    folder inside `root` is not descended, or, with `real_folders` (a tree
    ``--update`` writes into), refused.

    Raises InputError naming the first entry that is a FIFO, a device, a
    socket, a symlink pointing out of `root` or a file over the limit.
    """
    root = Path(root).resolve()
    excluded = {Path(p).resolve() for p in exclude}
    found = set()
    if not root.is_dir():
        return found
    max_bytes = _max_bytes()

    def on_error(exc):
        raise InputError(f"cannot read folder: {exc.strerror}", file=exc.filename)

    for dirpath, dirnames, filenames in os.walk(root, onerror=on_error):
        here = Path(dirpath)
        folders = []
        for name in sorted(dirnames):
            path = here / name
            if name.startswith(".") or _resolve(path) in excluded:
                continue
            if path.is_symlink():
                _check_link(path, root)
                if real_folders:
                    raise InputError(
                        "is a symlink to a folder; ccm check --update writes only into"
                        " real folders",
                        file=str(path),
                    )
                continue  # not descended: its files are listed where they lie
            folders.append(name)
        dirnames[:] = folders
        for name in filenames:
            path = here / name
            if name.startswith(".") or _resolve(path) in excluded:
                continue
            if path.is_symlink():
                _check_link(path, root)
            _check_file(path, max_bytes)
            found.add(path.relative_to(root).as_posix())
    return found


def _check_link(path: Path, root: Path) -> None:
    """Refuse a symlink whose target lies outside `root`."""
    target = _resolve(path)
    if target != root and not target.is_relative_to(root):
        raise InputError(
            f"is a symlink to {str(target)!r}, outside its tree; ccm check follows"
            " symlinks only within a tree",
            file=str(path),
        )


def _check_file(path: Path, max_bytes: int) -> None:
    """Refuse anything but a regular file within the size limit, without
    opening it (a FIFO would block)."""
    try:
        info = path.stat()
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", file=str(path)) from None
    if not stat.S_ISREG(info.st_mode):
        raise InputError(
            f"is {files.describe_mode(info.st_mode)}; expected a regular file", file=str(path)
        )
    if info.st_size > max_bytes:
        shown = f"{info.st_size / 1e6:.4g} MB"
        raise InputError("file of " + limits.FILE_MB.message(None, shown=shown), file=str(path))


def _resolve(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop
        raise InputError(f"cannot resolve symlink: {exc}", file=str(path)) from None


def _max_bytes() -> int:
    return int(limits.FILE_MB.value() * 1e6)


def compare_trees(
    baseline: str | os.PathLike,
    output: str | os.PathLike,
    *,
    tolerance: Tolerance = compare.DEFAULT_TOLERANCE,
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
    remove_stale_diffs(diff_root)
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
            except compare.FileError as exc:
                root = base if exc.side == "baseline" else out
                raise InputError(str(exc), file=str(root / rel)) from None
            except (ValueError, OSError, EOFError) as exc:
                raise InputError(
                    f"cannot compare: {exc}", file=f"{base / rel} or {out / rel}"
                ) from None
            status = MATCH if comparison.equal else DIFFER
            if kind == MANIFEST:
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
    changes = view_changes(base, out, files_b, files_o)
    mark_view_moves(results, changes)
    return CheckReport(
        str(base),
        str(out),
        tolerance,
        results,
        diff_dir=str(diff_root) if wrote_diff else None,
        seconds=time.perf_counter() - start,
        view_changes=changes,
    )


def _views(root: Path, listed: set[str]) -> dict:
    """Method folder -> view box, from the ccm manifests at the top of a tree."""
    views = {}
    for rel in sorted(listed):
        if "/" in rel or not _is_manifest_name(rel.lower()):
            continue
        try:
            data = json.loads(_read(root / rel))
        except (InputError, ValueError):
            continue
        if isinstance(data, dict) and isinstance(data.get("views"), dict):
            views.update(data["views"])
    return views


def view_changes(base: Path, out: Path, files_b: set[str], files_o: set[str]) -> dict:
    """Method folder -> (baseline box, output box) where the two runs'
    manifests record different view boxes."""
    old, new = _views(base, files_b), _views(out, files_o)
    return {
        group: (old[group], new[group])
        for group in sorted(set(old) & set(new))
        if [float(v) for v in old[group]] != [float(v) for v in new[group]]
    }


def mark_view_moves(results: list[FileResult], changes: dict) -> None:
    """Mark ``cause="view"`` on the differing PNG/SVG frames of a folder whose
    view box changed where the frame's vertex CSV matches (or there is none):
    they are one finding, the moved box, not one per frame."""
    if not changes:
        return
    by_path = {r.path: r for r in results}
    for r in results:
        if r.group not in changes or r.status != DIFFER or r.kind not in ("png", "svg"):
            continue
        csv = by_path.get(r.path.rsplit(".", 1)[0] + ".csv")
        if csv is None or csv.status == MATCH:
            r.cause = "view"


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
    output. The baseline may not exist yet; if it does, it must be empty or
    hold a ccm manifest (`is_ccm_tree`), so that a mistyped path does not
    replace a folder ccm did not write.

    Raises UsageError for another folder, InputError for a file either
    listing refuses (`list_files`; in the baseline a symlinked folder too).
    """
    base, out = check_dirs(baseline, output, create_baseline=True)
    files_b, files_o = list_files(base, real_folders=True), list_files(out)
    if files_b and not is_ccm_tree(base, files_b):
        raise UsageError(
            f"BASELINE_DIR {str(baseline)!r} is not empty and holds no ccm manifest"
            " (manifest.json); ccm check --update replaces only a tree ccm wrote"
        )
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
    folders left empty by that are removed. Both trees are listed again
    (`list_files`, as `plan_update` lists them): only files of the output's
    listing are copied and only files of the baseline's are deleted, whatever
    the plan names."""
    base, out = check_dirs(baseline, output, create_baseline=True)
    files_b, files_o = list_files(base, real_folders=True), list_files(out)
    max_bytes = _max_bytes()
    for rel in [*plan.added, *plan.changed]:
        if rel in files_o:
            copy_atomic(out / rel, base / rel, limit=max_bytes)
    for rel in plan.removed:
        if rel not in files_b:
            continue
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


def is_ccm_tree(root: Path, listed: set[str]) -> bool:
    """Whether the top of `root` holds a ccm manifest: a ``manifest.json`` or
    ``manifest_AAAAA-BBBBB.json`` (of `listed`) whose ``format`` is ccm's."""
    for rel in sorted(listed):
        if "/" in rel or not _is_manifest_name(rel.lower()):
            continue
        try:
            data = json.loads(_read(root / rel))
        except (InputError, ValueError):
            continue  # not readable as a manifest: not one
        if isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT:
            return True
    return False


def copy_atomic(source: Path, target: Path, *, limit: int | None = None) -> None:
    """`files.copy_atomic`, making the folder first."""
    files.make_folder(Path(target).parent)
    files.copy_atomic(source, target, limit=limit)


def _inside(path: Path, root: Path) -> bool:
    return path != root and path.is_relative_to(root)


def _read(path: Path) -> bytes:
    """A listed file's bytes: a regular file within the size limit, opened
    without blocking (`files.read_regular`)."""
    return files.read_regular(path, limit=_max_bytes(), error=InputError)


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.stat().st_size != b.stat().st_size:
            return False
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=exc.filename) from None
    return _read(a) == _read(b)
