"""``OUT/manifest.json``: what a run wrote, for tools and for ``--resume``.

The manifest names the inputs (file name and sha256), ccm's version, the
command and its options, and, once the run is complete, every file it wrote
with its digest — paths relative to OUT, no timestamps, so the same run gives
the same bytes. The files' digest is BLAKE3 by default (``"digest":
"blake3"``; 2.5x sha256's speed here, so hashing a large ``vertices.npy``
keeps up with computing it); ``CCM_DIGEST=sha256`` chooses sha256, and a
manifest without the field (written before it existed) means sha256.

It is first written, marked incomplete, when the checks have passed and
writing begins; a run that is interrupted leaves it so, and
``--resume`` reads it to know that the frames already in OUT belong to the same
run. A ``--frames A:B`` shard writes ``manifest_AAAAA-BBBBB.json``, so shards
merged by copying keep each other's manifests.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from ccm_cli import __version__, files
from ccm_cli.errors import UsageError
from ccm_cli.files import atomic_write

FORMAT = "ccm-manifest"

#: The files' digests a manifest may use; the default, and the meaning of a
#: manifest that names none.
DIGESTS = ("blake3", "sha256")
DEFAULT_DIGEST = "blake3"
LEGACY_DIGEST = "sha256"
#: The variable that chooses the digest of new manifests.
DIGEST_VARIABLE = "CCM_DIGEST"


def digest_name() -> str:
    """The digest new manifests use: ``$CCM_DIGEST`` or `DEFAULT_DIGEST`."""
    name = os.environ.get(DIGEST_VARIABLE, "").strip().lower() or DEFAULT_DIGEST
    if name not in DIGESTS:
        raise UsageError(f"{DIGEST_VARIABLE}={name!r}: expected one of {', '.join(DIGESTS)}")
    return name


def hasher(name: str):
    """A fresh hashlib-like object for the digest ``name`` (`DIGESTS`)."""
    if name == "blake3":
        from blake3 import blake3

        return blake3()
    if name == "sha256":
        return hashlib.sha256()
    raise UsageError(f"unknown digest {name!r}: expected one of {', '.join(DIGESTS)}")


def digest_of(data: dict) -> str:
    """The digest a manifest ``data`` (as read) lists its files by."""
    return data.get("digest", LEGACY_DIGEST)


def sha256(path) -> str:
    """The sha256 of an input file (regular files only, size-limited)."""
    from ccm_cli import limits

    data = files.read_regular(path, limit=int(limits.FILE_MB.value() * 1e6))
    return hashlib.sha256(data).hexdigest()


#: Names of manifests in an output folder.
MANIFEST_NAME = re.compile(r"manifest(_\d+-\d+)?\.json")


def read(path) -> dict | None:
    """The manifest at ``path``, or None if there is none; a file there that
    is not a ccm manifest is a `UsageError` naming it."""
    if not os.path.lexists(path):
        return None
    try:
        raw = files.read_regular(path, limit=MAX_BYTES, error=UsageError, follow=False)
        data = json.loads(raw)
    except ValueError as exc:
        raise UsageError(f"{str(path)!r}: not a ccm manifest ({exc})") from None
    if not (
        isinstance(data, dict)
        and data.get("format") == FORMAT
        and isinstance(data.get("run"), dict)
        and isinstance(data.get("files", {}), dict)
    ):
        raise UsageError(f"{str(path)!r}: not a ccm manifest (expected a {FORMAT} object)")
    return data


#: Largest manifest read back (a run's listing of a million frames is ~100 MB).
MAX_BYTES = 256 << 20


def differences(old: dict, new: dict) -> list[str]:
    """What makes run ``new`` another run than ``old`` (their ``run`` dicts),
    frame ranges aside: ``command deform, not compare``..."""
    out = []
    for key in sorted((set(old) | set(new)) - {"frames"}):
        if old.get(key) == new.get(key):
            continue
        if key == "inputs":
            for which in ("rig", "anim"):
                a, b = (old.get("inputs") or {}).get(which), new["inputs"].get(which)
                if a != b:
                    name = a.get("name", "?") if isinstance(a, dict) else "?"
                    same = isinstance(a, dict) and name == b["name"]
                    out.append(
                        f"{which} {b['name']} (changed since)"
                        if same
                        else f"{which} {b['name']}, not {name}"
                    )
            continue
        out.append(f"{key} {_show(new.get(key))}, not {_show(old.get(key))}")
    return out


def _show(value) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def manifest_name(frames: tuple[int, int], count: int, width: int) -> str:
    start, stop = frames
    if (start, stop) == (0, count):
        return "manifest.json"
    return f"manifest_{start:0{width}d}-{stop:0{width}d}.json"


@dataclass(frozen=True)
class Other:
    """Another run's manifest in the output folder.

    Attributes
    ----------
    path : Path
    manifest : dict, as read
    differences : list of str, what differs (`differences`)
    """

    path: Path
    manifest: dict
    differences: list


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
        #: the files' digest (`DIGESTS`)
        self.digest = digest_name()
        #: each method's view box, label -> [x0, y0, x1, y1], once the frames
        #: have passed (None for a run that draws nothing): `ccm check` tells
        #: a moved view box from changed frames by it
        self.views: dict | None = None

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

    def others(self) -> list[Other]:
        """The manifests in OUT of runs other than this one, frame ranges aside."""
        found = []
        try:
            names = sorted(os.listdir(self.out))
        except OSError:
            return found
        for name in names:
            if not MANIFEST_NAME.fullmatch(name):
                continue
            data = read(self.out / name)
            diff = differences(data["run"], self.run)
            if diff:
                found.append(Other(self.out / name, data, diff))
        return found

    def remove(self, others) -> list[str]:
        """Delete exactly the files the ``others``' manifests list (and those
        manifests), nothing else: only regular files inside OUT. Returns the
        paths deleted, relative to OUT."""
        removed = []
        root = self.out.resolve()
        for other in others:
            for rel in other.manifest.get("files", {}):
                target = self.out / rel
                if ".." in Path(rel).parts or Path(rel).is_absolute():
                    continue
                try:
                    inside = target.parent.resolve().is_relative_to(root)
                except OSError:
                    inside = False
                if inside and files.is_regular(target):
                    target.unlink()
                    removed.append(rel)
            other.path.unlink(missing_ok=True)
            removed.append(other.path.name)
        return removed

    def resumable(self) -> bool:
        """Whether OUT holds an earlier run that this one may resume: its
        manifest names the same inputs and options. Refuses a different run."""
        earlier = read(self.path)
        if earlier is None:
            return False
        if earlier.get("run") != self.run:
            raise UsageError(
                f"--resume: {str(self.path)!r} describes another run (its inputs, methods or "
                "options differ); run without --resume to write every frame"
            )
        return True

    def begin(self) -> None:
        """Mark the run as started (and incomplete)."""
        self._write(self._data(complete=False, files={}))

    def _with_views(self, data: dict) -> dict:
        if self.views is not None:
            data["views"] = self.views
        return data

    def finish(self, written, known=None) -> None:
        """Record every file of the run, with its digest (from ``known``, a
        ``{path: hex digest}`` by this manifest's `digest` of the files hashed
        as they were written, or read back from the file)."""
        known = {Path(p): h for p, h in (known or {}).items() if h}
        listed = {}
        for path in sorted({Path(p) for p in written}):
            rel = path.relative_to(self.out).as_posix()
            listed[rel] = known.get(path) or files.digest(path, hasher(self.digest))
        self._write(self._data(complete=True, files=listed))

    def known(self, data: dict) -> dict:
        """The ``{relative path: digest}`` of another manifest ``data`` (a
        shard's, as read) that this one can reuse: all, if both use the same
        digest; none otherwise."""
        return dict(data.get("files", {})) if digest_of(data) == self.digest else {}

    def _data(self, *, complete: bool, files: dict) -> dict:
        return {
            "format": FORMAT,
            "digest": self.digest,
            "run": self.run,
            "complete": complete,
            "files": files,
        }

    def _write(self, data: dict) -> None:
        data = self._with_views(data)
        files.make_folder(self.out)
        text = json.dumps(data, indent=1, sort_keys=True) + "\n"
        atomic_write(self.path, text.encode())
