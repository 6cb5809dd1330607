"""NRRD (``.nrrd``, detached ``.nhdr``) through pynrrd: space directions, origin, encodings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VolumeError
from voxray.io.load import check_data_size, check_voxel_count
from voxray.volume import Volume

__all__ = ["read_nrrd", "write_nrrd", "SPACE_TO_RAS"]

#: Sign flips that take each NRRD ``space`` to RAS+ world coordinates.
SPACE_TO_RAS = {
    "right-anterior-superior": (1, 1, 1),
    "ras": (1, 1, 1),
    "left-posterior-superior": (-1, -1, 1),
    "lps": (-1, -1, 1),
    "left-anterior-superior": (-1, 1, 1),
    "las": (-1, 1, 1),
    "scanner-xyz": (1, 1, 1),
    "3d-right-handed": (1, 1, 1),
}


def read_nrrd(path: Path, *, max_voxels: int) -> Volume:
    """Read a 3D NRRD file; ``space`` is turned into RAS+ when it names an anatomical frame."""
    import nrrd

    name = str(path)
    try:
        header = nrrd.read_header(name)
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: not a readable NRRD header ({e})") from None
    sizes = [int(n) for n in header.get("sizes", [])]
    if len(sizes) != 3:
        raise ReadError(f"cannot read {name!r}: need a 3D scalar image, found sizes {sizes}")
    check_voxel_count(name, sizes, max_voxels)
    _check_raw_size(path, header, sizes)
    try:
        data, header = nrrd.read(name, index_order="C")
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: the voxel data is damaged or truncated ({e})") from None
    space = str(header.get("space", "")).lower()
    flip = np.array(SPACE_TO_RAS.get(space, (1, 1, 1)), dtype=np.float64)
    dirs = header.get("space directions")
    if dirs is not None:
        lin = np.array([[np.nan] * 3 if d is None else d for d in dirs], dtype=np.float64).T  # columns i, j, k
        if np.isnan(lin).any():
            raise ReadError(f"cannot read {name!r}: a space direction is 'none' on a spatial axis")
    else:
        spacings = header.get("spacings")
        sp = [1.0, 1.0, 1.0] if spacings is None else [float(s) if np.isfinite(s) else 1.0 for s in spacings]
        lin = np.diag(sp)
    lin = flip[:, None] * lin
    origin = flip * np.asarray(header.get("space origin", [0.0, 0.0, 0.0]), dtype=np.float64)
    spacing = np.linalg.norm(lin, axis=0)
    try:
        return Volume(data, spacing=tuple(spacing[::-1]), origin=origin,
                      direction=lin / np.where(spacing > 0, spacing, 1), name=path.name)
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None


# NRRD type names (with their synonyms) and their sizes in bytes.
_ITEMSIZE = {
    **dict.fromkeys(["signed char", "int8", "int8 t", "uchar", "unsigned char", "uint8", "uint8 t"], 1),
    **dict.fromkeys(["short", "short int", "signed short", "signed short int", "int16", "int16 t", "ushort",
                     "unsigned short", "unsigned short int", "uint16", "uint16 t"], 2),
    **dict.fromkeys(["int", "signed int", "int32", "int32 t", "uint", "unsigned int", "uint32", "uint32 t",
                     "float"], 4),
    **dict.fromkeys(["longlong", "long long", "long long int", "signed long long", "signed long long int", "int64",
                     "int64 t", "ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64 t",
                     "double"], 8),
}


def _check_raw_size(path: Path, header: dict, sizes: list[int]) -> None:
    """For raw-encoded data, the header's claim against the bytes the data file holds."""
    if str(header.get("encoding", "raw")).lower() != "raw":
        return
    itemsize = _ITEMSIZE.get(str(header.get("type", "")).lower().replace("_", " "))
    if itemsize is None:
        return  # pynrrd refuses the type itself
    need = int(np.prod(sizes)) * itemsize
    data_file = header.get("data file") or header.get("datafile")
    target = (path.parent / data_file) if data_file else path
    if target.exists():
        # Inline data follows the header: the file holds at most its own size.
        check_data_size(str(path), need, target.stat().st_size, "its data")


def write_nrrd(volume: Volume, path: Path) -> None:
    """Write ``volume`` as a gzip-compressed NRRD in RAS space (to ``path``, as given)."""
    import nrrd

    header = {
        "space": "right-anterior-superior",
        "space directions": (volume.direction * np.array(volume.spacing_xyz)).T.tolist(),
        "space origin": list(volume.origin),
        "encoding": "gzip",
    }
    nrrd.write(str(path), np.ascontiguousarray(volume.data), header, index_order="C")
