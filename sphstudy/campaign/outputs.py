"""Output paths, checked before any work: one function for every command that writes.

``run``, ``merge``, ``report``, ``reduce -o``, ``plot -o``, ``case --dump`` and
``campaigns copy`` all pass their output paths through :func:`check_output_path` before
they compute or read anything, so a path that cannot be written ends the command at
once with one line naming the option, the path and the cause, never after minutes of
work and never in a traceback.  The check is a real write (a probe file created and
removed where the output will go): ``os.access`` answers for permissions alone, and as
root it says yes to a read-only mount, to ``/proc`` and to ``/sys``.

Symlinks are followed (:func:`resolve_link`), so the lock, the journal and the write
of a result go to the file a link names, and the link stays a link: a result written
with a temporary file and a rename would otherwise replace the link with a regular
file and leave its target as it was.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["OutputPathError", "check_output_path", "resolve_link", "HDF5_SIGNATURE"]

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# Linux's own limit on links followed in one path (MAXSYMLINKS)
MAX_LINKS = 40


class OutputPathError(ValueError):
    """An output path that a command cannot, or must not, write."""


def resolve_link(path) -> Path:
    """``path`` with the symlinks of its last component followed to what they name.

    Only the last component is followed: a link in a parent directory changes the
    spelling, not the file, so the lock beside it is the same inode either way, and
    paths without links are returned as given (relative paths stay relative).  A
    dangling link gives the path it names, which a write then creates.

    Raises
    ------
    OutputPathError
        A chain of links that loops (or is longer than Linux follows).
    """
    path = Path(path)
    for _ in range(MAX_LINKS):
        try:
            if not path.is_symlink():
                return path
            target = Path(os.readlink(path))
        except OSError as exc:  # a name longer than the file system allows, a loop in a dir
            raise OutputPathError(f"{path}: {exc.strerror}; choose another path") from None
        # a relative link is relative to the link's own directory; not normalised, since
        # '..' after a symlinked directory is not the lexical parent
        path = target if target.is_absolute() else path.parent / target
    raise OutputPathError(f"{path} is a chain of symlinks that loops (more than {MAX_LINKS} "
                          "links); point the output at a file")  # fmt: skip


def check_output_path(path, option: str, kind: str = "file", *, atomic: bool = False,
                      replace_hdf5: bool = True, nothing: str = "computed") -> Path:  # fmt: skip
    """Check, before any work, that ``path`` can be written as ``kind``; where to write.

    Nothing is made: a probe file is created and removed in the directory, or where the
    first missing directory of the path would be made, so a read-only file system, a
    directory without write permission or a parent that is a file is found now, and a
    refusal leaves no trace.  The writer makes the missing directories.

    Parameters
    ----------
    path : str or os.PathLike
        The path as the user gave it.
    option : str
        The option or argument that named it (``"-o/--output"``, ``"--dump"``,
        ``"DIR"``), for the message.
    kind : {"file", "dir"}
        What the command writes there: one file, or files inside a directory.
    atomic : bool
        A file written to a temporary file beside it and renamed over it (a result
        file): its directory must take new files even where the file itself exists.
        Otherwise an existing file is opened for writing (a table, a dump), so it must
        be writable itself.
    replace_hdf5 : bool
        Whether an existing HDF5 file may be written over.  False for text and dump
        outputs, which would destroy a result file (``reduce r.h5 -o r.h5``); result
        writers pass True and check what the file holds themselves
        (:func:`sphstudy.campaign.store.check_output`).
    nothing : str
        What the refusal says was not done (``"computed"``, ``"copied"``).

    Returns
    -------
    pathlib.Path
        Where to write: ``path`` with the symlinks of its last component followed
        (:func:`resolve_link`).

    Raises
    ------
    OutputPathError
        One line naming the option, the path and what is wrong: empty, a directory
        where a file goes (or a file where a directory goes), an HDF5 file a text output
        would destroy, a parent that is a file, or a directory that cannot be made or
        written (with the system's reason).
    """
    if kind not in ("file", "dir"):
        raise ValueError(f"kind must be 'file' or 'dir', got {kind!r}")
    what = "a file path" if kind == "file" else "a directory"
    # an empty argument is Path('.'), the current directory: never what was meant
    if not str(path).strip():
        raise OutputPathError(f"{option} is empty; it takes {what}")
    given = path
    try:
        path = resolve_link(path)
    except OutputPathError as exc:
        raise OutputPathError(f"{option}: {exc}") from None
    shown = str(given) if path == Path(given) else f"{given} (a symlink to {path})"

    def refuse(reason: str) -> OutputPathError:
        return OutputPathError(f"cannot write {option} {shown}: {reason}; nothing was "
                               f"{nothing} — choose another {option} or fix the "
                               "directory")  # fmt: skip

    if kind == "file":
        if path.is_dir():
            raise refuse(f"it is a directory, and {option} takes a file path (e.g. "
                         f"{Path(given) / 'name'})")  # fmt: skip
        directory = path.parent
    else:
        if path.exists() and not path.is_dir():
            raise refuse(f"it is a file, and {option} takes a directory")
        directory = path
    if kind == "file" and path.exists() and not path.is_file():
        return path  # a device or a pipe (/dev/stdout): its own writes say what fails
    if kind == "file" and path.is_file():
        if not replace_hdf5 and _is_hdf5(path):
            raise refuse("it is an HDF5 file (a result?), which this output would destroy")
        if not atomic:
            _probe_file(path, refuse)
            return path
    # the directory, or where its first missing part would be made: nothing is made here,
    # so a refusal (of this output or the next one checked) leaves no trace
    ancestor = directory
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        made = "" if ancestor == directory else f", so {directory} cannot be made"
        raise refuse(f"{ancestor} is a file, not a directory{made}")
    _probe_directory(ancestor, refuse)
    return path


def _reason(exc: OSError) -> str:
    return f"{exc.strerror or exc} ({exc.filename})" if exc.filename else str(exc.strerror or exc)


def _probe_directory(directory: Path, refuse) -> None:
    """Create and remove a file in ``directory``, the one test every file system answers."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".sphstudy-probe-", dir=directory)
    except OSError as exc:
        raise refuse(f"{exc.strerror or exc} ({directory})") from None
    os.close(fd)
    os.unlink(probe)


def _probe_file(path: Path, refuse) -> None:
    """Open an existing file for appending (nothing is written, its bytes stay as they are)."""
    try:
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise refuse(_reason(exc)) from None


def _is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            # HDF5 puts its signature at 0, 512, 1024, … (a user block before it)
            for offset in (0, 512, 1024, 2048):
                fh.seek(offset)
                if fh.read(8) == HDF5_SIGNATURE:
                    return True
    except OSError:
        return False
    return False
