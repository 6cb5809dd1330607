"""NRRD (``.nrrd``, detached ``.nhdr``) through pynrrd: space directions, origin, encodings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VolumeError, VoxrayError
from voxray.io.channels import check_channel, no_channels, pick_channel
from voxray.io.compressed import ENCODINGS, inflate_exact
from voxray.io.load import check_data_size, check_voxel_count
from voxray.io.paths import checked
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


def read_nrrd(path: Path, *, max_voxels: int, channel: int | None = None) -> Volume:
    """Read a 3D NRRD file; ``space`` is turned into RAS+ when it names an anatomical frame.
    A multi-component image (one axis of kind vector, list, RGB-color, ...: no space
    direction) is read one ``channel`` at a time.

    The header is parsed by pynrrd; the voxels are read here, so that a detached data file is
    checked like any file a reader opens (:mod:`voxray.io.paths`) and compressed data is
    decoded in a stream that stops at the size the header claims.
    """
    import nrrd

    name = str(path)
    try:
        with open(checked(path), "rb") as f:
            header = nrrd.read_header(f)
            data_start = f.tell()
    except VoxrayError:
        raise
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: not a readable NRRD header ({e})") from None
    sizes = [int(n) for n in header.get("sizes", [])]
    comp = _component_axis(header, sizes)
    if len(sizes) != 3 and comp is None:
        raise ReadError(f"cannot read {name!r}: need a 3D scalar image, found sizes {sizes}")
    if min(sizes) <= 0:
        raise ReadError(f"cannot read {name!r}: sizes must be positive, found {sizes}")
    if comp is None:
        no_channels(name, channel)
    else:
        check_channel(name, channel, sizes[comp])
    check_voxel_count(name, sizes, max_voxels)
    data = _read_voxels(path, header, data_start, sizes)
    if comp is not None:
        # numpy's axes are NRRD's reversed (the first NRRD axis is the fastest).
        data = pick_channel(name, data, len(sizes) - 1 - comp, channel)
        header = dict(header)
        if header.get("space directions") is not None:
            header["space directions"] = [d for i, d in enumerate(header["space directions"]) if i != comp]
        if header.get("spacings") is not None:
            header["spacings"] = [d for i, d in enumerate(header["spacings"]) if i != comp]
    space = str(header.get("space", "")).lower()
    flip = np.array(SPACE_TO_RAS.get(space, (1, 1, 1)), dtype=np.float64)
    dirs = header.get("space directions")
    if dirs is not None:
        lin = np.array([[np.nan] * 3 if d is None else d for d in dirs], dtype=np.float64).T  # columns i, j, k
        if lin.shape != (3, 3) or np.isnan(lin).any():
            raise ReadError(f"cannot read {name!r}: a space direction is 'none' on a spatial axis")
    else:
        spacings = header.get("spacings")
        sp = [1.0, 1.0, 1.0] if spacings is None else [float(s) if np.isfinite(s) else 1.0 for s in spacings]
        lin = np.diag(sp)
    lin = flip[:, None] * lin
    origin = flip * np.asarray(header.get("space origin", [0.0, 0.0, 0.0]), dtype=np.float64)
    spacing = np.linalg.norm(lin, axis=0)
    try:
        vol = Volume(data, spacing=tuple(spacing[::-1]), origin=origin,
                     direction=lin / np.where(spacing > 0, spacing, 1), name=path.name)
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None
    if comp is not None:
        vol.notes["channel"] = f"channel {channel} of {sizes[comp]}"
    return vol


#: NRRD axis kinds of a non-spatial (component) axis.
_COMPONENT_KINDS = {"vector", "covariant-vector", "normal", "list", "point", "2-vector", "3-vector", "4-vector",
                    "3-color", "rgb-color", "hsv-color", "xyz-color", "4-color", "rgba-color", "complex", "stub"}


def _component_axis(header: dict, sizes: list[int]) -> int | None:
    """The NRRD axis of a 4-axis image's components: its kind says so, or it has no space
    direction; None for a 3-axis image (or one whose fourth axis cannot be told)."""
    if len(sizes) != 4:
        return None
    kinds = [str(k).lower() for k in header.get("kinds", [])]
    found = [i for i, k in enumerate(kinds) if k in _COMPONENT_KINDS]
    if len(found) != 1:
        dirs = header.get("space directions")
        found = [i for i, d in enumerate(dirs) if d is None or (np.ndim(d) and np.isnan(d).all())] \
            if dirs is not None else []
    return found[0] if len(found) == 1 else None


#: NRRD type names (with their synonyms) and their numpy types.
_DTYPES = {
    **dict.fromkeys(["signed char", "int8", "int8 t"], "i1"),
    **dict.fromkeys(["uchar", "unsigned char", "uint8", "uint8 t"], "u1"),
    **dict.fromkeys(["short", "short int", "signed short", "signed short int", "int16", "int16 t"], "i2"),
    **dict.fromkeys(["ushort", "unsigned short", "unsigned short int", "uint16", "uint16 t"], "u2"),
    **dict.fromkeys(["int", "signed int", "int32", "int32 t"], "i4"),
    **dict.fromkeys(["uint", "unsigned int", "uint32", "uint32 t"], "u4"),
    **dict.fromkeys(["longlong", "long long", "long long int", "signed long long", "signed long long int",
                     "int64", "int64 t"], "i8"),
    **dict.fromkeys(["ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64 t"], "u8"),
    "float": "f4",
    "double": "f8",
}
_TEXT = ("ascii", "text", "txt")


def _read_voxels(path: Path, header: dict, data_start: int, sizes: list[int]) -> np.ndarray:
    """The voxels, ``[z, y, x]``, from the file itself or the detached data file."""
    name = str(path)
    kind = str(header.get("type", "")).lower().replace("_", " ")
    if kind not in _DTYPES:
        raise ReadError(f"cannot read {name!r}: type {header.get('type')!r} is not a NRRD voxel type")
    encoding = str(header.get("encoding", "raw")).lower()
    if encoding not in ("raw", *_TEXT, *ENCODINGS):
        raise ReadError(f"cannot read {name!r}: encoding {header.get('encoding')!r} is not raw, ascii, gzip or bzip2")
    dtype = np.dtype(_DTYPES[kind])
    if dtype.itemsize > 1 and encoding not in _TEXT:
        endian = str(header.get("endian", "")).lower()
        if endian not in ("little", "big"):
            raise ReadError(f"cannot read {name!r}: a {kind} image needs 'endian: little' or 'big'")
        dtype = dtype.newbyteorder("<" if endian == "little" else ">")
    count = int(np.prod(sizes))
    need = count * dtype.itemsize
    line_skip = int(header.get("line skip", header.get("lineskip", 0)))
    byte_skip = int(header.get("byte skip", header.get("byteskip", 0)))
    if line_skip < 0 or byte_skip < -1:
        raise ReadError(f"cannot read {name!r}: line skip must be >= 0 and byte skip >= -1")
    detached = header.get("data file", header.get("datafile"))
    if detached is not None:
        text = str(detached)
        if text.upper().startswith("LIST") or " " in text.strip():
            raise ReadError(f"cannot read {name!r}: data file lists and patterns ({text[:40]!r}) are not supported")
        target = Path(text) if Path(text).is_absolute() else path.parent / text
        source, start = checked(target, name), 0
    else:
        source, start = path, data_start
    with open(source, "rb") as f:
        f.seek(start)
        for _ in range(line_skip):
            f.readline()
        if encoding in ENCODINGS:
            skip = 0 if byte_skip == -1 else byte_skip
            blob = inflate_exact(f, ENCODINGS[encoding], need, name, skip=skip)
        elif encoding in _TEXT:
            size = source.stat().st_size
            arr = np.array(f.read(size).split()[:count + 1], dtype=np.float64) if size else np.zeros(0)
            if arr.size != count:
                raise ReadError(f"cannot read {name!r}: the text data holds {'more than ' if arr.size > count else ''}"
                                f"{min(arr.size, count)} values, the header claims {count}")
            return arr.astype(dtype).reshape(sizes[::-1])
        else:
            have = source.stat().st_size - f.tell()
            if byte_skip == -1:
                if have < need:
                    check_data_size(name, need, have, "its data")
                f.seek(-need, 2)
            else:
                f.seek(byte_skip, 1)
                check_data_size(name, need, max(0, source.stat().st_size - f.tell()), "its data")
            arr = np.fromfile(f, dtype=dtype, count=count)
            if arr.size < count:
                check_data_size(name, need, arr.size * dtype.itemsize, "its data")
            return arr.reshape(sizes[::-1]).astype(dtype.newbyteorder("="), copy=False)
    arr = np.frombuffer(blob, dtype=dtype).reshape(sizes[::-1])
    return arr.astype(dtype.newbyteorder("="), copy=False)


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
