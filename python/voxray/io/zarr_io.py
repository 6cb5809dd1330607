"""Zarr arrays and OME-Zarr multiscale images through zarr.

OME-Zarr (NGFF 0.4 and 0.5) scale and translation transforms give spacing and origin; a
multiscale level is chosen with ``level`` (0 is the finest) and only that level is read.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from voxray._errors import LimitError, ParameterError, ReadError
from voxray.io.channels import check_channel, no_channels
from voxray.io.load import check_voxel_count
from voxray.io.paths import checked_tree
from voxray.volume import Volume

__all__ = ["read_zarr", "write_ome_zarr", "is_zarr", "MAX_CHUNKS"]

#: Most chunks a store may have: each is a file (or an object) to open.
MAX_CHUNKS = 1 << 17


def is_zarr(path: Path) -> bool:
    """Whether ``path`` is a zarr store (v2 or v3 metadata present)."""
    return path.is_dir() and any((path / m).exists() for m in (".zarray", ".zgroup", "zarr.json"))


def _multiscales(attrs) -> list | None:
    if "multiscales" in attrs:
        return attrs["multiscales"]
    ome = attrs.get("ome")
    if isinstance(ome, dict) and "multiscales" in ome:
        return ome["multiscales"]
    return None


def zarr_levels(path: Path) -> list[tuple[int, int, int]]:
    """The (z, y, x) shapes of an OME-Zarr image's levels, finest first; one entry for a plain
    zarr array; empty if the store cannot be read.

    Examples
    --------
    >>> import os, tempfile, voxray
    >>> from voxray.io.zarr_io import zarr_levels
    >>> p = os.path.join(tempfile.mkdtemp(), "b.zarr")
    >>> voxray.io.save(voxray.phantoms.ball(16), p)
    >>> zarr_levels(p)
    [(16, 16, 16)]
    """
    import zarr

    try:
        node = zarr.open(str(path), mode="r")
        if isinstance(node, zarr.Group):
            ms = _multiscales(dict(node.attrs)) or []
            datasets = ms[0].get("datasets", []) if ms else []
            shapes = [tuple(int(n) for n in node[d["path"]].shape) for d in datasets]
        else:
            shapes = [tuple(int(n) for n in node.shape)]
    except Exception:
        return []
    return [tuple(n for n in s if n != 1)[-3:] for s in shapes]  # type: ignore[misc]


def read_zarr(path: Path, *, level: int = 0, max_voxels: int, channel: int | None = None,
              frame: int | None = None) -> Volume:
    """Read a 3D zarr array, or one level of an OME-Zarr image (one ``channel`` of its ``c``
    axis and one ``frame`` of its ``t`` axis, read lazily: only that one's chunks)."""
    import zarr

    name = str(path)
    checked_tree(path)
    try:
        node = zarr.open(name, mode="r")
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: not a readable zarr store ({e})") from None
    spacing, origin = (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
    direction = None
    fixed: dict[int, int] = {}  # channel and time axes: the index read
    what: dict[int, str] = {}
    if isinstance(node, zarr.Group):
        ms = _multiscales(dict(node.attrs))
        if not ms:
            raise ReadError(f"cannot read {name!r}: a zarr group without OME-Zarr multiscales metadata")
        datasets = ms[0].get("datasets", [])
        if not 0 <= level < len(datasets):
            raise ParameterError(f"invalid parameter `level`: {name!r} has levels 0 to {len(datasets) - 1}, got {level}")
        ds = datasets[level]
        arr = node[ds["path"]]
        axes = [a["name"] if isinstance(a, dict) else a for a in ms[0].get("axes", [])]
        scale, trans = None, None
        for t in list(ms[0].get("coordinateTransformations", [])) + list(ds.get("coordinateTransformations", [])):
            if t.get("type") == "scale":
                scale = np.asarray(t["scale"], float) * (1 if scale is None else scale)
            elif t.get("type") == "translation":
                trans = np.asarray(t["translation"], float) + (0 if trans is None else trans)
        keep = [i for i, a in enumerate(axes) if a in ("z", "y", "x")] if axes else list(range(arr.ndim))[-3:]
        kinds = [a.get("type") if isinstance(a, dict) else None for a in ms[0].get("axes", [])]
        kinds += [None] * (len(axes) - len(kinds))
        sizes = [int(arr.shape[i]) if i < arr.ndim else 1 for i in range(len(axes))]
        # Channels first, so that a file with both says how many channels it has.
        for i, a in enumerate(axes):
            if a == "c" or kinds[i] == "channel":
                fixed[i] = check_channel(name, channel, sizes[i]) if sizes[i] > 1 else 0
                what[i] = "channel"
        for i, a in enumerate(axes):
            n = sizes[i]
            if a == "t" or kinds[i] == "time":
                if n > 1 and frame is None:
                    raise ReadError(f"cannot read {name!r}: a series of {n} time points; read one with frame=T "
                                    f"(--frame T, 0 to {n - 1})")
                if frame is not None and not (isinstance(frame, (int, np.integer)) and not isinstance(frame, bool)
                                              and 0 <= frame < n):
                    raise ReadError(f"cannot read {name!r}: frame {frame!r} is not one of 0 to {n - 1}")
                fixed[i] = int(frame or 0)
                what[i] = "frame"
        if scale is not None:
            spacing = tuple(float(scale[i]) for i in keep)
        if trans is not None:
            origin = tuple(float(trans[i]) for i in keep)[::-1]
        extra = node.attrs.get("voxray", {})
        direction = extra.get("direction")
        if "origin" in extra:
            origin = tuple(extra["origin"])
    else:
        arr = node
    if not fixed:
        no_channels(name, channel)
        if frame not in (None, 0):
            raise ReadError(f"cannot read {name!r}: frame {frame!r} of an image without a time axis")
    shape = tuple(int(n) for n in arr.shape)
    squeezed = tuple(n for i, n in enumerate(shape) if n != 1 and i not in fixed)
    if len(squeezed) != 3:
        raise ReadError(f"cannot read {name!r}: need a 3D (z, y, x) image, found shape {shape}")
    check_voxel_count(name, squeezed, max_voxels)
    chunks = tuple(int(c) for c in (arr.chunks or shape))
    count = 1
    for n, c in zip(shape, chunks):
        count *= -(-n // max(1, c))
    if count > MAX_CHUNKS:
        raise LimitError(f"cannot read {name!r}: {count} chunks of {'x'.join(map(str, chunks))} voxels, above the "
                         f"limit of {MAX_CHUNKS} (each chunk is a file to open): rewrite it with larger chunks")
    vol = Volume(_Lazy(arr, squeezed, name, fixed), spacing=spacing, origin=origin, direction=direction,
                 name=path.name)
    for i, v in fixed.items():
        if shape[i] > 1:
            vol.notes["channel" if what[i] == "channel" else "series"] = f"{what[i]} {v} of {shape[i]}"
    return vol


class _Lazy:
    """A zarr array seen as (z, y, x): read only when the voxels are first needed."""

    def __init__(self, arr, shape, name, fixed=None):
        self._arr, self.shape, self.dtype, self._name = arr, shape, arr.dtype, name
        self._fixed = fixed or {}

    def uniform(self):
        """The fill value when the store holds no chunk at all (every voxel is that value, and
        nothing needs reading), else None."""
        try:
            if self._arr.nchunks_initialized == 0:
                return self._arr.fill_value if self._arr.fill_value is not None else 0
        except Exception:
            pass
        return None

    def __getitem__(self, key):
        try:
            if isinstance(key, tuple) and len(key) == 3 and all(isinstance(k, slice) for k in key):
                # A block: read only the chunks it touches, the unit axes of the array at 0.
                keys = iter(key)
                full = tuple(self._fixed[i] if i in self._fixed else 0 if n == 1 and self._arr.ndim > 3
                             else next(keys) for i, n in enumerate(self._arr.shape))
                return np.asarray(self._arr[full]).reshape(tuple(len(range(*k.indices(n)))
                                                                  for k, n in zip(key, self.shape)))
            every = tuple(self._fixed.get(i, slice(None)) for i in range(self._arr.ndim))
            return np.asarray(self._arr[every]).reshape(self.shape)[key]
        except Exception as e:
            raise ReadError(f"cannot read {self._name!r}: chunk data is damaged or missing ({e})") from None


def write_ome_zarr(volume: Volume, path: Path, chunks: int = 64) -> None:
    """Write ``volume`` as a one-level OME-Zarr (NGFF 0.4, zarr format 2) image.

    Written into a temporary folder beside ``path`` and renamed into place.
    """
    import zarr

    path = Path(path)
    if path.exists():
        raise ParameterError(f"invalid parameter `output`: {str(path)!r} exists; zarr output is never overwritten")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent if str(path.parent) else "."))
    try:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=2)
        c = tuple(min(chunks, n) for n in volume.shape)
        arr = root.create_array("0", shape=volume.shape, dtype=volume.data.dtype, chunks=c)
        arr[...] = volume.data
        root.attrs["multiscales"] = [{
            "version": "0.4",
            "name": volume.name or "volume",
            "axes": [{"name": a, "type": "space", "unit": "millimeter"} for a in "zyx"],
            "datasets": [{"path": "0", "coordinateTransformations": [
                {"type": "scale", "scale": list(volume.spacing)},
                {"type": "translation", "translation": list(volume.origin)[::-1]},
            ]}],
        }]
        root.attrs["voxray"] = {"direction": volume.direction.tolist(), "origin": list(volume.origin)}
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
