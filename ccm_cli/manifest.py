"""``OUT/manifest.json``: what a run wrote, for tools and for ``--resume``.

The manifest names the inputs (file name and sha256), ccm's version, the
command and its options, and, once the run is complete, every file it wrote
with its sha256 — paths relative to OUT, no timestamps, so the same run gives
the same bytes. It is first written, marked incomplete, when the checks have
passed and writing begins; a run that is interrupted leaves it so, and
``--resume`` reads it to know that the frames already in OUT belong to the same
run. A ``--frames A:B`` shard writes ``manifest_AAAAA-BBBBB.json``, so shards
merged by copying keep each other's manifests.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ccm_cli import __version__
from ccm_cli.errors import UsageError
from ccm_cli.files import atomic_write

FORMAT = "ccm-manifest"


def sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def manifest_name(frames: tuple[int, int], count: int, width: int) -> str:
    start, stop = frames
    if (start, stop) == (0, count):
        return "manifest.json"
    return f"manifest_{start:0{width}d}-{stop:0{width}d}.json"


class Manifest:
    """The manifest of one run into ``out``.

    Parameters
    ----------
    out : Path
    name : str, from `manifest_name`
    run : dict, what identifies the run: command, options, inputs, version
    """

    def __init__(self, out: Path, name: str, run: dict):
        self.out = Path(out)
        self.path = self.out / name
        self.run = {"ccm": __version__, **run}

    @classmethod
    def for_job(cls, out, job, *, command: str, frames, options: dict) -> Manifest:
        from ccm_cli.output import frame_width

        inputs = {
            "rig": {"name": Path(job.rig_path).name, "sha256": sha256(job.rig_path)},
            "anim": {"name": Path(job.anim_path).name, "sha256": sha256(job.anim_path)},
        }
        run = {
            "command": command,
            "inputs": inputs,
            "methods": [spec.text for spec in job.specs],
            "frames": list(frames),
            **options,
        }
        return cls(out, manifest_name(frames, job.count, frame_width(job.count)), run)

    def resumable(self) -> bool:
        """Whether OUT holds an earlier run that this one may resume: its
        manifest names the same inputs and options. Refuses a different run."""
        try:
            earlier = json.loads(self.path.read_text())
        except FileNotFoundError:
            return False
        except (OSError, ValueError) as exc:
            raise UsageError(f"--resume: cannot read {str(self.path)!r}: {exc}") from exc
        if earlier.get("run") != self.run:
            raise UsageError(
                f"--resume: {str(self.path)!r} describes another run (its inputs, methods or "
                "options differ); run without --resume to write every frame"
            )
        return True

    def begin(self) -> None:
        """Mark the run as started (and incomplete)."""
        self._write({"format": FORMAT, "run": self.run, "complete": False, "files": {}})

    def finish(self, files, known=None) -> None:
        """Record every file of the run, with its sha256 (from ``known``, a
        ``{path: sha256}`` of the files hashed as they were written, or read
        back from the file)."""
        known = {Path(p): h for p, h in (known or {}).items() if h}
        listed = {}
        for path in sorted({Path(p) for p in files}):
            listed[path.relative_to(self.out).as_posix()] = known.get(path) or sha256(path)
        self._write({"format": FORMAT, "run": self.run, "complete": True, "files": listed})

    def _write(self, data: dict) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(data, indent=1, sort_keys=True) + "\n"
        atomic_write(self.path, text.encode())
