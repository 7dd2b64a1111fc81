"""``JOBS.toml``: the jobs of a batch, read and checked before anything runs.

The file sets defaults at its top and lists job tables under ``[[jobs]]``
(without any, the top level is the one table). A table's ``rigs`` and
``animations`` are paths or globs (``characters/*/rig.json``), relative to the
folder of JOBS.toml, or lists of them; ``animations`` may name the rig's stem
as ``{rig}`` (``characters/{rig}/anims/*.json``). Each rig × animation of a
table is one job: one run, as ``ccm deform`` (one method spec) or ``ccm
compare`` (several) writes it, into ``OUT/<rig stem>/<animation stem>/``.

A stem is the file's name without ``.json`` and without a ``.rig`` or
``.anim`` before it (``hero.rig.json`` -> ``hero``, what ``ccm import``
writes), except that a file named just ``rig.json`` or ``anim.json`` takes the
name of its folder (``characters/hero/rig.json`` -> ``hero``): libraries that
keep one folder per character name every rig file alike. Two different files
with one stem, or two jobs into one folder, are refused, naming both.

Every error names JOBS.toml and the key (``jobs[1].methods``), as rig and
animation errors name their file and JSON path.
"""

from __future__ import annotations

import glob
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ccm_cli import files, frameformats
from ccm_cli.errors import CcmError, InputError, json_path

#: Largest JOBS.toml read.
MAX_BYTES = 16 << 20

#: Keys of a job table (at the top level: their defaults) and what each takes.
KEYS = {
    "rigs": "a path or glob, or a list of them",
    "animations": "a path or glob, or a list of them",
    "methods": 'a list of method specs, e.g. ["lbs", "ccm:tension=0.5"]',
    "command": '"deform" or "compare"',
    "formats": 'a list of output formats, e.g. ["svg", "png", "csv"]',
    "size": "a PNG size from 16 to 8192 pixels",
    "frames": 'frames "A:B" (A <= n < B; either side may be left out)',
    "overlay": "true or false (compare: every method's outline on one panel)",
    "gif": "true or false (compare: also write compare.gif)",
}
DEFAULTS = {
    "methods": ["ccm"],
    "formats": ["svg", "png", "csv"],
    "size": 512,
    "frames": None,
    "overlay": False,
    "gif": False,
}
COMMANDS = ("deform", "compare")


class JobsError(InputError):
    """A problem in a batch's jobs file."""


@dataclass(frozen=True)
class JobSpec:
    """One job of a batch: a rig, an animation and how to run them.

    Attributes
    ----------
    name : str, ``<rig stem>/<animation stem>``: its folder in OUT
    where : str, the job's table in the jobs file, ``jobs[1]`` (or ``top level``)
    rig, anim : str, the input paths (relative to the working folder, as matched)
    methods : tuple of str, method specs
    command : str, ``deform`` or ``compare``
    formats : tuple of str
    size : int
    frames : str or None, ``A:B``
    overlay, gif : bool, compare's options
    """

    name: str
    where: str
    rig: str
    anim: str
    methods: tuple
    command: str
    formats: tuple
    size: int
    frames: str | None
    overlay: bool
    gif: bool

    @property
    def title(self) -> str:
        """``jobs[1] hero/walk``: how messages name the job."""
        return f"{self.where} {self.name}"


def stem(path, kind: str) -> str:
    """The folder name of a rig (``kind`` "rig") or animation ("anim") file."""
    path = Path(path)
    name = path.name[: -len(".json")] if path.name.endswith(".json") else path.stem
    if name == kind:
        return path.resolve().parent.name
    suffix = f".{kind}"
    if name.endswith(suffix) and len(name) > len(suffix):
        name = name[: -len(suffix)]
    return name


def read(path) -> list[JobSpec]:
    """The jobs of the jobs file ``path``, in the file's order (within a
    table: rigs, then animations, each sorted). Raises `JobsError`."""
    file = os.fsdecode(path)
    raw = files.read_regular(path, limit=MAX_BYTES, error=JobsError)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise JobsError(f"not valid TOML ({exc})", file=file) from None
    base = os.path.dirname(file)
    tables = data.pop("jobs", None)
    _check_keys(data, (), file)
    defaults = {**DEFAULTS, **data}
    if tables is None:
        tables = [{}]
        wheres = ["top level"]
        prefixes = [()]
    else:
        if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
            raise JobsError("expected [[jobs]] tables", file=file, path="jobs")
        if not tables:
            raise JobsError("expected at least one [[jobs]] table", file=file, path="jobs")
        wheres = [f"jobs[{i}]" for i in range(len(tables))]
        prefixes = [("jobs", i) for i in range(len(tables))]
    jobs: list[JobSpec] = []
    for table, where, prefix in zip(tables, wheres, prefixes, strict=True):
        _check_keys(table, prefix, file)
        merged = {**defaults, **table}
        origin = {key: (prefix if key in table else ()) for key in merged}
        jobs += _expand(merged, origin, where, base, file)
    _refuse_collisions(jobs, file)
    return jobs


def _check_keys(table: dict, prefix: tuple, file: str) -> None:
    for key in table:
        if key not in KEYS:
            raise JobsError(
                "unknown key; expected one of " + ", ".join(sorted(KEYS)),
                file=file,
                path=json_path((*prefix, key)),
            )


