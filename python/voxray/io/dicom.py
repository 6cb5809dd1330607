"""DICOM through pydicom: series of single-frame files, and multi-frame files (enhanced CT
and MR, RT dose grids and other frame stacks), with their geometry.

Slices are ordered by the projection of their ImagePositionPatient onto the slice normal (the
cross product of the two ImageOrientationPatient directions), never by file name or
InstanceNumber; the slice spacing comes from those positions, not from SliceThickness.
Duplicate positions, missing slices and uneven spacing are reported as errors naming the
positions. Where the positions drift sideways from slice to slice (a tilted CT gantry), the
volume keeps the sheared grid they describe: its third axis runs from slice to slice, not
along the normal, so every voxel sits where the scanner put it (``Volume.notes`` says the
tilt). RescaleSlope / RescaleIntercept (per frame, for enhanced files) and RT dose's
DoseGridScaling are applied. Compressed pixel data (JPEG, JPEG 2000, JPEG-LS, RLE) is decoded
where pydicom has a decoder for it (``pip install 'voxray[dicom]'`` adds pylibjpeg's).
DICOM's patient coordinates are LPS; voxray's medical world is RAS+ (as NIfTI's), so x and y
are negated.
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
        if "ImagePositionPatient" not in ds and not _multiframe(ds):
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
        uid = ds.get("SeriesInstanceUID")
        # A file without a series UID, or a multi-frame file, is a series of its own.
        key = str(uid) if uid and not _multiframe(ds) else f"file:{f}"
        info = groups.setdefault(
            key, SeriesInfo(str(uid or "(no SeriesInstanceUID)"), str(ds.get("SeriesDescription", "")),
                            str(ds.get("Modality", "")))
        )
        info.files.append(f)
    return sorted(groups.values(), key=lambda s: -s.count)


def _multiframe(ds) -> bool:
    try:
        return int(ds.get("NumberOfFrames", 1) or 1) > 1 or "PerFrameFunctionalGroupsSequence" in ds
    except (TypeError, ValueError):
        return False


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
    if isinstance(source, (str, os.PathLike)) and Path(source).is_file() and series is None:
        return _read_file_series(Path(source), max_voxels)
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


def _read_file_series(path: Path, max_voxels: int) -> Volume:
    """The series of one file given by name: that file alone when it is multi-frame or names
    no series, else the files beside it with its SeriesInstanceUID (and only those)."""
    import pydicom

    name = str(path)
    try:
        ds = pydicom.dcmread(path, stop_before_pixels=True)
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: not a readable DICOM file ({e})") from None
    uid = ds.get("SeriesInstanceUID")
    if _multiframe(ds) or not uid:
        return _read_series(name, SeriesInfo(str(uid), "", str(ds.get("Modality", "")), [path]), max_voxels)
    here = path.resolve()
    same = [s for s in list_series(path.parent) if s.uid == str(uid) and here in [f.resolve() for f in s.files]]
    if not same:
        same = [SeriesInfo(str(uid), "", str(ds.get("Modality", "")), [path])]
    return _read_series(name, same[0], max_voxels)


def _read_series(name: str, info: SeriesInfo, max_voxels: int) -> Volume:
    import pydicom

    heads = [pydicom.dcmread(f, stop_before_pixels=True) for f in info.files]
    if len(heads) == 1 and _multiframe(heads[0]):
        return _read_multiframe(name, info.files[0], max_voxels)
    first = heads[0]
    rows, cols = int(first.get("Rows", 0)), int(first.get("Columns", 0))
    if rows <= 0 or cols <= 0:
        raise ReadError(f"cannot read {name!r}: slice {info.files[0].name} has no Rows/Columns")
    iop = _vec(first, "ImageOrientationPatient", 6, name)
    ps = _vec(first, "PixelSpacing", 2, name)
    for f, ds in zip(info.files, heads):
        if (int(ds.get("Rows", 0)), int(ds.get("Columns", 0))) != (rows, cols):
            raise ReadError(f"cannot read {name!r}: slice {f.name} is {ds.get('Rows')}x{ds.get('Columns')}, "
                            f"others {rows}x{cols}")
        if not np.allclose(_vec(ds, "ImageOrientationPatient", 6, name), iop, atol=1e-4):
            raise ReadError(f"cannot read {name!r}: slice {f.name} has a different ImageOrientationPatient")
    check_voxel_count(name, (len(heads), rows, cols), max_voxels)
    pos = np.array([_vec(ds, "ImagePositionPatient", 3, name) for ds in heads])
    fallback = float(first.get("SpacingBetweenSlices", first.get("SliceThickness", 1.0)) or 1.0)
    order, origin, direction, spacing, tilt = _stack(name, pos, iop, [f.name for f in info.files], fallback)
    files = [info.files[i] for i in order]
    data = np.empty((len(files), rows, cols), dtype=np.float32)
    slopes = []
    for n, f in enumerate(files):
        ds = pydicom.dcmread(f)
        px = _pixels(name, f, ds)
        if px.shape != (rows, cols):
            raise ReadError(f"cannot read {name!r}: {f.name} holds pixel data of shape {px.shape}, not one "
                            f"{rows}x{cols} frame")
        slope = float(ds.get("RescaleSlope", 1) or 1)
        inter = float(ds.get("RescaleIntercept", 0) or 0)
        slopes.append((slope, inter))
        data[n] = px * slope + inter if (slope, inter) != (1.0, 0.0) else px
    return _volume(name, _narrow(data, slopes), origin, direction, (spacing, float(ps[0]), float(ps[1])), tilt,
                   str(first.get("Modality", "")))


def _pixels(name: str, f: Path, ds) -> np.ndarray:
    """The pixel data of ``ds``, decoded; a missing decoder names what to install."""
    try:
        return ds.pixel_array
    except Exception as e:  # missing decoder, damaged pixel data
        ts = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
        tsname = getattr(ts, "name", str(ts))
        if ts is not None and getattr(ts, "is_compressed", False):
            raise ReadError(
                f"cannot read {name!r}: {f.name} uses {tsname}, which needs a decoder: pip install "
                f"'voxray[dicom]' (pylibjpeg and its plugins) ({_short(e)})"
            ) from None
        raise ReadError(f"cannot read {name!r}: the pixel data of {f.name} is damaged ({_short(e)})") from None


def _short(e: Exception) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return text[:200]


def _stack(name: str, pos: np.ndarray, iop: np.ndarray, labels: list[str], fallback: float):
    """Frames at positions ``pos`` (LPS) with orientation ``iop``, in order along the normal:
    ``(order, origin, direction, spacing, tilt)``, origin and direction in RAS+. The third
    axis runs from one frame's position to the next (sheared by a gantry tilt, which is
    returned in degrees); ``fallback`` is the spacing of a single frame."""
    row_dir, col_dir = iop[:3], iop[3:]
    normal = np.cross(row_dir, col_dir)
    if np.linalg.norm(normal) < 1e-6:
        raise ReadError(f"cannot read {name!r}: ImageOrientationPatient is degenerate")
    normal /= np.linalg.norm(normal)
    d = pos @ normal
    order = np.argsort(d, kind="stable")
    d, pos = d[order], pos[order]
    axis, tilt = normal, 0.0
    if len(d) > 1:
        gaps = np.diff(d)
        dup = np.nonzero(gaps < 1e-4 * max(1.0, float(np.abs(d).max())))[0]
        if dup.size:
            i = int(dup[0])
            raise ReadError(f"cannot read {name!r}: duplicate slice position {d[i]:.4f} mm along the normal "
                            f"({labels[order[i]]} and {labels[order[i + 1]]})")
        step = float(np.median(gaps))
        if gaps.max() > 1.5 * step:
            i = int(np.argmax(gaps))
            missing = int(round(gaps[i] / step)) - 1
            raise ReadError(f"cannot read {name!r}: {missing} missing slice(s) between positions "
                            f"{d[i]:.4f} and {d[i + 1]:.4f} mm (spacing {step:.4f} mm)")
        if (gaps.max() - gaps.min()) > GAP_TOLERANCE * step:
            raise ReadError(f"cannot read {name!r}: uneven slice spacing, {gaps.min():.4f} to {gaps.max():.4f} mm")
        # From slice to slice: along the normal, or sheared sideways by a gantry tilt.
        v = (pos[-1] - pos[0]) / (len(d) - 1)
        line = pos[0] + np.arange(len(d))[:, None] * v
        off = float(np.abs(pos - line).max())
        if off > 0.05 * float(np.linalg.norm(v)) + 1e-3:
            raise ReadError(f"cannot read {name!r}: the slice positions do not lie on a line (off by up to "
                            f"{off:.3f} mm)")
        spacing = float(np.linalg.norm(v))
        tilt = float(np.degrees(np.arccos(min(1.0, abs(float(v @ normal)) / spacing))))
        if tilt > 0.01:
            axis = v / spacing
        else:
            spacing, tilt = step, 0.0
    else:
        spacing = fallback
    direction = _LPS_TO_RAS @ np.stack([row_dir, col_dir, axis], axis=1)
    return order, _LPS_TO_RAS @ pos[0], direction, spacing, tilt


def _volume(name: str, data: np.ndarray, origin, direction, spacing, tilt: float, modality: str = "") -> Volume:
    vol = Volume(data, spacing=spacing, origin=origin, direction=direction, name=Path(name).name)
    vol.modality = modality.strip().upper() or None
    if tilt:
        vol.notes["gantry tilt"] = f"{tilt:.2f} degrees (kept as a sheared grid: each slice where the scanner put it)"
    return vol


def _item(ds, per_frame, group: str, key: str):
    """Attribute ``key`` of functional group ``group``: the frame's own, else the shared one."""
    for source in (per_frame, ds.get("SharedFunctionalGroupsSequence", [None])[0] if
                   ds.get("SharedFunctionalGroupsSequence") else None):
        if source is None or group not in source:
            continue
        seq = source.get(group)
        if seq and key in seq[0]:
            return seq[0].get(key)
    return None


