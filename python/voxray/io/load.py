"""The one entry point for reading volumes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from voxray._errors import LimitError, ReadError
from voxray.volume import Volume

__all__ = ["load", "DEFAULT_MAX_VOXELS", "check_voxel_count", "SAMPLE_PREFIX"]

#: Default voxel limit, checked against a header before anything is allocated.
DEFAULT_MAX_VOXELS = 2**31
#: Prefix that names a built-in sample instead of a file.
SAMPLE_PREFIX = "sample:"

_GZIP_MAGIC = b"\x1f\x8b"


def check_voxel_count(path: str, shape, max_voxels: int) -> None:
    """Refuse a volume whose header claims more than ``max_voxels`` voxels."""
    count = 1
    for n in shape:
        count *= int(n)
    if count > max_voxels:
        raise LimitError(
            f"cannot read {path!r}: its header claims {count} voxels {tuple(int(n) for n in shape)}, "
            f"above the limit of {max_voxels} (raise it with max_voxels / --max-voxels)"
        )


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith((".nii", ".nii.gz")):
        return "nifti"
    if name.endswith(".npy"):
        return "npy"
    # By content, for files with unusual names.
    try:
        with open(path, "rb") as f:
            head = f.read(352)
    except OSError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e.strerror or e}") from None
    if head[:6] == b"\x93NUMPY":
        return "npy"
    if head[:2] == _GZIP_MAGIC or (len(head) >= 348 and head[344:348] in (b"n+1\x00", b"ni1\x00", b"n+2\x00")):
        return "nifti"
    raise ReadError(
        f"cannot read {str(path)!r}: unknown file type (known: .nii, .nii.gz, .npy, or {SAMPLE_PREFIX}NAME)"
    )


def load(path: str | os.PathLike, *, max_voxels: int = DEFAULT_MAX_VOXELS) -> Volume:
    """Read a volume from a file, or make a built-in sample.

    Parameters
    ----------
    path : str or path-like
        A NIfTI-1/2 file (``.nii``, ``.nii.gz``), a numpy ``.npy`` array indexed
        ``[z, y, x]`` (spacing 1), or ``sample:NAME`` for a built-in phantom
        (:data:`voxray.phantoms.SAMPLES`).
    max_voxels : int
        Refuse files whose header claims more voxels, before reading them.

    Returns
    -------
    Volume

    Raises
    ------
    ReadError
        The file is missing, unreadable or not a volume; the message names it.
    LimitError
        The header claims more than ``max_voxels`` voxels.

    Examples
    --------
    >>> import voxray
    >>> voxray.load("sample:ball").shape
    (64, 64, 64)
    """
    text = os.fspath(path)
    if isinstance(text, str) and text.startswith(SAMPLE_PREFIX):
        from voxray import phantoms

        return phantoms.sample(text[len(SAMPLE_PREFIX):])
    p = Path(text)
    if not p.exists():
        raise ReadError(f"cannot read {text!r}: no such file")
    if p.is_dir():
        raise ReadError(f"cannot read {text!r}: is a folder, not a volume file")
    kind = _kind(p)
    if kind == "nifti":
        from voxray.io.nifti import read_nifti

        return read_nifti(p, max_voxels=max_voxels)
    return _read_npy(p, max_voxels)


def _read_npy(path: Path, max_voxels: int) -> Volume:
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise ReadError(f"cannot read {str(path)!r}: not a valid .npy file ({e})") from None
    if arr.ndim != 3:
        raise ReadError(f"cannot read {str(path)!r}: need a 3D array, found shape {arr.shape}")
    check_voxel_count(str(path), arr.shape, max_voxels)
    return Volume(np.asarray(arr), name=path.name)
