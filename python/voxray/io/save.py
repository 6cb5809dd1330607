"""Writing volumes: NIfTI, NRRD, OME-Zarr, raw with a JSON sidecar, numpy."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = ["save", "VOLUME_SUFFIXES"]

#: File types :func:`save` writes.
VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".mha", ".tif", ".tiff", ".zarr", ".raw", ".npy")


def _suffix(path: Path) -> str:
    name = path.name.lower()
    return ".nii.gz" if name.endswith(".nii.gz") else path.suffix.lower()


def save(volume: Volume, path: str | os.PathLike) -> Path:
    """Write ``volume`` with its geometry; the type follows the suffix.

    ``.nii`` / ``.nii.gz`` (NIfTI-1, RAS+ affine as sform and qform), ``.nrrd`` (gzip, RAS
    space), ``.mha`` (MetaImage, LPS as ITK expects), ``.tif`` (ImageJ hyperstack with the voxel
    size; origin and direction are not stored), ``.zarr`` (OME-Zarr), ``.raw`` (little-endian voxels plus ``.raw.json`` with the
    geometry), ``.npy`` (voxels only). Files are written under a temporary name and renamed.

    Examples
    --------
    >>> import os, tempfile, voxray
    >>> from voxray.io import save
    >>> p = save(voxray.phantoms.ball(8), os.path.join(tempfile.mkdtemp(), "ball.nii.gz"))
    >>> voxray.load(p).shape
    (8, 8, 8)
    """
    from voxray.image import atomic_write

    path = Path(path)
    suffix = _suffix(path)
    if suffix not in VOLUME_SUFFIXES:
        raise ParameterError(
            f"invalid parameter `output`: volume file type {suffix or '(none)'!r} is not one of {', '.join(VOLUME_SUFFIXES)}"
        )
    if suffix in (".nii", ".nii.gz"):
        import nibabel as nib

        img = nib.Nifti1Image(np.asarray(volume.data).T, volume.affine)
        img.set_qform(volume.affine, code=1)
        img.set_sform(volume.affine, code=1)
        blob = img.to_bytes() if suffix == ".nii" else _gzip(img.to_bytes())
        atomic_write(path, lambda f: f.write(blob))
    elif suffix == ".nrrd":
        from voxray.io.nrrd import write_nrrd

        def write(f):
            f.close()
            write_nrrd(volume, Path(f.name))

        atomic_write(path, write)
    elif suffix in (".mha", ".tif", ".tiff"):
        from voxray.io.metaimage import write_metaimage
        from voxray.io.tiff import write_tiff

        writer = write_metaimage if suffix == ".mha" else write_tiff

        def write(f):
            f.close()
            writer(volume, Path(f.name))

        atomic_write(path, write)
    elif suffix == ".zarr":
        from voxray.io.zarr_io import write_ome_zarr

        write_ome_zarr(volume, path)
    elif suffix == ".raw":
        from voxray.io.raw import write_raw

        write_raw(volume, path)
    else:
        atomic_write(path, lambda f: np.save(f, np.asarray(volume.data)))
    return path


def _gzip(data: bytes) -> bytes:
    import gzip

    return gzip.compress(data, compresslevel=6)
