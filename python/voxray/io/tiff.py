"""TIFF stacks through tifffile: multi-page TIFF, ImageJ hyperstacks, OME-TIFF; and folders
of 2D slices (TIFF or PNG) in natural order. Physical voxel size comes from the metadata:
OME PhysicalSize{X,Y,Z}, ImageJ ``spacing`` plus the X/Y resolution tags, or 1."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from voxray._errors import ReadError, VoxrayError
from voxray.io.channels import check_channel, no_channels, pick_channel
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


#: Lengths in micrometres, by the unit names OME and ImageJ write.
_MICRONS = {"pm": 1e-6, "nm": 1e-3, "um": 1.0, "µm": 1.0, "micron": 1.0, "microns": 1.0, "\\u00b5m": 1.0,
            "mm": 1e3, "cm": 1e4, "m": 1e6, "inch": 25400.0, "in": 25400.0}


def _ome_spacing(xml: str) -> tuple[tuple[float, float, float], str] | None:
    """OME's physical voxel size ``(z, y, x)`` in the unit of x (default micrometres), and
    that unit; None without one."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return None
    for el in root.iter():
        if el.tag.endswith("Pixels"):
            unit = el.get("PhysicalSizeXUnit", "µm")
            base = _MICRONS.get(unit.lower().strip(), None)
            if base is None or not el.get("PhysicalSizeX"):
                return None

            def size(axis: str) -> float:
                v = el.get(f"PhysicalSize{axis}")
                if not v:
                    return float(el.get("PhysicalSizeX"))
                u = _MICRONS.get(el.get(f"PhysicalSize{axis}Unit", "µm").lower().strip(), base)
                return float(v) * u / base

            return (size("Z"), size("Y"), size("X")), unit
    return None


def _resolution_spacing(page) -> tuple[float, float] | None:
    """The pixel size ``(y, x)`` from the resolution tags, in the tags' unit; None without
    them."""
    def one(tag):
        t = page.tags.get(tag)
        if t is None:
            return None
        num, den = t.value if isinstance(t.value, tuple) else (t.value, 1)
        return den / num if num else None

    y, x = one("YResolution"), one("XResolution")
    return None if y is None or x is None else (y, x)


def _spacing(tif, name: str) -> tuple[tuple[float, float, float], dict]:
    """The voxel size ``(z, y, x)`` and notes on where it came from: OME's physical sizes,
    ImageJ's calibration (its unit and slice spacing), or nothing physical (a TIFF's own
    resolution tags are a print resolution in dots per inch or centimetre, and say nothing of
    the slices): then one unit a voxel, noted as guessed."""
    if tif.is_ome and tif.ome_metadata:
        got = _ome_spacing(tif.ome_metadata)
        if got is not None:
            return got[0], {"unit": got[1]}
    page = tif.pages[0]
    if tif.is_imagej:
        meta = tif.imagej_metadata or {}
        res = _resolution_spacing(page)
        unit = str(meta.get("unit", "")).strip() or "pixel"
        if res is not None and unit.lower() not in ("pixel", ""):
            unit = unit.replace("\\u00B5", "µ")
            return (float(meta.get("spacing", res[1])), res[0], res[1]), {"unit": unit}
    return (1.0, 1.0, 1.0), {"spacing": "guessed: the file gives no physical voxel size (1 unit a voxel)"}


def read_tiff(path: Path, *, max_voxels: int, channel: int | None = None) -> Volume:
    """Read a 3D TIFF (pages are z) with its physical voxel size; one ``channel`` of an
    OME-TIFF or ImageJ stack with channels (axis C), or of an RGB stack (samples, axis S)."""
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
        axes = str(series.axes)
        planes = [a for a, n in zip(axes, shape) if n > 1 and a not in "SC"]
        multi = [i for i, (a, n) in enumerate(zip(axes, shape)) if a in "SC" and n > 1]
        if len(multi) > 1 or (multi and len(planes) != 3):
            what = "2D colour or multichannel image" if len(planes) == 2 else "colour or multichannel stack"
            raise ReadError(f"cannot read {name!r}: a {what} (axes {axes}, shape {shape}), not a volume")
        if multi:
            check_channel(name, channel, shape[multi[0]])
        else:
            no_channels(name, channel)
        kept = [i for i, n in enumerate(shape) if n != 1 or i in multi]
        squeezed = tuple(shape[i] for i in kept)
        if len(squeezed) != 3 + len(multi):
            raise ReadError(f"cannot read {name!r}: need a 3D stack (z, y, x), found shape {shape} ({series.axes})")
        check_voxel_count(name, squeezed, max_voxels)
        if all(page.compression == 1 for page in tif.pages[:4]):  # uncompressed: bounded by the file
            check_data_size(name, int(np.prod(squeezed)) * series.dtype.itemsize, path.stat().st_size)
        spacing, notes = _spacing(tif, name)
        try:
            data = series.asarray().reshape(squeezed)
        except Exception as e:
            raise ReadError(f"cannot read {name!r}: the image data is damaged or truncated ({e})") from None
        if multi:
            data = pick_channel(name, data, kept.index(multi[0]), channel)
            notes["channel"] = f"channel {channel} of {shape[multi[0]]}"
    vol = Volume(data, spacing=spacing, name=path.name)
    vol.notes.update(notes)
    return vol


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
