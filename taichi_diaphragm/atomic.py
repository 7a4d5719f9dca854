"""Writing files so that a reader never sees half of one (temp file, then rename), and
checking an output location before anything is computed for it."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


class OutputError(ValueError):
    """An output location that cannot be used; the message says what to change."""


class WriteError(OSError):
    """A file that could not be written (disk full, read-only, ...); ``str()`` names the
    file and the reason in one line. ``errno``, ``strerror`` and ``filename`` are the
    cause's, the filename being the file meant, not its temporary name."""

    def __init__(self, path: str | os.PathLike, cause: OSError):
        super().__init__(cause.errno, cause.strerror or str(cause), str(path))

    def __str__(self) -> str:
        return f"could not write {self.filename} ({self.strerror})"


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", **open_kwargs):
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    On any error (an exception, Ctrl-C) the temporary file is removed and ``path`` is
    left as it was. The file gets the mode of the one it replaces, or for a new file
    the mode ``open`` would give it (0666 less the umask). Yields the open file object.
    An OSError (disk full, no permission) comes out as a :class:`WriteError` naming
    ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise WriteError(path, exc) from None
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open would
        os.fchmod(fd, _mode_for(path))
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from None
        raise


def _mode_for(path: Path) -> int:
    """Permission bits for a file written to ``path``: those of the file already there,
    else 0666 less the process's umask."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        mask = os.umask(0)  # the umask can only be read by setting it
        os.umask(mask)
        return 0o666 & ~mask


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (a symlink counts, even broken)."""
    path = Path(os.path.abspath(path))
    while not os.path.lexists(path) and path.parent != path:
        path = path.parent
    return path


def _check_folder(folder: Path, shown: str, fix: str) -> None:
    """``folder`` is, or can be made, a folder in which files can be created: not a
    file, not under one, and a temporary file can be created and removed in it or in
    its nearest existing ancestor (the test that counts: permission bits do not tell
    root, ACLs or a read-only mount apart). Creates nothing that stays."""
    if os.path.islink(folder) and not os.path.exists(folder):
        raise OutputError(f"{shown}: {folder} is a symbolic link to nothing (its target is "
                          "missing, or the links loop); remove it or choose another path")
    if os.path.lexists(folder) and not folder.is_dir():
        raise OutputError(f"{shown}: {folder} is a file, not a folder; choose another path")
    base = folder if folder.is_dir() else _nearest_existing(folder)
    if not base.is_dir():
        raise OutputError(f"{shown}: {base} is a file, so no folder can be made under it; "
                          "choose another path")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".write-test.", suffix=".tmp", dir=base)
    except OSError as exc:
        raise OutputError(f"{shown}: cannot write in {base} ({exc.strerror or exc}); "
                          f"{fix}") from None
    os.close(fd)
    os.unlink(tmp)


def check_output_dir(path: str | os.PathLike, what: str = "--out",
                     fix: str = "choose a writable location",
                     file_fix: str = "choose another path") -> Path:
    """Refuse, with an :class:`OutputError` that says what to change (``fix`` where the
    place is not writable, ``file_fix`` where a file is in the way: a command whose
    folder is fixed has no other path to choose), a folder that cannot be written: an
    empty path, a path that is a file, one under a file, one where no file can be
    created. Creates nothing; returns the path. ``what``: how the message names it (the
    option)."""
    if not str(path).strip():
        raise OutputError(f"{what}: the path is empty; give a folder")
    path = Path(path)
    shown = f"{what} {path}"
    if os.path.exists(path) and not path.is_dir():   # a broken link: _check_folder says
        raise OutputError(f"{shown}: is a file, not a folder; {file_fix}")
    _check_folder(path, shown, fix)
    return path


def check_output_file(path: str | os.PathLike, what: str = "--out",
                      suffix: str | None = None) -> Path:
    """Refuse, with an :class:`OutputError`, a file path that cannot be written: empty,
    a folder, not ending in ``suffix`` (e.g. ".png"), or in a folder that cannot be
    written (as :func:`check_output_dir`). Creates nothing; returns the path."""
    ending = f" ending in {suffix}" if suffix else ""
    if not str(path).strip():
        raise OutputError(f"{what}: the path is empty; give a file{ending}")
    path = Path(path)
    shown = f"{what} {path}"
    if path.is_dir():
        raise OutputError(f"{shown}: is a folder; give a file path{ending}")
    if suffix and path.suffix.lower() != suffix:
        raise OutputError(f"{shown}: the file is written as {suffix[1:].upper()}; use a path"
                          f"{ending}")
    _check_folder(path.parent, shown, "choose a writable location")
    return path
