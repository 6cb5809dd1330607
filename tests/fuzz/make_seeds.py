"""Write the fuzz harness's seed files (small, of every format voxray reads) into ``seeds/``.

Run once when a format is added: ``python tests/fuzz/make_seeds.py``; the seeds are kept in
the repository so that every run mutates the same files.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent / "seeds"


def main() -> None:
    import voxray
    from voxray.io import save

    if HERE.exists():
        shutil.rmtree(HERE)
    HERE.mkdir()
    rng = np.random.default_rng(1)
    data = (voxray.phantoms.ball(10).data * 200 + rng.integers(0, 20, (10, 10, 10))).astype(np.uint8)
    vol = voxray.Volume(data, spacing=(1.5, 0.8, 0.8), origin=(3.0, -2.0, 1.0))
    for name in ("ball.nii", "ball.nii.gz", "ball.nrrd", "ball.mha", "ball.tif", "ball.npy", "ball.raw"):
        save(vol, HERE / name)
    save(voxray.Volume(data.astype(np.int16) * 10 - 500), HERE / "int16.nii.gz")
    save(vol, HERE / "ball.zarr")
    # Detached headers: a NRRD .nhdr and a MetaImage .mhd beside their raw data.
    (HERE / "detached.raw").write_bytes(data.tobytes())
    (HERE / "detached.nhdr").write_text("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n"
                                        "space: left-posterior-superior\nspace directions: (0.8,0,0) (0,0.8,0) "
                                        "(0,0,1.5)\nspace origin: (1,2,3)\ndata file: detached.raw\n\n")
    (HERE / "detached.mhd").write_text("ObjectType = Image\nNDims = 3\nDimSize = 10 10 10\nElementType = MET_UCHAR\n"
                                       "ElementSpacing = 0.8 0.8 1.5\nOffset = 1 2 3\nElementDataFile = detached.raw\n")
    (HERE / "gz.nrrd").write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\nendian: little\n"
                                   b"encoding: gzip\nspacings: 1 1 2\n\n"
                                   + __import__("gzip").compress((data.astype("<i2") * 3).tobytes()))
    # A DICOM series of three slices.
    dicom = HERE / "dicom"
    dicom.mkdir()
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian

    for k in range(3):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
        meta.MediaStorageSOPInstanceUID = f"1.2.3.4.5.{k}"
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.SeriesInstanceUID = "CT", "1.2.3.4"
        ds.ImagePositionPatient, ds.ImageOrientationPatient = [0.0, 0.0, 2.0 * k], [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing, ds.Rows, ds.Columns = [0.5, 0.5], 10, 10
        ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.PixelData = (data[k].astype(np.uint16) * 4).tobytes()
        ds.save_as(dicom / f"slice{k}.dcm", enforce_file_format=True)
    print(json.dumps(sorted(p.name for p in HERE.iterdir())))


if __name__ == "__main__":
    main()
