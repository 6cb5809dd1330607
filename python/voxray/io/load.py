"""The one entry point for reading volumes."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from voxray._errors import LimitError, ParameterError, ReadError, VoxrayError
from voxray.io.paths import checked
from voxray.volume import Volume

__all__ = ["load", "channel_count", "format_of", "DEFAULT_MAX_VOXELS", "check_voxel_count", "SAMPLE_PREFIX", "FORMATS"]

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
        dims = "x".join(_compact(int(n)) for n in shape)
        raise LimitError(
            f"cannot read {path!r}: its header claims {_compact(count)} voxels ({dims}), above the limit of "
            f"{_compact(max_voxels)} (raise it with max_voxels / --max-voxels)"
        )


def _compact(n: int) -> str:
    """A count for a message: as is up to twelve digits, else as a power of ten."""
    return str(n) if abs(n) < 10**12 else f"{float(n):.3e}"


#: File types :func:`load` reads, by name (content is checked too).
FORMATS = {
    "nifti": (".nii", ".nii.gz"),
    "nrrd": (".nrrd", ".nhdr"),
    "metaimage": (".mha", ".mhd"),
    "tiff": (".tif", ".tiff"),
    "dicom": (".dcm", ".ima"),
    "zarr": (".zarr",),
    "npy": (".npy",),
    "raw": (".raw",),
}


def _kind(path: Path) -> str:
    """The format of ``path``, by folder layout, name, then magic bytes."""
    from voxray.io.dicom import is_dicom_file
    from voxray.io.zarr_io import is_zarr

    if path.is_dir():
        if is_zarr(path):
            return "zarr"
        if any(is_dicom_file(f) for f in _first_files(path)):
            return "dicom"
        return "slices"
    name = path.name.lower()
    for kind, suffixes in FORMATS.items():
        if name.endswith(suffixes):
            return kind
    try:
        with open(path, "rb") as f:
            head = f.read(352)
    except OSError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e.strerror or e}") from None
    if head[:6] == b"\x93NUMPY":
        return "npy"
    if head[:4] == b"NRRD":
        return "nrrd"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if len(head) >= 132 and head[128:132] == b"DICM":
        return "dicom"
    if head[:2] == _GZIP_MAGIC or (len(head) >= 348 and head[344:348] in (b"n+1\x00", b"ni1\x00", b"n+2\x00")):
        return "nifti"
    raise ReadError(
        f"cannot read {str(path)!r}: unknown file type (known: .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .tif, "
        f".dcm or a DICOM folder, .zarr, .npy, .raw, a folder of slices, or {SAMPLE_PREFIX}NAME)"
    )


def _first_files(folder: Path, n: int = 20):
    out = []
    for f in sorted(folder.iterdir()):
        if f.is_file() and not f.name.startswith("."):
            out.append(f)
            if len(out) >= n:
                break
    return out


def load(
    path: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    max_voxels: int = DEFAULT_MAX_VOXELS,
    series: str | None = None,
    level: int = 0,
    frame: int | None = None,
    channel: int | None = None,
    shape: Sequence[int] | None = None,
    dtype: str | None = None,
    endian: str = "little",
    spacing: Sequence[float] | None = None,
    offset: int = 0,
) -> Volume:
    """Read a volume from a file or folder, or make a built-in sample.

    Parameters
    ----------
    path : str, path-like, or list of them
        A list is read as the files of a DICOM series. Otherwise: NIfTI-1/2 (``.nii``, ``.nii.gz``), NRRD (``.nrrd``, ``.nhdr``), MetaImage (``.mha``,
        ``.mhd``), TIFF stacks (multi-page, ImageJ, OME-TIFF), a DICOM series (a folder, or
        one file of it), zarr / OME-Zarr (``.zarr``), a folder of 2D TIFF or PNG slices,
        numpy ``.npy`` (indexed ``[z, y, x]``), headerless raw (``.raw`` with a voxray JSON
        sidecar, or any file or glob with ``shape`` and ``dtype``), or ``sample:NAME`` for a
        built-in phantom (:data:`voxray.phantoms.SAMPLES`).
    max_voxels : int
        Refuse inputs whose header claims more voxels, before reading them.
    series : str, optional
        DICOM: the SeriesInstanceUID to read (default: the series with the most files).
    level : int
        OME-Zarr: the multiscale level (0 is the finest).
    frame : int, optional
        A 4D NIfTI series (time, or several volumes) or an OME-Zarr image with a ``t`` axis:
        the 3D frame to read (0-based). A series read without it says how many frames it has.
    channel : int, optional
        An image with channels: the one to read (0-based): OME-Zarr ``c``, OME-TIFF and
        ImageJ channels or RGB samples, multi-component NRRD and MetaImage, RGB(A) NIfTI,
        or a 4D NIfTI whose fourth axis holds channels. An image with channels read without
        it says how many it has; :func:`channel_count` tells without reading voxels.
    shape, dtype, endian, spacing, offset
        Raw files: ``(Z, Y, X)`` (or ``(Y, X)`` per slice for a glob), numpy dtype name,
        ``"little"`` or ``"big"``, spacing ``(z, y, x)``, bytes to skip. ``spacing`` also
        overrides the spacing of any format that has none.

    Returns
    -------
    Volume
        Medical formats come in RAS+ world coordinates (DICOM, NRRD and MetaImage LPS are
        converted).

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
    if isinstance(path, (list, tuple)):
        from voxray.io.dicom import read_dicom

        missing = [str(f) for f in path if not Path(f).exists()]
        if missing:
            raise ReadError(f"cannot read {missing[0]!r}: no such file")
        for f in path:
            checked(f)
        return read_dicom([Path(f) for f in path], series=series, max_voxels=max_voxels)
    text = os.fspath(path)
    if isinstance(text, str) and text.startswith(SAMPLE_PREFIX):
        from voxray import phantoms

        return phantoms.sample(text[len(SAMPLE_PREFIX):])
    if shape is not None or dtype is not None:
        from voxray.io.raw import read_raw

        if shape is None or dtype is None:
            raise ParameterError("invalid parameter `shape`: raw input needs both shape and dtype")
        return read_raw(str(text), shape=shape, dtype=dtype, endian=endian, spacing=spacing or (1.0, 1.0, 1.0),
                        offset=offset, max_voxels=max_voxels)
    p = Path(text)
    if not p.exists():
        raise ReadError(f"cannot read {text!r}: no such file")
    checked(p, folder=True)
    try:
        kind = _kind(p)
        if frame is not None and kind not in ("nifti", "zarr"):
            raise ParameterError(f"invalid parameter `frame`: frames are read from 4D NIfTI and OME-Zarr series, "
                                 f"not {kind}")
        if channel is not None and kind not in _WITH_CHANNELS:
            raise ParameterError(f"invalid parameter `channel`: {kind} images have no channels")
        vol = _read(p, kind, max_voxels=max_voxels, series=series, level=level, frame=frame, channel=channel)
    except VoxrayError:
        raise
    except MemoryError:
        raise LimitError(f"cannot read {text!r}: not enough memory for its voxels (lower max_voxels)") from None
    except Exception as e:  # a library's own error on a damaged file: still one clear line
        raise ReadError(f"cannot read {text!r}: damaged or unsupported file ({type(e).__name__}: {e})") from None
    if spacing is not None:
        notes = vol.notes
        vol = Volume(vol.data, spacing=spacing, origin=vol.origin, direction=vol.direction, name=vol.name)
        vol.notes = notes
    return vol


