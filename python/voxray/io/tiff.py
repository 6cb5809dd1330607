"""TIFF stacks through tifffile: multi-page TIFF, ImageJ hyperstacks, OME-TIFF; and folders
of 2D slices (TIFF or PNG) in natural order. Physical voxel size comes from the metadata:
OME PhysicalSize{X,Y,Z}, ImageJ ``spacing`` plus the X/Y resolution tags, or 1."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VoxrayError
from voxray.io.load import check_data_size, check_voxel_count
from voxray.io.paths import allowed, checked
from voxray.volume import Volume

__all__ = ["read_tiff", "read_slice_folder", "natural_key", "SLICE_SUFFIXES"]

#: File types taken as slices when a folder is opened.
SLICE_SUFFIXES = (".tif", ".tiff", ".png")


def natural_key(name: str):
    """Sort key that orders ``slice2`` before ``slice10``.

    Examples
    --------
    >>> from voxray.io.tiff import natural_key
    >>> sorted(["s10.tif", "s2.tif", "s1.tif"], key=natural_key)
    ['s1.tif', 's2.tif', 's10.tif']
    """
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _ome_spacing(xml: str) -> tuple[float, float, float] | None:
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return None
    for el in root.iter():
        if el.tag.endswith("Pixels"):
            get = lambda k: float(el.get(k)) if el.get(k) else 1.0  # noqa: E731
            return (get("PhysicalSizeZ"), get("PhysicalSizeY"), get("PhysicalSizeX"))
    return None


def _resolution_spacing(page) -> tuple[float, float]:
    def one(tag):
        t = page.tags.get(tag)
        if t is None:
            return 1.0
        num, den = t.value if isinstance(t.value, tuple) else (t.value, 1)
        return den / num if num else 1.0

    return one("YResolution"), one("XResolution")


def read_tiff(path: Path, *, max_voxels: int) -> Volume:
    """Read a 3D TIFF (pages are z) with its physical voxel size."""
    import tifffile

    name = str(path)
    try:
        tif = tifffile.TiffFile(checked(path))
    except VoxrayError:
        raise
    except Exception as e:
        raise ReadError(f"cannot read {name!r}: not a readable TIFF file ({e})") from None
    with tif:
        series = tif.series[0]
        shape = tuple(int(n) for n in series.shape)
        squeezed = tuple(n for n in shape if n != 1)
        if len(squeezed) != 3:
            raise ReadError(f"cannot read {name!r}: need a 3D stack (z, y, x), found shape {shape} ({series.axes})")
        check_voxel_count(name, squeezed, max_voxels)
        if all(page.compression == 1 for page in tif.pages[:4]):  # uncompressed: bounded by the file
            check_data_size(name, int(np.prod(squeezed)) * series.dtype.itemsize, path.stat().st_size)
        spacing = None
        if tif.is_ome and tif.ome_metadata:
            spacing = _ome_spacing(tif.ome_metadata)
        if spacing is None:
            sy, sx = _resolution_spacing(tif.pages[0])
            sz = float((tif.imagej_metadata or {}).get("spacing", 1.0)) if tif.is_imagej else 1.0
            spacing = (sz, sy, sx)
        try:
            data = series.asarray().reshape(squeezed)
        except Exception as e:
            raise ReadError(f"cannot read {name!r}: the image data is damaged or truncated ({e})") from None
    return Volume(data, spacing=spacing, name=path.name)


def read_slice_folder(path: Path, *, max_voxels: int) -> Volume:
    """Read a folder of equally sized 2D slices (TIFF or PNG), in natural name order."""
    name = str(path)
    files = sorted((f for f in path.iterdir() if f.suffix.lower() in SLICE_SUFFIXES and allowed(f)),
                   key=lambda f: natural_key(f.name))
    if not files:
        raise ReadError(f"cannot read {name!r}: the folder holds no DICOM, TIFF or PNG slices")
    first = _read_slice(files[0])
    check_voxel_count(name, (len(files),) + first.shape, max_voxels)
    data = np.empty((len(files),) + first.shape, dtype=first.dtype)
    data[0] = first
    for n, f in enumerate(files[1:], 1):
        img = _read_slice(f)
        if img.shape != first.shape:
            raise ReadError(f"cannot read {name!r}: slice {f.name} is {img.shape}, the first is {first.shape}")
        data[n] = img
    return Volume(data, name=path.name)


def _read_slice(f: Path) -> np.ndarray:
    try:
        if f.suffix.lower() == ".png":
            from PIL import Image

            with Image.open(f) as im:
                img = np.asarray(im)
        else:
            import tifffile

            img = tifffile.imread(f)
    except Exception as e:
        raise ReadError(f"cannot read {str(f)!r}: not a readable image ({e})") from None
    if img.ndim != 2:
        raise ReadError(f"cannot read {str(f)!r}: need a grey 2D slice, found shape {img.shape}")
    return img


def write_tiff(volume: Volume, path: Path) -> None:
    """Write ``volume`` as an ImageJ hyperstack TIFF with its voxel size (z spacing and X/Y
    resolution), which ImageJ/Fiji and tifffile read back. Origin and direction are not kept."""
    import tifffile

    sz, sy, sx = volume.spacing
    tifffile.imwrite(str(path), np.ascontiguousarray(volume.data), imagej=True, resolution=(1 / sx, 1 / sy),
                     metadata={"spacing": sz, "unit": "mm", "axes": "ZYX"})