def _read_multiframe(name: str, path: Path, max_voxels: int) -> Volume:
    """A multi-frame file: enhanced CT / MR (per-frame functional groups), RT dose
    (GridFrameOffsetVector, DoseGridScaling) or a plain stack of frames."""
    import pydicom

    head = pydicom.dcmread(path, stop_before_pixels=True)
    frames = int(head.get("NumberOfFrames", 1) or 1)
    rows, cols = int(head.get("Rows", 0)), int(head.get("Columns", 0))
    if rows <= 0 or cols <= 0 or frames <= 0:
        raise ReadError(f"cannot read {name!r}: a multi-frame file without Rows, Columns or NumberOfFrames")
    check_voxel_count(name, (frames, rows, cols), max_voxels)
    per = head.get("PerFrameFunctionalGroupsSequence")
    if per is not None and len(per) != frames:
        raise ReadError(f"cannot read {name!r}: {len(per)} per-frame groups for {frames} frames")
    items = list(per) if per is not None else [None] * frames
    labels = [f"frame {k + 1}" for k in range(frames)]

    def vec(value, n, what):
        try:
            v = np.array([float(x) for x in value], dtype=np.float64)
        except (TypeError, ValueError):
            v = np.zeros(0)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ReadError(f"cannot read {name!r}: no valid {what}")
        return v

    slopes = [(1.0, 0.0)] * frames
    if per is not None or "SharedFunctionalGroupsSequence" in head:  # enhanced: functional groups
        iop = vec(_item(head, items[0], "PlaneOrientationSequence", "ImageOrientationPatient"), 6,
                  "ImageOrientationPatient")
        ps = vec(_item(head, items[0], "PixelMeasuresSequence", "PixelSpacing"), 2, "PixelSpacing")
        for k in range(frames):
            o = _item(head, items[k], "PlaneOrientationSequence", "ImageOrientationPatient")
            if o is not None and not np.allclose(vec(o, 6, "ImageOrientationPatient"), iop, atol=1e-4):
                raise ReadError(f"cannot read {name!r}: frame {k + 1} has a different ImageOrientationPatient")
        pos = np.array([vec(_item(head, items[k], "PlanePositionSequence", "ImagePositionPatient"), 3,
                            f"ImagePositionPatient of frame {k + 1}") for k in range(frames)])
        for k in range(frames):
            slope = _item(head, items[k], "PixelValueTransformationSequence", "RescaleSlope")
            inter = _item(head, items[k], "PixelValueTransformationSequence", "RescaleIntercept")
            slopes[k] = (float(slope if slope is not None else 1.0), float(inter if inter is not None else 0.0))
        thick = _item(head, items[0], "PixelMeasuresSequence", "SliceThickness")
        fallback = float(thick or 1.0)
    else:
        iop = _vec(head, "ImageOrientationPatient", 6, name)
        ps = _vec(head, "PixelSpacing", 2, name)
        p0 = _vec(head, "ImagePositionPatient", 3, name)
        normal = np.cross(iop[:3], iop[3:])
        normal /= max(float(np.linalg.norm(normal)), 1e-12)
        offsets = head.get("GridFrameOffsetVector")
        if offsets is not None:
            off = vec(offsets, frames, "GridFrameOffsetVector (one offset per frame)")
            # Relative offsets start at 0; absolute ones at the first frame's position.
            if off[0] != 0 and abs(off[0] - float(p0 @ normal)) < 1e-3:
                off = off - off[0]
        else:
            gap = float(head.get("SpacingBetweenSlices", head.get("SliceThickness", 1.0)) or 1.0)
            off = np.arange(frames) * gap
        pos = p0[None, :] + off[:, None] * normal[None, :]
        scale = float(head.get("DoseGridScaling", 1.0) or 1.0)
        slope = float(head.get("RescaleSlope", 1) or 1) * scale
        inter = float(head.get("RescaleIntercept", 0) or 0)
        slopes = [(slope, inter)] * frames
        fallback = float(head.get("SliceThickness", 1.0) or 1.0)
    order, origin, direction, spacing, tilt = _stack(name, pos, iop, labels, fallback)
    px = _pixels(name, path, pydicom.dcmread(path))
    px = px.reshape((frames, rows, cols)) if px.size == frames * rows * cols else px
    if px.shape != (frames, rows, cols):
        raise ReadError(f"cannot read {name!r}: pixel data of shape {px.shape}, not {frames} frames of {rows}x{cols}")
    data = np.empty((frames, rows, cols), dtype=np.float32)
    for n, k in enumerate(order):
        slope, inter = slopes[k]
        data[n] = px[k] * slope + inter if (slope, inter) != (1.0, 0.0) else px[k]
    return _volume(name, _narrow(data, [slopes[k] for k in order]), origin, direction,
                   (spacing, float(ps[0]), float(ps[1])), tilt, str(head.get("Modality", "")))


def _narrow(data: np.ndarray, slopes) -> np.ndarray:
    """Integer-valued data back to uint16 / int16 when the values fit, else float32."""
    if all(float(s).is_integer() and float(i).is_integer() for s, i in slopes):
        lo, hi = float(data.min()), float(data.max())
        if 0 <= lo and hi <= 65535:
            return data.astype(np.uint16)
        if -32768 <= lo and hi <= 32767:
            return data.astype(np.int16)
    return data