#: The formats whose readers take ``channel``.
_WITH_CHANNELS = ("nifti", "nrrd", "metaimage", "tiff", "zarr")


def _read(p: Path, kind: str, *, max_voxels: int, series: str | None, level: int,
          frame: int | None = None, channel: int | None = None) -> Volume:
    """Dispatch to the reader for ``kind``."""
    if kind == "nifti":
        from voxray.io.nifti import read_nifti

        vol = read_nifti(p, max_voxels=max_voxels, frame=frame, channel=channel)
    elif kind == "nrrd":
        from voxray.io.nrrd import read_nrrd

        vol = read_nrrd(p, max_voxels=max_voxels, channel=channel)
    elif kind == "metaimage":
        from voxray.io.metaimage import read_metaimage

        vol = read_metaimage(p, max_voxels=max_voxels, channel=channel)
    elif kind == "tiff":
        from voxray.io.tiff import read_tiff

        vol = read_tiff(p, max_voxels=max_voxels, channel=channel)
    elif kind == "slices":
        from voxray.io.tiff import read_slice_folder

        vol = read_slice_folder(p, max_voxels=max_voxels)
    elif kind == "dicom":
        from voxray.io.dicom import list_series, read_dicom

        if p.is_file() and series is None:
            # One file: read the series it belongs to, from its folder.
            own = [s for s in list_series(p.parent) if p.resolve() in [f.resolve() for f in s.files]]
            series = own[0].uid if own else None
            p = p.parent
        vol = read_dicom(p, series=series, max_voxels=max_voxels)
    elif kind == "zarr":
        from voxray.io.zarr_io import read_zarr

        vol = read_zarr(p, level=level, max_voxels=max_voxels, channel=channel, frame=frame)
    elif kind == "raw":
        from voxray.io.raw import read_raw_with_sidecar

        vol = read_raw_with_sidecar(p, max_voxels=max_voxels)
    else:
        vol = _read_npy(p, max_voxels)
    return vol


