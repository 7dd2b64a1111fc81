"""The library behind ``ccm check BASELINE_DIR OUTPUT_DIR`` (the README's Commands): is an
output tree the same as a baseline tree, within tolerances, file by file?

`compare` holds the comparators of each file kind (`Tolerance`, `Comparison`),
`tree` walks the two trees and updates a baseline, `report` holds what was
found and writes it (JSON, JUnit XML, diff images). Importing this package
loads numpy, never matplotlib; Pillow only when PNGs are compared or written.
"""

from ccm_cli.check.compare import Comparison, Tolerance
from ccm_cli.check.report import CheckReport, FileResult
from ccm_cli.check.tree import apply_update, check_dirs, compare_trees, plan_update

__all__ = [
    "CheckReport",
    "Comparison",
    "FileResult",
    "Tolerance",
    "apply_update",
    "check_dirs",
    "compare_trees",
    "plan_update",
]
