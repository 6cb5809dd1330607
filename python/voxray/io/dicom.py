"""DICOM series through pydicom: grouped by series, sorted along the slice normal.

Slices are ordered by the projection of ImagePositionPatient onto the slice normal (the cross
product of the two ImageOrientationPatient directions), never by file name or
InstanceNumber; the slice spacing comes from those positions, not from SliceThickness.
Duplicate positions, missing slices and uneven spacing are reported as errors naming the
positions. RescaleSlope / RescaleIntercept are applied. DICOM's patient coordinates are LPS;
voxray's medical world is RAS+ (as NIfTI's), so x and y are negated.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from voxray._errors import ReadError
from voxray.io.load import check_voxel_count
from voxray.io.paths import allowed
from voxray.volume import Volume

__all__ = ["SeriesInfo", "list_series", "read_dicom", "is_dicom_file"]

#: Relative spread of slice gaps tolerated before the spacing counts as uneven.
GAP_TOLERANCE = 0.01
_LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


@dataclass
class SeriesInfo:
    """One series found in a set of files."""

    uid: str
    description: str
    modality: str
    files: list[Path] = field(default_factory=list)

    @property
    def count(self) -> int:
        """Number of files (slices) in the series."""
        return len(self.files)


def is_dicom_file(path: Path) -> bool:
    """Whether ``path`` starts with the DICOM preamble and ``DICM`` magic.

    Examples
    --------
    >>> from pathlib import Path
    >>> from voxray.io.dicom import is_dicom_file
    >>> is_dicom_file(Path(__file__))
    False
    """
    try:
        with open(path, "rb") as f:
            head = f.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:132] == b"DICM"


def _files(source: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if p.is_dir():
            return sorted(f for f in p.rglob("*") if not f.name.startswith(".") and allowed(f))
        return [p]
    return [Path(f) for f in source]


def _headers(files: Iterable[Path]):
    import pydicom
    from pydicom.errors import InvalidDicomError

    for f in files:
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
        except (InvalidDicomError, OSError, EOFError, ValueError, TypeError, AttributeError, KeyError):
            continue
        if "PixelData" not in ds and "ImagePositionPatient" not in ds:
            continue
        yield f, ds


def list_series(source) -> list[SeriesInfo]:
    """The image series among DICOM files (a folder, searched recursively, or a list).

    Files that are not DICOM images are left out. Largest series first.

    Examples
    --------
    >>> from voxray.io.dicom import list_series
    >>> list_series([])
    []
    """
    groups: dict[str, SeriesInfo] = {}
    for f, ds in _headers(_files(source)):
        uid = str(ds.get("SeriesInstanceUID", "(no SeriesInstanceUID)"))
        info = groups.setdefault(
            uid, SeriesInfo(uid, str(ds.get("SeriesDescription", "")), str(ds.get("Modality", "")))
        )
        info.files.append(f)
    return sorted(groups.values(), key=lambda s: -s.count)


def _vec(ds, key, n, name):
    v = ds.get(key)
    if v is None or len(v) != n:
        raise ReadError(f"cannot read {name!r}: slice has no valid {key}")
    return np.array([float(x) for x in v], dtype=np.float64)


def read_dicom(source, *, series: str | None = None, max_voxels: int) -> Volume:
    """Read one DICOM series as a Volume (see the module docstring for the rules).

    Parameters
    ----------
    source : folder, file or list of files
        Where the slices are.
    series : str, optional
        SeriesInstanceUID to read; default the series with the most files.
    max_voxels : int
        Refuse series larger than this before reading pixel data.
    """
    name = str(source) if isinstance(source, (str, os.PathLike)) else f"{len(source)} files"
    found = list_series(source)
    if not found:
        raise ReadError(f"cannot read {name!r}: no DICOM image files found")
    if series is None:
        chosen = found[0]
    else:
        match = [s for s in found if s.uid == series]
        if not match:
            have = ", ".join(f"{s.uid} ({s.count} files)" for s in found)
            raise ReadError(f"cannot read {name!r}: no series {series!r}; found {have}")
        chosen = match[0]
    return _read_series(name, chosen, max_voxels)


def _read_series(name: str, info: SeriesInfo, max_voxels: int) -> Volume:
    import pydicom

    heads = [pydicom.dcmread(f, stop_before_pixels=True) for f in info.files]
    first = heads[0]
    rows, cols = int(first.get("Rows", 0)), int(first.get("Columns", 0))
    if rows <= 0 or cols <= 0:
        raise ReadError(f"cannot read {name!r}: slice {info.files[0].name} has no Rows/Columns")
    iop = _vec(first, "ImageOrientationPatient", 6, name)
    ps = _vec(first, "PixelSpacing", 2, name)
    row_dir, col_dir = iop[:3], iop[3:]
    normal = np.cross(row_dir, col_dir)
    if np.linalg.norm(normal) < 1e-6:
        raise ReadError(f"cannot read {name!r}: ImageOrientationPatient is degenerate")
    normal /= np.linalg.norm(normal)
    for f, ds in zip(info.files, heads):
        if (int(ds.get("Rows", 0)), int(ds.get("Columns", 0))) != (rows, cols):
            raise ReadError(f"cannot read {name!r}: slice {f.name} is {ds.get('Rows')}x{ds.get('Columns')}, "
                            f"others {rows}x{cols}")
        if not np.allclose(_vec(ds, "ImageOrientationPatient", 6, name), iop, atol=1e-4):
            raise ReadError(f"cannot read {name!r}: slice {f.name} has a different ImageOrientationPatient")
    check_voxel_count(name, (len(heads), rows, cols), max_voxels)
    pos = np.array([_vec(ds, "ImagePositionPatient", 3, name) for ds in heads])
    d = pos @ normal
    order = np.argsort(d, kind="stable")
    d = d[order]
    files = [info.files[i] for i in order]
    heads = [heads[i] for i in order]
    if len(d) > 1:
        gaps = np.diff(d)
        dup = np.nonzero(gaps < 1e-4 * max(1.0, float(np.abs(d).max())))[0]
        if dup.size:
            i = int(dup[0])
            raise ReadError(f"cannot read {name!r}: duplicate slice position {d[i]:.4f} mm along the normal "
                            f"({files[i].name} and {files[i + 1].name})")
        step = float(np.median(gaps))
        if gaps.max() > 1.5 * step:
            i = int(np.argmax(gaps))
            missing = int(round(gaps[i] / step)) - 1
            raise ReadError(f"cannot read {name!r}: {missing} missing slice(s) between positions "
                            f"{d[i]:.4f} and {d[i + 1]:.4f} mm (spacing {step:.4f} mm)")
        if (gaps.max() - gaps.min()) > GAP_TOLERANCE * step:
            raise ReadError(f"cannot read {name!r}: uneven slice spacing, {gaps.min():.4f} to {gaps.max():.4f} mm")
    else:
        step = float(first.get("SpacingBetweenSlices", first.get("SliceThickness", 1.0)) or 1.0)
    data = np.empty((len(files), rows, cols), dtype=np.float32)
    slopes = []
    for n, f in enumerate(files):
        ds = pydicom.dcmread(f)
        try:
            px = ds.pixel_array
        except Exception as e:  # missing decoder, damaged pixel data
            ts = getattr(ds.file_meta, "TransferSyntaxUID", None)
            tsname = getattr(ts, "name", str(ts))
            raise ReadError(
                f"cannot read {name!r}: {f.name} uses {tsname}, which needs a decoder: "
                f"pip install pylibjpeg pylibjpeg-libjpeg pylibjpeg-openjpeg (or python-gdcm) ({e})"
            ) from None
        if px.shape != (rows, cols):
            raise ReadError(f"cannot read {name!r}: {f.name} holds pixel data of shape {px.shape}, not one frame")
        slope = float(ds.get("RescaleSlope", 1) or 1)
        inter = float(ds.get("RescaleIntercept", 0) or 0)
        slopes.append((slope, inter))
        data[n] = px * slope + inter if (slope, inter) != (1.0, 0.0) else px
    data = _narrow(data, slopes)
    direction_lps = np.stack([row_dir, col_dir, normal], axis=1)
    origin = _LPS_TO_RAS @ pos[order[0]]
    direction = _LPS_TO_RAS @ direction_lps
    return Volume(data, spacing=(step, float(ps[0]), float(ps[1])), origin=origin, direction=direction,
                  name=Path(name).name)


def _narrow(data: np.ndarray, slopes) -> np.ndarray:
    """Integer-valued data back to uint16 / int16 when the values fit, else float32."""
    if all(float(s).is_integer() and float(i).is_integer() for s, i in slopes):
        lo, hi = float(data.min()), float(data.max())
        if 0 <= lo and hi <= 65535:
            return data.astype(np.uint16)
        if -32768 <= lo and hi <= 32767:
            return data.astype(np.int16)
    return data