def frame_count(path: str | os.PathLike, **kw) -> int:
    """How many 3D frames :func:`load` finds in ``path``: the fourth axis of a 4D NIfTI, the
    ``t`` axis of an OME-Zarr image, 1 for anything else; ``kw`` as for :func:`load`.

    Examples
    --------
    >>> from voxray.io.load import frame_count
    >>> frame_count("sample:ball")
    1
    """
    import re

    try:
        load(path, max_voxels=1, **kw)
    except ReadError as e:
        m = re.search(r"a (?:4D )?series of (\d+) (?:frames|time points)", str(e))
        if m:
            return int(m.group(1))
        if re.search(r": \d+ channels; read one with channel=C", str(e)):
            return 1
        raise
    except LimitError:
        pass
    return 1


def channel_count(path: str | os.PathLike, *, channel_axis: str = "c", **kw) -> int:
    """How many channels :func:`load` finds in ``path`` (1 for an image without a channel
    axis), from what the reader says when asked for none; ``kw`` as for :func:`load`.

    ``channel_axis="t"`` counts the entries of a series' fourth axis instead (a 4D NIfTI, an
    OME-Zarr ``t``), for a file whose volumes there are channels, not time points.

    Examples
    --------
    >>> from voxray.io.load import channel_count
    >>> channel_count("sample:ball")
    1
    """
    import re

    if channel_axis == "t":
        return frame_count(path, **kw)
    if channel_axis != "c":
        raise ParameterError(f"invalid parameter `channel_axis`: 'c' or 't', got {channel_axis!r}")
    try:
        load(path, max_voxels=1, **kw)
    except ReadError as e:
        m = re.search(r": (\d+) channels; read one with channel=C", str(e))
        if m:
            return int(m.group(1))
        if "frame" in str(e) and "series" in str(e):
            return 1
        raise
    except LimitError:
        pass
    return 1


def gzip_size(path: Path) -> int | None:
    """The uncompressed size a gzip file declares in its trailer (modulo 2^32), or None."""
    try:
        with open(path, "rb") as f:
            if f.read(2) != _GZIP_MAGIC:
                return None
            f.seek(-4, os.SEEK_END)
            return int.from_bytes(f.read(4), "little")
    except OSError:
        return None


def check_data_size(path: str, need: int, have: int | None, what: str = "the file") -> None:
    """Refuse a header whose voxels need more bytes than ``what`` holds."""
    if have is not None and need > have:
        raise ReadError(f"cannot read {path!r}: the header needs {need} bytes of voxels, {what} holds {have}")


def format_of(path: str | os.PathLike) -> str:
    """The format name :func:`load` would use for ``path`` (``"sample"`` for samples).

    Examples
    --------
    >>> from voxray.io.load import format_of
    >>> format_of("sample:ball")
    'sample'
    """
    text = os.fspath(path)
    if isinstance(text, str) and text.startswith(SAMPLE_PREFIX):
        return "sample"
    p = Path(text)
    if not p.exists():
        raise ReadError(f"cannot read {text!r}: no such file")
    return _kind(checked(p, folder=True))


def _read_npy(path: Path, max_voxels: int) -> Volume:
    checked(path)
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise ReadError(f"cannot read {str(path)!r}: not a valid .npy file ({e})") from None
    if arr.ndim != 3:
        raise ReadError(f"cannot read {str(path)!r}: need a 3D array, found shape {arr.shape}")
    check_voxel_count(str(path), arr.shape, max_voxels)
    return Volume(np.asarray(arr), name=path.name)
