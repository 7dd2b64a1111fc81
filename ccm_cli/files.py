"""Every file ccm reads or writes goes through here.

Writing: a file is written to a temporary name in its own folder and renamed
into place, so an interrupted run leaves only whole files. The temporary is
created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` relative to a descriptor of the
folder opened with ``O_NOFOLLOW``, under a name with a random part: a symlink
planted in an output folder (at a temporary name, or as the folder itself) is
never followed, and a rename replaces a symlink at the target rather than
writing through it. Files get the user's umask, as ``open`` would give them.

Reading: inputs are opened with ``O_NONBLOCK`` and checked with ``fstat``
before a byte is read, so a FIFO, a device or a socket is a clear error, never
a hang, and their size is bounded before anything is allocated.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
from pathlib import Path

from ccm_cli.errors import InputError, OutputError

#: Temporary files start with this, then the writing process's pid, so a run
#: (or `--resume`) can tell them apart from everything else in a folder.
TEMP_PREFIX = ".ccm-tmp-"

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)


def temp_name(name: str) -> str:
    """``.ccm-tmp-<pid>-<random>-<name>``: a fresh temporary name for ``name``."""
    return f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}-{name}"


def _reason(exc: OSError) -> str:
    if exc.errno in (errno.ELOOP, errno.ENOTDIR):
        return "a symlink or not a folder on the way; ccm writes only into real folders"
    return exc.strerror or str(exc)


def _error(exc: OSError, path) -> OutputError:
    return OutputError(f"cannot write: {_reason(exc)}", file=str(path))


def open_folder(folder) -> int:
    """A descriptor of ``folder``, refusing a symlink in its place."""
    return os.open(folder, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC)


class AtomicFile:
    """A file being written under a temporary name in its target's folder.

    ``fh`` is the open binary file; `commit` renames it into place, `abort`
    removes it. Used as a context manager, it commits on success and aborts on
    any exception (an interrupt included).

    Parameters
    ----------
    path : the file to write; its folder must exist and be a real folder
    readable : open the temporary for reading too (to map it into memory)
    """

    def __init__(self, path, *, readable: bool = False):
        self.path = Path(path)
        self.tmp_name = temp_name(self.path.name)
        self.tmp = self.path.with_name(self.tmp_name)
        self._dir = None
        self.fh = None
        try:
            self._dir = open_folder(self.path.parent)
            fd = os.open(
                self.tmp_name,
                (os.O_RDWR if readable else os.O_WRONLY)
                | os.O_CREAT
                | os.O_EXCL
                | _NOFOLLOW
                | _CLOEXEC,
                0o666,
                dir_fd=self._dir,
            )
            self.fh = os.fdopen(fd, "r+b" if readable else "wb")
        except OSError as exc:
            self._close_dir()
            raise _error(exc, self.path) from None

    def write(self, data) -> None:
        try:
            self.fh.write(data)
        except OSError as exc:
            self.abort()
            raise _error(exc, self.path) from None
        except BaseException:
            self.abort()
            raise

    def commit(self) -> None:
        """Close and rename into place."""
        try:
            self.fh.close()
            os.replace(self.tmp_name, self.path.name, src_dir_fd=self._dir, dst_dir_fd=self._dir)
        except OSError as exc:
            self.abort()
            raise _error(exc, self.path) from None
        except BaseException:
            self.abort()  # interrupted between the write and the rename
            raise
        self._close_dir()

    def abort(self) -> None:
        """Close and remove the temporary file (idempotent)."""
        if self.fh is not None and not self.fh.closed:
            with contextlib.suppress(OSError):
                self.fh.close()
        if self._dir is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.tmp_name, dir_fd=self._dir)
        self._close_dir()

    def _close_dir(self) -> None:
        if self._dir is not None:
            with contextlib.suppress(OSError):
                os.close(self._dir)
            self._dir = None

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()


def atomic_write(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    with AtomicFile(path) as out:
        out.write(data)


def copy_atomic(source, target, *, limit: int | None = None) -> None:
    """Copy the regular file ``source`` to ``target`` as `atomic_write` writes."""
    atomic_write(target, read_regular(source, limit=limit))


def make_folder(folder, made: list | None = None) -> None:
    """Make ``folder`` and its missing parents (listing the ones made in
    ``made``); an existing one must be a real folder, not a symlink."""
    folder = Path(folder)
    missing = [p for p in [folder, *folder.parents] if not os.path.lexists(p)]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.close(open_folder(folder))
    except OSError as exc:
        raise OutputError(f"cannot create folder: {_reason(exc)}", file=str(folder)) from None
    if made is not None:
        made.extend(reversed(missing))


def remove_temporaries(folder, pids=None) -> None:
    """Remove ccm's temporary files in ``folder`` (only those of ``pids``, if given)."""
    prefixes = [TEMP_PREFIX] if pids is None else [f"{TEMP_PREFIX}{pid}-" for pid in pids]
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if name.startswith(tuple(prefixes)):
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(folder, name))


