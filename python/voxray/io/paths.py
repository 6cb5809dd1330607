"""Which files a reader may open: regular files only, and under a root folder when one is set.

Formats with separate data files (a NRRD detached header's ``data file``, MetaImage's
``ElementDataFile``, a raw file's sidecar, the files of a DICOM or slice folder, the chunks of a
zarr store) name files the caller never chose. Every reader passes every file it opens through
:func:`checked`, which refuses device files, FIFOs, sockets and folders where a file is meant
(reading ``/dev/zero`` or a FIFO never ends) and, inside :func:`confined`, anything that does
not resolve, symlinks followed, under the root (the viewer confines its reads to the folder it
serves, so a header cannot hand a client ``/etc/passwd`` as voxels).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import stat
from pathlib import Path
from typing import Iterator

from voxray._errors import ReadError

__all__ = ["allowed", "checked", "checked_tree", "confined", "current_root"]

_ROOT: contextvars.ContextVar[Path | None] = contextvars.ContextVar("voxray_read_root", default=None)


@contextlib.contextmanager
def confined(root: str | os.PathLike | None) -> Iterator[None]:
    """Within the block, readers open only files that resolve under ``root`` (None: anywhere).

    Examples
    --------
    >>> import tempfile, voxray
    >>> from voxray.io.paths import confined
    >>> with confined(tempfile.mkdtemp()):
    ...     voxray.load("/etc/hostname")
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read '/etc/hostname': it lies outside the folder being served
    """
    token = _ROOT.set(None if root is None else Path(root).resolve())
    try:
        yield
    finally:
        _ROOT.reset(token)


def current_root() -> Path | None:
    """The folder reads are confined to, or None."""
    return _ROOT.get()


def checked(path: str | os.PathLike, owner: str | os.PathLike | None = None, *, folder: bool = False) -> Path:
    """``path`` if a reader may open it: a regular file (a folder with ``folder=True``) that,
    when reads are confined, resolves under the root.

    Parameters
    ----------
    path : str or path-like
        The file about to be opened.
    owner : str or path-like, optional
        The file whose header named ``path``, for the message.
    folder : bool
        Expect a folder (DICOM, slices, zarr) instead of a file.

    Raises
    ------
    ReadError
        The path is missing, not a regular file, or outside the root.

    Examples
    --------
    >>> from voxray.io.paths import checked
    >>> checked("/dev/null")
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read '/dev/null': not a regular file (a character device)
    """
    p = Path(path)
    where = f"cannot read {str(owner)!r}: its data file {str(p)!r}" if owner is not None else f"cannot read {str(p)!r}:"
    try:
        mode = os.stat(p).st_mode  # follows symlinks: the target is what gets read
    except OSError as e:
        raise ReadError(f"{where} {e.strerror.lower() if e.strerror else 'cannot be opened'}") from None
    if folder and stat.S_ISDIR(mode):
        pass
    elif not stat.S_ISREG(mode):
        raise ReadError(f"{where} not a regular file ({_kind_of(mode)})")
    root = _ROOT.get()
    if root is not None:
        real = Path(os.path.realpath(p))
        if not real.is_relative_to(root):
            raise ReadError(f"{where} it lies outside the folder being served")
    return p


def allowed(path: str | os.PathLike) -> bool:
    """Whether :func:`checked` would let a reader open ``path`` (a folder's members are
    filtered by this: a DICOM folder's symlink out of the root is left out, not an error)."""
    try:
        checked(path)
    except ReadError:
        return False
    return True


def checked_tree(folder: str | os.PathLike, owner: str | os.PathLike | None = None, limit: int = 1_000_000) -> None:
    """Check every file under ``folder`` (a zarr store) as :func:`checked` would, when reads
    are confined; symlinked folders are followed only if they stay under the root."""
    root = _ROOT.get()
    if root is None:
        return
    checked(folder, owner, folder=True)
    seen = 0
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        for name in dirnames + filenames:
            seen += 1
            if seen > limit:
                raise ReadError(f"cannot read {str(folder)!r}: more than {limit} entries")
            full = Path(dirpath) / name
            if full.is_symlink():
                checked(full, owner or folder, folder=True)


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a plain file"
