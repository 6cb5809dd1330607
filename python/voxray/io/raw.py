"""Headerless raw volumes: one file (with an explicit shape, dtype, byte order, spacing and
offset) or one file per slice matched by a glob, like the classic CT head's 113 big-endian
16-bit slices. Files in the machine's byte order are memory-mapped, not read."""

from __future__ import annotations

import glob
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError, ReadError
from voxray.io.load import check_voxel_count
from voxray.io.paths import checked
from voxray.io.tiff import natural_key
from voxray.volume import Volume

__all__ = ["read_raw", "write_raw", "ENDIANS"]

#: Allowed values of ``endian``.
ENDIANS = ("little", "big")


def _dtype(dtype: str, endian: str) -> np.dtype:
    if endian not in ENDIANS:
        raise ParameterError(f"invalid parameter `endian`: must be one of little, big, got {endian!r}")
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise ParameterError(f"invalid parameter `dtype`: {dtype!r} is not a numpy dtype") from None
    if dt.kind not in "uif":
        raise ParameterError(f"invalid parameter `dtype`: must be an integer or float type, got {dtype!r}")
    return dt.newbyteorder("<" if endian == "little" else ">")


def read_raw(
    pattern: str,
    *,
    shape: Sequence[int],
    dtype: str,
    endian: str = "little",
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    offset: int = 0,
    max_voxels: int,
) -> Volume:
    """Read raw voxels.

    ``shape`` is ``(Z, Y, X)`` for one file, or ``(Y, X)`` per slice (or the full
    ``(Z, Y, X)``) when ``pattern`` holds ``*``/``?`` and names one file per slice, taken in
    natural order. ``offset`` bytes are skipped at the start of each file.
    """
    dt = _dtype(dtype, endian)
    shape = tuple(int(n) for n in shape)
    if any(n <= 0 for n in shape) or len(shape) not in (2, 3):
        raise ParameterError(f"invalid parameter `shape`: need (Z, Y, X) or (Y, X) of positive sizes, got {shape}")
    if offset < 0:
        raise ParameterError(f"invalid parameter `offset`: must be >= 0, got {offset}")
    if any(c in pattern for c in "*?["):
        files = sorted(glob.glob(pattern), key=natural_key)
        if not files:
            raise ReadError(f"cannot read {pattern!r}: no file matches")
        plane = shape[-2:]
        if len(shape) == 3 and shape[0] != len(files):
            raise ReadError(f"cannot read {pattern!r}: shape says {shape[0]} slices, {len(files)} files match")
        check_voxel_count(pattern, (len(files),) + plane, max_voxels)
        data = np.empty((len(files),) + plane, dtype=dt.newbyteorder("="))
        for n, f in enumerate(files):
            data[n] = _one(Path(f), plane, dt, offset)
    else:
        if len(shape) != 3:
            raise ParameterError(f"invalid parameter `shape`: one raw file needs (Z, Y, X), got {shape}")
        check_voxel_count(pattern, shape, max_voxels)
        data = _one(Path(pattern), shape, dt, offset)
    return Volume(data, spacing=spacing, name=Path(pattern).name)


def _one(path: Path, shape, dt: np.dtype, offset: int) -> np.ndarray:
    if not path.exists():
        raise ReadError(f"cannot read {str(path)!r}: no such file")
    checked(path)
    need = offset + int(np.prod(shape)) * dt.itemsize
    size = path.stat().st_size
    if size < need:
        raise ReadError(f"cannot read {str(path)!r}: {size} bytes, but offset {offset} + shape {shape} x "
                        f"{dt.name} needs {need}")
    if dt.isnative or dt.itemsize == 1:
        return np.memmap(path, dtype=dt, mode="r", offset=offset, shape=tuple(shape))
    with open(path, "rb") as f:
        f.seek(offset)
        return np.frombuffer(f.read(need - offset), dtype=dt).reshape(shape).astype(dt.newbyteorder("="))


def write_raw(volume: Volume, path: Path) -> None:
    """Write the voxels little-endian to ``path`` and a JSON sidecar ``path + '.json'`` with
    shape, dtype, byte order, spacing, origin and direction (what :func:`read_raw` needs)."""
    from voxray.image import atomic_write

    data = np.ascontiguousarray(volume.data, dtype=volume.data.dtype.newbyteorder("<"))
    side = {
        "shape": list(volume.shape),
        "dtype": volume.data.dtype.name,
        "endian": "little",
        "spacing": list(volume.spacing),
        "origin": list(volume.origin),
        "direction": volume.direction.tolist(),
        "axes": "z, y, x (x fastest); spacing in array order; origin and direction in world (x, y, z)",
    }
    atomic_write(path, lambda f: f.write(data.tobytes()))
    atomic_write(Path(str(path) + ".json"), lambda f: f.write(json.dumps(side, indent=2).encode()))


def read_raw_with_sidecar(path: Path, *, max_voxels: int) -> Volume:
    """Read a raw file written by :func:`write_raw`, geometry from its JSON sidecar."""
    side_path = Path(str(path) + ".json")
    try:
        side = json.loads(checked(side_path, path).read_text())
        vol = read_raw(str(path), shape=side["shape"], dtype=side["dtype"], endian=side.get("endian", "little"),
                       spacing=side.get("spacing", (1, 1, 1)), max_voxels=max_voxels)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ReadError(f"cannot read {str(side_path)!r}: not a valid raw sidecar ({e})") from None
    return Volume(vol.data, spacing=vol.spacing, origin=side.get("origin", (0, 0, 0)),
                  direction=side.get("direction"), name=path.name)