# -- reading -------------------------------------------------------------------


def read_regular(
    path,
    *,
    limit: int | None = None,
    error=InputError,
    follow: bool = True,
    advice: str | None = None,
) -> bytes:
    """The bytes of the regular file ``path``.

    A FIFO, device, socket or folder is an ``error`` naming the file (it is
    opened without blocking and never read); so is a file over ``limit``
    bytes, refused before it is read, whose message ends with ``advice`` when
    given (how to raise the limit). With ``follow=False`` a symlink is refused
    too.
    """
    hint = f"; {advice}" if advice else ""
    file = os.fsdecode(path)
    try:
        fd, info = _open_nonblocking(path, follow=follow)
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow:
            raise error("is a symlink; expected a regular file", file=file) from None
        raise error(f"cannot read file: {exc.strerror or exc}", file=file) from None
    try:
        if not stat.S_ISREG(info.st_mode):
            kind = describe_mode(info.st_mode)
            raise error(f"cannot read {kind}; expected a regular file", file=file)
        if limit is not None and info.st_size > limit:
            raise error(
                f"file of {info.st_size / 1e6:.4g} MB, over the limit of {limit / 1e6:g} MB{hint}",
                file=file,
            )
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read() if limit is None else fh.read(limit + 1)
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}", file=file) from None
    finally:
        os.close(fd)
    if limit is not None and len(data) > limit:
        raise error(f"file grew past the limit of {limit / 1e6:g} MB while read{hint}", file=file)
    return data


def _open_nonblocking(path, *, follow: bool):
    """``(fd, fstat)`` of ``path`` opened for reading without blocking, so a
    FIFO opens at once and its mode can be refused before a byte is read.
    ``follow=False`` refuses a symlink (``ELOOP``). Raises OSError."""
    flags = os.O_RDONLY | _NONBLOCK | _CLOEXEC | (0 if follow else _NOFOLLOW)
    fd = os.open(path, flags)
    try:
        return fd, os.fstat(fd)
    except OSError:
        os.close(fd)
        raise


def describe_mode(mode: int) -> str:
    """``a FIFO``, ``a character device``, ... for an ``st_mode``."""
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISLNK(mode):
        return "a symlink"
    return "not a regular file"


def is_regular(path) -> bool:
    """Whether ``path`` is a regular file itself (not a symlink, FIFO, device...)."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def sha256(path) -> str:
    """The sha256 of the regular file ``path`` (see `digest`)."""
    import hashlib

    return digest(path, hashlib.sha256())


def digest(path, hasher) -> str:
    """The hex digest of the regular file ``path`` by ``hasher`` (a fresh
    hashlib-like object), read in blocks (a FIFO or device is an
    `OutputError`: ccm hashes only files it wrote or kept)."""
    try:
        fd, info = _open_nonblocking(path, follow=False)
    except OSError as exc:
        raise OutputError(f"cannot read back: {_reason(exc)}", file=str(path)) from None
    try:
        if not stat.S_ISREG(info.st_mode):
            raise OutputError(
                f"is {describe_mode(info.st_mode)}; expected a file ccm wrote", file=str(path)
            )
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                hasher.update(block)
    finally:
        os.close(fd)
    return hasher.hexdigest()


class FolderLock:
    """An exclusive lock on an output folder (``flock`` on the folder itself,
    so nothing is left in it), held while a run writes there: a second run
    into the same folder is refused at once instead of mixing its files in.

    Use as a context manager; `acquire` may be called again (it is idempotent)
    once the folder exists.
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self.fd = None

    def acquire(self) -> None:
        if self.fd is not None:
            return
        import fcntl

        make_folder(self.folder)
        fd = open_folder(self.folder)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            from ccm_cli.errors import UsageError

            raise UsageError(
                f"output folder {str(self.folder)!r} is in use by another ccm run; "
                "expected one run per folder (wait for it, or choose another -o)"
            ) from None
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            import fcntl

            # Unlocked before it is closed: a process forked meanwhile (a
            # worker) holds a copy of the descriptor, which would keep the lock.
            with contextlib.suppress(OSError):
                fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> FolderLock:
        if self.folder.is_dir():
            self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
