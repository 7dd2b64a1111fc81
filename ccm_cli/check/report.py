"""What ``ccm check`` found, and the files it writes about it: `CheckReport`
(one `FileResult` per file of the union of both trees, summed up per method
folder), its JSON (``--report``) and JUnit XML (``--junit``) forms, and the
diff images of failing PNGs. Every file is written atomically through
`ccm_cli.files`; Pillow is imported only to write a diff image.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import stat
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccm_cli import files
from ccm_cli.check.compare import Tolerance
from ccm_cli.errors import UsageError

#: Group name for files at the top of a tree (metrics.csv, manifest.json, ...).
TOP = "(top level)"
#: Statuses of a `FileResult`; the last three are failures.
MATCH, SKIPPED, DIFFER, MISSING, EXTRA = "match", "skipped", "differ", "missing", "extra"
FAILED = frozenset({DIFFER, MISSING, EXTRA})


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
    #: why a picture differs when it is not the geometry: ``"view"`` for a
    #: frame whose vertices match but whose method's view box changed
    cause: str | None = None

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
    #: method folder -> (baseline view box, output view box), where the two
    #: runs' manifests record different ones
    view_changes: dict = field(default_factory=dict)

    def notes(self) -> list[str]:
        """One line per method folder whose view box changed: its pictures
        differ by that alone where their vertices match."""
        out = []
        for group, (old, new) in sorted(self.view_changes.items()):
            moved = [r for r in self.results if r.group == group and r.cause == "view"]
            out.append(
                f"{group}/: the view box changed from {_box(old)} to {_box(new)} (the "
                f"animation's extent moved), so {len(moved)} PNG/SVG frames differ by it alone "
                "(their vertex CSVs match); pin the box with --view X0,Y0,X1,Y1 for stable "
                "baselines"
            )
        return out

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
            "notes": self.notes(),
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
                    "cause": r.cause,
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


def default_diff_dir(output: Path) -> Path:
    """Where diff images go unless ``--diff-dir`` says: a folder next to the
    output named after it (``out`` -> ``out-check-diff``)."""
    output = Path(output).resolve()
    return output.parent / f"{output.name}-check-diff"


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """`files.atomic_write`, making the folder first."""
    files.make_folder(Path(path).parent)
    files.atomic_write(path, data)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write an ``(h, w, 3|4)`` uint8 image as PNG, atomically."""
    from PIL import Image

    buffer = io.BytesIO()
    # Diff images are for eyes, not for baselines: fast compression is enough.
    Image.fromarray(image).save(buffer, format="PNG", compress_level=1)
    write_atomic(path, buffer.getvalue())


def check_target(option: str, path: str | os.PathLike, trees: dict[str, Path]) -> None:
    """Refuse a report path (``--report``, ``--junit``) inside one of `trees`
    (label -> resolved root), or one that exists and is not a regular file (a
    folder, a FIFO, a device); an absent path is fine. A symlink counts where
    it points. Checked before anything is compared, so a refusal writes
    nothing."""
    try:
        resolved = Path(path).resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop
        raise UsageError(f"{option} {str(path)!r}: {exc}") from None
    for label, root in trees.items():
        if resolved == root or resolved.is_relative_to(root):
            raise UsageError(f"{option} {str(path)!r} lies inside {label}; write it elsewhere")
    try:
        mode = os.stat(resolved).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UsageError(f"{option} {str(path)!r}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise UsageError(
            f"{option} {str(path)!r} is {files.describe_mode(mode)}; expected a regular file"
            " or a path that does not exist"
        )


def write_json_report(path: str | os.PathLike, report: CheckReport) -> None:
    write_atomic(path, (json.dumps(report.to_json(), indent=2) + "\n").encode())


def write_junit_report(path: str | os.PathLike, report: CheckReport) -> None:
    write_atomic(path, report.to_junit())


def _box(view) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in view) + "]"


def write_html_report(path: str | os.PathLike, report: CheckReport) -> None:
    """``--html``: the report as a page (`ccm_cli.html.check`)."""
    from ccm_cli.html.check import report_page

    write_atomic(path, report_page(report))


def _json_number(value: float | None):
    if value is None or math.isfinite(value):
        return value
    return str(value)  # JSON has no infinity


def remove_stale_diffs(diff_root: Path) -> None:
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
