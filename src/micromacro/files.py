"""Writing files: every result, figure, table and edited URDF goes through :func:`write_atomic`;
every command that writes checks where it writes first (:func:`check_output_dir`,
:func:`check_output_file`), before any work starts."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .exceptions import ParameterError

FORCE_OPTION = "--force"  # the option of every command that lets an output file be replaced


def write_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename: never a partial file, and
    once this returns the file and its directory entry are on disk (fsync), so that a later write
    cannot reach the disk before this one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # the data is on disk before the rename makes it visible
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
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
