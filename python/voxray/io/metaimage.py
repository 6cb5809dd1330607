"""MetaImage (``.mha`` with the data inline, ``.mhd`` with a separate data file).

The header is a short list of ``Key = Value`` lines (ITK's format); it is parsed here and the
voxels read with numpy. MetaImage world coordinates are ITK's LPS; voxray's medical world is
RAS+, so x and y are negated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VolumeError
from voxray.io.channels import check_channel, no_channels, pick_channel
from voxray.io.compressed import inflate_exact
from voxray.io.load import check_data_size, check_voxel_count
from voxray.io.paths import checked
from voxray.volume import Volume

__all__ = ["read_metaimage", "ELEMENT_TYPES"]

#: MetaImage element types and their numpy dtypes (little-endian unless the header says MSB).
ELEMENT_TYPES = {
    "MET_UCHAR": "u1", "MET_CHAR": "i1", "MET_USHORT": "u2", "MET_SHORT": "i2",
    "MET_UINT": "u4", "MET_INT": "i4", "MET_ULONG_LONG": "u8", "MET_LONG_LONG": "i8",
    "MET_FLOAT": "f4", "MET_DOUBLE": "f8",
}
_MAX_HEADER = 64 * 1024


def _header(path: Path) -> tuple[dict[str, str], int]:
    with open(checked(path), "rb") as f:
        blob = f.read(_MAX_HEADER)
    fields: dict[str, str] = {}
    pos = 0
    while pos < len(blob):
        end = blob.find(b"\n", pos)
        if end < 0:
            break
        line = blob[pos:end].decode("latin-1").strip()
        pos = end + 1
        if "=" not in line:
            raise ReadError(f"cannot read {str(path)!r}: header line {line[:40]!r} is not 'Key = Value'")
        key, value = (s.strip() for s in line.split("=", 1))
        fields[key] = value
        if key == "ElementDataFile":
            return fields, pos
    raise ReadError(f"cannot read {str(path)!r}: no ElementDataFile line in the header")


def _floats(fields, key, n, path, default=None):
    if key not in fields:
        return default
    try:
        vals = [float(v) for v in fields[key].split()]
    except ValueError:
        raise ReadError(f"cannot read {str(path)!r}: {key} is not numeric") from None
    if len(vals) != n:
        raise ReadError(f"cannot read {str(path)!r}: {key} needs {n} numbers, has {len(vals)}")
    return vals


def read_metaimage(path: Path, *, max_voxels: int, channel: int | None = None) -> Volume:
    """Read a 3D MetaImage file (one ``channel`` of a multi-channel one: the channels of a
    voxel are stored together)."""
    name = str(path)
    fields, data_start = _header(path)
    if fields.get("NDims", "3") != "3":
        raise ReadError(f"cannot read {name!r}: need NDims = 3, found {fields.get('NDims')}")
    try:
        channels = int(fields.get("ElementNumberOfChannels", "1"))
    except ValueError:
        raise ReadError(f"cannot read {name!r}: ElementNumberOfChannels is not a whole number") from None
    if not 1 <= channels <= 1024:
        raise ReadError(f"cannot read {name!r}: ElementNumberOfChannels must be 1 to 1024, found {channels}")
    if channels == 1:
        no_channels(name, channel)
    else:
        check_channel(name, channel, channels)
    dims = [int(v) for v in _floats(fields, "DimSize", 3, path, [])]
    if len(dims) != 3 or min(dims) <= 0:
        raise ReadError(f"cannot read {name!r}: DimSize must be three positive numbers")
    check_voxel_count(name, dims + ([channels] if channels > 1 else []), max_voxels)
    etype = fields.get("ElementType", "")
    if etype not in ELEMENT_TYPES:
        raise ReadError(f"cannot read {name!r}: ElementType {etype!r} is not one of {', '.join(ELEMENT_TYPES)}")
    msb = fields.get("BinaryDataByteOrderMSB", fields.get("ElementByteOrderMSB", "False")).lower() == "true"
    dtype = np.dtype(ELEMENT_TYPES[etype]).newbyteorder(">" if msb else "<")
    count = dims[0] * dims[1] * dims[2] * channels
    nbytes = count * dtype.itemsize
    source = fields["ElementDataFile"]
    if source == "LOCAL":
        data_path, offset = path, data_start
    else:
        if source.upper().startswith("LIST") or " " in source:
            raise ReadError(f"cannot read {name!r}: ElementDataFile lists and patterns ({source[:40]!r}) are not "
                            f"supported")
        data_path = Path(source) if Path(source).is_absolute() else path.parent / source
        data_path, offset = checked(data_path, name), 0
    offset = int(fields.get("HeaderSize", offset)) if fields.get("HeaderSize", "-1") != "-1" else offset
    compressed = fields.get("CompressedData", "False").lower() == "true"
    if not compressed:
        check_data_size(name, nbytes, max(0, data_path.stat().st_size - offset), "its data")
    with open(data_path, "rb") as f:
        f.seek(offset)
        if compressed:
            arr = np.frombuffer(inflate_exact(f, "zlib", nbytes, name), dtype=dtype)
        else:
            arr = np.fromfile(f, dtype=dtype, count=count)
    if arr.size < count:
        raise ReadError(f"cannot read {name!r}: data holds {arr.size * dtype.itemsize} bytes, DimSize x {etype} "
                        f"needs {nbytes}")
    arr = arr[:count].reshape(tuple(dims[::-1]) + ((channels,) if channels > 1 else ()))
    if channels > 1:
        arr = pick_channel(name, arr, 3, channel)
    arr = arr.astype(dtype.newbyteorder("="), copy=False)
    spacing = _floats(fields, "ElementSpacing", 3, path, [1.0, 1.0, 1.0])
    origin = _floats(fields, "Offset", 3, path) or _floats(fields, "Origin", 3, path) or \
        _floats(fields, "Position", 3, path) or [0.0, 0.0, 0.0]
    matrix = _floats(fields, "TransformMatrix", 9, path) or _floats(fields, "Rotation", 9, path) or \
        _floats(fields, "Orientation", 9, path) or [1, 0, 0, 0, 1, 0, 0, 0, 1]
    # MetaImage stores the direction row by row with each row one index axis (ITK's column).
    direction = np.array(matrix, dtype=np.float64).reshape(3, 3).T
    flip = np.diag([-1.0, -1.0, 1.0])
    try:
        vol = Volume(arr, spacing=tuple(spacing[::-1]), origin=flip @ np.array(origin),
                     direction=flip @ direction, name=path.name)
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None
    if channels > 1:
        vol.notes["channel"] = f"channel {channel} of {channels}"
    return vol


_DTYPE_TO_MET = {np.dtype(v).str[1:]: k for k, v in ELEMENT_TYPES.items()}


def write_metaimage(volume: Volume, path: Path) -> None:
    """Write ``volume`` as a MetaImage ``.mha`` (data inline, little-endian, LPS world as ITK
    expects)."""
    flip = np.diag([-1.0, -1.0, 1.0])
    origin = flip @ np.asarray(volume.origin)
    direction = flip @ volume.direction
    dims = volume.dims
    etype = _DTYPE_TO_MET[np.dtype(volume.data.dtype).newbyteorder("<").str[1:]]
    fmt = lambda v: " ".join(f"{x:.17g}" for x in v)  # noqa: E731
    header = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "CompressedData = False\n"
        f"TransformMatrix = {fmt(direction.T.ravel())}\nOffset = {fmt(origin)}\n"
        f"ElementSpacing = {fmt(volume.spacing_xyz)}\nDimSize = {dims[0]} {dims[1]} {dims[2]}\n"
        f"ElementType = {etype}\nElementDataFile = LOCAL\n"
    )
    data = np.ascontiguousarray(volume.data, dtype=volume.data.dtype.newbyteorder("<"))
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(data.tobytes())
