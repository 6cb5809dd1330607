"""NIfTI-1 and NIfTI-2 through nibabel: scaling applied, the affine turned into geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VolumeError, VoxrayError
from voxray.io.channels import check_channel, no_channels
from voxray.io.compressed import inflate_exact
from voxray.io.load import check_data_size, check_voxel_count, gzip_size
from voxray.io.paths import checked
from voxray.volume import Volume

__all__ = ["read_nifti", "geometry_from_affine"]


def geometry_from_affine(affine: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, ...], np.ndarray]:
    """Spacing ``(x, y, z)``, origin and direction (unit columns) of a 4x4 index-to-world affine.

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.io.nifti import geometry_from_affine
    >>> sp, org, d = geometry_from_affine(np.diag([2.0, 3.0, 4.0, 1.0]))
    >>> sp
    (2.0, 3.0, 4.0)
    """
    lin = np.asarray(affine, dtype=np.float64)[:3, :3]
    spacing = np.linalg.norm(lin, axis=0)
    direction = lin / np.where(spacing > 0, spacing, 1.0)
    origin = tuple(float(v) for v in np.asarray(affine, dtype=np.float64)[:3, 3])
    return tuple(float(s) for s in spacing), origin, direction  # type: ignore[return-value]


def nifti_frames(path: Path) -> int:
    """The number of 3D frames of a NIfTI image (its 4th axis; 1 for a 3D image)."""
    import nibabel as nib

    try:
        img = nib.load(checked(path))
    except VoxrayError:
        raise
    except Exception as e:
        raise ReadError(f"cannot read {str(path)!r}: not a readable NIfTI file ({e})") from None
    shape = tuple(int(n) for n in img.shape)
    if len(shape) == 3 or all(n == 1 for n in shape[3:]):
        return 1
    if len(shape) == 4:
        return shape[3]
    raise ReadError(f"cannot read {str(path)!r}: a {len(shape)}D image (shape {shape}) is not a 3D volume or a "
                    "series of them")


def read_nifti(path: Path, *, max_voxels: int, frame: int | None = None, channel: int | None = None) -> Volume:
    """Read a NIfTI file: values with scl_slope / scl_inter applied, world geometry (RAS+).

    Stored integers come back unchanged when the file has no scaling; a scale factor gives
    float32 physical values. The data is transposed to ``[z, y, x]`` without a copy. A 4D
    series (the fourth axis: time, or volumes) is read one 3D ``frame`` at a time, or as
    channels (``channel``: the fourth axis holds them); an RGB or RGBA image (the
    RGB24/RGBA32 data types) one ``channel`` (red, green, blue, alpha) at a time.
    """
    import nibabel as nib

    name = str(path)
    try:
        img = nib.load(checked(path))
    except VoxrayError:
        raise
    except Exception as e:  # nibabel raises many types for broken files
        raise ReadError(f"cannot read {name!r}: not a readable NIfTI file ({e})") from None
    if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):
        raise ReadError(f"cannot read {name!r}: not a NIfTI image ({type(img).__name__})")
    shape = tuple(int(n) for n in img.shape)
    if len(shape) > 3 and all(n == 1 for n in shape[3:]):
        shape = shape[:3]
    if len(shape) == 4 and channel is not None:
        if frame is not None:
            raise ReadError(f"cannot read {name!r}: give frame or channel for its fourth axis, not both")
        vol = _read_frame(path, img, shape, check_channel(name, channel, shape[3]), max_voxels)
        vol.notes["channel"] = vol.notes.pop("series").replace("frame", "channel")
        return vol
    fields = img.get_data_dtype().names
    if fields and len(shape) == 3:
        return _read_colour_channel(path, img, shape, fields, channel, max_voxels)
    if len(shape) == 4:
        if frame is None:
            raise ReadError(f"cannot read {name!r}: a 4D series of {shape[3]} frames of {shape[:3]}; "
                            f"read one with frame=T (--frame T, 0 to {shape[3] - 1})")
        return _read_frame(path, img, shape, frame, max_voxels)
    if len(shape) != 3:
        raise ReadError(f"cannot read {name!r}: need a 3D image, found shape {tuple(img.shape)}")
    if frame not in (None, 0):
        raise ReadError(f"cannot read {name!r}: frame {frame} of a 3D image (it has one, frame 0)")
    no_channels(name, channel)
    check_voxel_count(name, shape, max_voxels)
    # The header's claim against the bytes there are, before anything is allocated.
    dtype = img.get_data_dtype()
    need = int(np.prod(shape)) * dtype.itemsize
    # Where the voxels really start (nibabel reads a vox_offset of 0 as the end of the header,
    # as many writers mean it). Inside the header (and its extension flag) it would read the
    # header as voxels.
    offset = int(getattr(img.dataobj, "offset", img.header.get("vox_offset", 0)))
    header_end = 544 if isinstance(img, nib.Nifti2Image) else 352
    if offset < header_end:
        raise ReadError(f"cannot read {name!r}: vox_offset {offset} lies inside the header (at least {header_end})")
    size = path.stat().st_size
    isize = gzip_size(path)
    if isize is None:
        check_data_size(name, offset + need, size)
    elif offset + need < 2**32:  # a legitimate file this size has an exact gzip trailer
        check_data_size(name, offset + need, isize, "its uncompressed data")
    try:
        slope, inter = img.dataobj.slope, img.dataobj.inter
        if isize is None:
            raw = np.asanyarray(img.dataobj)
        else:
            # The whole stream decoded here, so that its checksum is checked: a reader that
            # stops at the voxels never reads the trailer, and damaged deflate data can
            # decode to wrong values without an error before it.
            with open(path, "rb") as f:
                blob = inflate_exact(f, "gzip", need, name, skip=offset)
            raw = np.frombuffer(blob, dtype=dtype).reshape(img.shape, order="F")
            raw = raw.astype(dtype.newbyteorder("="), copy=False)
            if not (slope in (1, None) and inter in (0, None)):
                from nibabel.volumeutils import apply_read_scaling

                raw = apply_read_scaling(raw, slope, inter)
    except VoxrayError:
        raise
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: the voxel data is damaged or truncated ({e})") from None
    raw = raw.reshape(shape, order="A")
    scaled = not (slope in (1, None) and inter in (0, None))
    data = raw.astype(np.float32, copy=False) if scaled else raw
    affine = img.affine if img.affine is not None else np.eye(4)
    sp, origin, direction = geometry_from_affine(affine)
    # nibabel indexes [i, j, k] (x fastest on disk): the transpose is [k, j, i] = [z, y, x].
    try:
        vol = Volume(data.T, spacing=sp[::-1], origin=origin, direction=direction, name=path.name)
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None
    vol.intent = _intent(img)
    return vol


def _intent(img) -> str | None:
    """``"label"`` for a NIfTI whose intent code says its values are labels (NIFTI_INTENT_LABEL)."""
    try:
        return "label" if img.header.get_intent()[0] == "label" else None
    except Exception:  # an unknown intent code names nothing we use
        return None


def _read_colour_channel(path: Path, img, shape: tuple, fields: tuple, channel, max_voxels: int) -> Volume:
    """One component of an RGB24 / RGBA32 NIfTI (voxels of three or four uint8 fields)."""
    name = str(path)
    c = check_channel(name, channel, len(fields))
    check_voxel_count(name, shape + (len(fields),), max_voxels)
    need = int(np.prod(shape)) * img.get_data_dtype().itemsize
    offset = int(getattr(img.dataobj, "offset", img.header.get("vox_offset", 0)))
    isize = gzip_size(path)
    if isize is None:
        check_data_size(name, offset + need, path.stat().st_size)
    elif offset + need < 2**32:
        check_data_size(name, offset + need, isize, "its uncompressed data")
    try:
        raw = np.asanyarray(img.dataobj)[fields[c]]
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: the voxel data is damaged or truncated ({e})") from None
    sp, origin, direction = geometry_from_affine(img.affine if img.affine is not None else np.eye(4))
    try:
        vol = Volume(np.ascontiguousarray(raw.T), spacing=sp[::-1], origin=origin, direction=direction,
                     name=f"{path.name}[{fields[c]}]")
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None
    vol.notes["channel"] = f"channel {c} ({fields[c]}) of {len(fields)}"
    return vol


def _read_frame(path: Path, img, shape: tuple, frame, max_voxels: int) -> Volume:
    """One 3D frame of a 4D NIfTI series, after the header's claim is checked against the file."""
    name = str(path)
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)) or not 0 <= frame < shape[3]:
        raise ReadError(f"cannot read {name!r}: frame {frame!r} is not one of 0 to {shape[3] - 1}")
    check_voxel_count(name, shape[:3], max_voxels)
    need = int(np.prod(shape)) * img.get_data_dtype().itemsize
    offset = int(getattr(img.dataobj, "offset", img.header.get("vox_offset", 0)))
    isize = gzip_size(path)
    if isize is None:
        check_data_size(name, offset + need, path.stat().st_size)
    elif offset + need < 2**32:
        check_data_size(name, offset + need, isize, "its uncompressed data")
    try:
        raw = np.asanyarray(img.dataobj[..., int(frame)])  # nibabel reads (and scales) that frame alone
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: the voxel data is damaged or truncated ({e})") from None
    scaled = not (img.dataobj.slope in (1, None) and img.dataobj.inter in (0, None))
    data = raw.astype(np.float32, copy=False) if scaled or raw.dtype == np.float64 else raw
    sp, origin, direction = geometry_from_affine(img.affine if img.affine is not None else np.eye(4))
    try:
        vol = Volume(np.ascontiguousarray(data.T), spacing=sp[::-1], origin=origin, direction=direction,
                     name=f"{path.name}[{int(frame)}]")
    except VolumeError as e:
        raise ReadError(f"cannot read {name!r}: bad geometry in the header: {e}") from None
    vol.notes["series"] = f"frame {int(frame)} of {shape[3]}"
    return vol
