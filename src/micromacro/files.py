"""Writing files: every result, figure, table and edited URDF goes through :func:`write_atomic`;
every command that writes checks where it writes first (:func:`check_output_dir`,
:func:`check_output_file`), before any work starts.

The writers of one directory take its lock (:func:`directory_lock`, an advisory ``flock`` of the
directory itself) while they write, so that the temporaries a killed writer left behind are
known to be stray and are removed by the next write of the same name (:func:`write_atomic`
overwrites its fixed temporary ``.NAME.tmp``; :func:`remove_stray_temporaries` removes the rest),
never while a concurrent writer still needs them. Where a directory cannot be locked (no
``fcntl``, a file system without ``flock``) the temporaries get unique names and strays stay."""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .exceptions import ParameterError

if sys.platform == "win32":  # pragma: no cover - no fcntl: no directory locks
    fcntl = None
else:
    import fcntl

FORCE_OPTION = "--force"  # the option of every command that lets an output file be replaced
TEMPORARY_SUFFIX = ".tmp"  # a temporary of NAME is ".NAME.tmp" or ".NAME.<tag>.tmp" beside it
# flock's answers that mean "not locked" (held by another, or no locks on this file system)
_UNLOCKED = (errno.EWOULDBLOCK, errno.EAGAIN, errno.ENOLCK, errno.EINVAL, errno.EOPNOTSUPP, errno.EBADF)


def write_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: never a partial file, and
    once this returns the file and its directory entry are on disk (fsync), so that a later write
    cannot reach the disk before this one. Under the directory's lock the temporary is
    ``.NAME.tmp``, so that one a killed write left is replaced (and gone) after the next write of
    ``path``.

    Raises:
        OSError: the file cannot be written (a full disk, no permission); nothing of this write is
            left behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with directory_lock(path.parent) as locked:
        if locked:  # no other writer of this library is in the directory: the fixed name is free
            tmp = temporary_path(path)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        else:
            fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX)
            tmp = Path(name)
        try:
            _write_fd(fd, tmp, data)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        fsync_dir(path.parent)


def temporary_path(path: str | os.PathLike[str], tag: str | None = None) -> Path:
    """The temporary of ``path`` beside it: ``.NAME.tmp``, or ``.NAME.<tag>.tmp`` (a hidden file)."""
    path = Path(path)
    middle = "" if tag is None else f".{tag}"
    return path.parent / f".{path.name}{middle}{TEMPORARY_SUFFIX}"


def write_temporary(path: str | os.PathLike[str], data: bytes, tag: str) -> Path:
    """Write ``data`` to :func:`temporary_path` (``path``, ``tag``), fsynced and with the usual
    permissions, and return it (renaming it onto ``path`` is the caller's: a save of several
    files commits them in its own order). On an error nothing is left.

    Raises:
        OSError: it cannot be written.
    """
    tmp = temporary_path(path, tag)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        _write_fd(fd, tmp, data)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return tmp


def _write_fd(fd: int, tmp: Path, data: bytes) -> None:
    with os.fdopen(fd, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())  # the data is on disk before the rename makes it visible
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # created 0600; give the file the usual permissions


def remove_stray_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries of ``path`` (``.NAME.tmp`` and ``.NAME.<tag>.tmp``, the tag without
    dots) that earlier, killed writes left; returns those removed. Call it only holding the
    directory's lock (:func:`directory_lock`): a concurrent writer's temporaries are then none."""
    path = Path(path)
    prefix = f".{path.name}."
    removed: list[Path] = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(TEMPORARY_SUFFIX)):
            continue
        tag = name[len(prefix) : -len(TEMPORARY_SUFFIX)]
        if name != temporary_path(path).name and (not tag or "." in tag or tag.startswith(".")):
            continue  # another file's temporary (".NAME.x.tmp" of "NAME.x")
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


@contextlib.contextmanager
def directory_lock(directory: str | os.PathLike[str], *, blocking: bool = True) -> Iterator[bool]:
    """Hold the exclusive advisory lock (``flock``) of ``directory`` that this library's writers
    take; yields True while held, False where the directory cannot be locked (no ``fcntl``, a
    file system without ``flock``, a directory that cannot be opened) or, with ``blocking=False``,
    when another writer holds it. Released when the block ends, or when the process dies."""
    if fcntl is None:
        yield False
        return
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        yield False
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        locked = True
    except OSError as e:
        if e.errno not in _UNLOCKED:
            os.close(fd)
            raise
        locked = False
    try:
        yield locked
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (skipped where a directory cannot be opened or
    synced: Windows, some file systems)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_output_dir(path: str | os.PathLike[str], what: str) -> Path:
    """Check that the directory ``path`` can be written, before any work starts: it is a
    directory in which a file can be created, or it does not exist yet and its nearest existing
    parent is such a directory (it is created when the first file is written). Nothing is
    created. ``what`` names the option in the message (``"--out"``). Returns ``Path(path)``.

    Raises:
        ParameterError: ``path`` (or one of its parents) is a file, or cannot be written
            (``name`` is ``what``, ``value`` the path).
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ParameterError(
            f"{what} {out} is a file, not a directory; give a directory (it is created if missing)",
            name=what,
            value=str(out),
        )
    _check_writable_dir(out, what, out)
    return out


def check_output_file(
    path: str | os.PathLike[str],
    what: str,
    force: bool = False,
    source: str | os.PathLike[str] | None = None,
) -> Path:
    """Check that the file ``path`` may be written, before any work starts: not a directory,
    not the input file ``source`` (refused even with ``force``), not an existing file unless
    ``force``, and its directory writable (see :func:`check_output_dir`; a missing directory is
    created when the file is written). Nothing is created. ``what`` names the option in the
    message (``"-o"``, ``"--html"``). Returns ``Path(path)``.

    Raises:
        ParameterError: the output is refused (``name`` is ``what``, ``value`` the path).
    """
    out = Path(path)
    if out.is_dir():
        raise ParameterError(
            f"{what} {out} is a directory; give the name of a file to write (in it, or elsewhere)",
            name=what,
            value=str(out),
        )
    if out.exists():
        if source is not None and _same_file(out, Path(source)):
            raise ParameterError(
                f"{what} {out} is the input file; write to another file (the input is never overwritten, "
                f"even with {FORCE_OPTION})",
                name=what,
                value=str(out),
            )
        if not force:
            raise ParameterError(
                f"{what} {out} exists; give {FORCE_OPTION} to replace it, or choose another file",
                name=what,
                value=str(out),
            )
    _check_writable_dir(out.parent, what, out)
    return out


def _check_writable_dir(directory: Path, what: str, path: Path) -> None:
    """Raise :class:`ParameterError` unless a file can be created in ``directory`` or in its
    nearest existing parent (when ``directory`` does not exist yet)."""
    existing = Path(os.path.abspath(directory))
    while not os.path.exists(existing) and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        raise ParameterError(
            f"{what} {path}: {existing} is a file, not a directory; choose another path", name=what, value=str(path)
        )
    try:  # the only sure test: access() says yes to root, and knows nothing of read-only mounts
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".micromacro-probe-")
    except OSError as e:
        where = "" if existing == Path(os.path.abspath(path)) else f" in {existing}"
        raise ParameterError(
            f"{what} {path}: cannot write{where} ({e.strerror or type(e).__name__}); choose a writable directory",
            name=what,
            value=str(path),
        ) from None
    os.close(fd)
    os.unlink(probe)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (or cannot be read): not the same file
        return False