def _expand(table: dict, origin: dict, where: str, base: str, file: str) -> list[JobSpec]:
    """The jobs of one table: every rig its globs match × every animation."""

    def at(key):
        return json_path((*origin.get(key, ()), key))

    def fail(key, message):
        return JobsError(message, file=file, path=at(key))

    for key in ("rigs", "animations"):
        if key not in table:
            raise JobsError(f"expected {key!r}: {KEYS[key]}", file=file, path=where)
    methods = _strings(table["methods"], fail("methods", f"expected {KEYS['methods']}"))
    _check_methods(methods, fail)
    command = table.get("command")
    if command is None:
        command = "deform" if len(methods) == 1 else "compare"
    if command not in COMMANDS:
        raise fail("command", f"{command!r}: expected {KEYS['command']}")
    if command == "deform" and len(methods) != 1:
        raise fail(
            "command",
            f'"deform" runs one method spec, not {len(methods)}; '
            'use "compare" (each spec\'s folder is what deform writes) or one table per spec',
        )
    formats = table["formats"]
    formats = _strings(
        formats.split(",") if isinstance(formats, str) else formats,
        fail("formats", f"expected {KEYS['formats']}"),
    )
    known = frameformats.names()
    bad = [f for f in formats if f not in known]
    if bad:
        raise fail("formats", f"{bad[0]!r}: expected any of {', '.join(known)}")
    size = table["size"]
    if isinstance(size, bool) or not isinstance(size, int) or not 16 <= size <= 8192:
        raise fail("size", f"{size!r}: expected {KEYS['size']}")
    frames = table["frames"]
    if frames is not None and (not isinstance(frames, str) or ":" not in frames):
        raise fail("frames", f"{frames!r}: expected {KEYS['frames']}")
    flags = {}
    for key in ("overlay", "gif"):
        if not isinstance(table[key], bool):
            raise fail(key, f"{table[key]!r}: expected {KEYS[key]}")
        flags[key] = table[key]

    rigs = _match(table["rigs"], base, fail("rigs", f"expected {KEYS['rigs']}"), at("rigs"), file)
    jobs = []
    for rig in rigs:
        rig_stem = stem(rig, "rig")
        if rig_stem in ("", ".", ".."):
            raise fail("rigs", f"{rig}: its stem {rig_stem!r} cannot name a folder in OUT")
        wrong = fail("animations", f"expected {KEYS['animations']}")
        patterns = _strings(table["animations"], wrong)
        patterns = [p.replace("{rig}", glob.escape(rig_stem)) for p in patterns]
        anims = _match(patterns, base, None, at("animations"), file, rig=rig)
        for anim in anims:
            if stem(anim, "anim") in ("", ".", ".."):
                raise fail("animations", f"{anim}: its stem cannot name a folder in OUT")
            jobs.append(
                JobSpec(
                    name=f"{rig_stem}/{stem(anim, 'anim')}",
                    where=where,
                    rig=rig,
                    anim=anim,
                    methods=tuple(methods),
                    command=command,
                    formats=tuple(dict.fromkeys(formats)),
                    size=size,
                    frames=frames,
                    **flags,
                )
            )
    return jobs


def _strings(value, error: JobsError) -> list[str]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not items:
        raise error
    items = [s.strip() if isinstance(s, str) else s for s in items]
    if not all(isinstance(s, str) and s for s in items):
        raise error
    return items


def _check_methods(methods: list[str], fail) -> None:
    from ccm_cli.methods.specs import parse_specs

    try:
        parse_specs(methods)
    except CcmError as exc:
        raise fail("methods", exc.message) from None


def _match(patterns, base: str, error, path: str, file: str, *, rig=None) -> list[str]:
    """Files matched by each pattern, sorted, in pattern order, each once;
    a pattern matching nothing is an error naming it."""
    if error is not None:
        patterns = _strings(patterns, error)
    found: dict[str, None] = {}
    for pattern in patterns:
        full = os.path.join(base, os.path.expanduser(pattern))
        if glob.has_magic(pattern):
            hits = sorted(p for p in glob.glob(full, recursive=True) if os.path.isfile(p))
        else:
            hits = [full] if os.path.isfile(full) else []
        if not hits:
            what = "matches no file" if glob.has_magic(pattern) else "no such file"
            for_rig = f" (for rig {rig})" if rig is not None else ""
            raise JobsError(f"{pattern!r}{for_rig}: {what}", file=file, path=path)
        for hit in hits:
            found.setdefault(os.path.normpath(hit), None)
    return list(found)


def _refuse_collisions(jobs: list[JobSpec], file: str) -> None:
    """Two files with one stem, or two jobs writing one folder, are errors."""
    stems: dict[tuple[str, str], str] = {}
    folders: dict[str, JobSpec] = {}
    for job in jobs:
        rig_stem, anim_stem = job.name.split("/")
        for kind, key, path in (
            ("rig", ("rig", rig_stem), job.rig),
            ("animation", (job.rig, anim_stem), job.anim),
        ):
            real = os.path.realpath(path)
            other = stems.setdefault(key, real)
            if other != real:
                raise JobsError(
                    f"{kind}s {other} and {real} have one stem {key[1]!r} "
                    f"({job.title}); expected one file per folder name in OUT "
                    "(rename one, or run them in separate batches)",
                    file=file,
                    path=job.where,
                )
        first = folders.setdefault(job.name, job)
        if first is not job:
            raise JobsError(
                f"{first.title} and {job.title} both write OUT/{job.name}; "
                "expected each rig and animation in one job",
                file=file,
                path=job.where,
            )
