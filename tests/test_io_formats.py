"""Every reader against files written by the format's own library (or by hand from its spec),
and the real DICOM series."""

from __future__ import annotations

import gzip
import json
import os
import random
from pathlib import Path

import numpy as np
import pytest

import voxray
from voxray import ReadError

from conftest import data_file

RNG = np.random.default_rng(7)


# -- DICOM ---------------------------------------------------------------------------------------

def write_dicom_series(folder: Path, data_zyx, *, spacing=(2.0, 0.5, 0.6), origin_lps=(10.0, -20.0, 30.0),
                       iop=(1, 0, 0, 0, 1, 0), slope=1.0, intercept=0.0, uid="1.2.3.4", positions=None):
    """A series as a scanner writes it: one file per slice, named in shuffled order."""
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    folder.mkdir(parents=True, exist_ok=True)
    row, col = np.array(iop[:3], float), np.array(iop[3:], float)
    normal = np.cross(row, col)
    names = [f"{uid}-IM{n:04d}" for n in range(len(data_zyx))]
    random.Random(1).shuffle(names)
    for k, sl in enumerate(data_zyx):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.4"
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = meta.MediaStorageSOPClassUID
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID = uid
        ds.Modality = "MR"
        ds.InstanceNumber = len(data_zyx) - k  # deliberately not the slice order
        pos = np.array(origin_lps) + (positions[k] if positions is not None else k * spacing[0]) * normal
        ds.ImagePositionPatient = [f"{v:.6f}" for v in pos]
        ds.ImageOrientationPatient = [f"{v:.10g}" for v in iop]
        ds.PixelSpacing = [str(spacing[1]), str(spacing[2])]
        ds.SliceThickness = "99"  # never used for spacing
        ds.Rows, ds.Columns = sl.shape
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit = 15
        ds.PixelRepresentation = 0
        if (slope, intercept) != (1.0, 0.0):
            ds.RescaleSlope, ds.RescaleIntercept = str(slope), str(intercept)
        ds.PixelData = np.ascontiguousarray(sl, dtype=np.uint16).tobytes()
        ds.save_as(folder / names[k], enforce_file_format=True)


def test_dicom_series_sorted_by_position_with_geometry(tmp_path):
    data = RNG.integers(0, 4000, size=(6, 5, 4)).astype(np.uint16)
    write_dicom_series(tmp_path / "s", data, slope=2.0, intercept=-1024.0)
    vol = voxray.load(tmp_path / "s")
    assert vol.shape == (6, 5, 4) and vol.dtype == np.int16
    assert np.array_equal(vol.data, data.astype(np.int32) * 2 - 1024)
    np.testing.assert_allclose(vol.spacing, (2.0, 0.5, 0.6))
    # LPS (10, -20, 30) is RAS (-10, 20, 30); the x and y axes flip with it.
    np.testing.assert_allclose(vol.origin, (-10.0, 20.0, 30.0))
    np.testing.assert_allclose(vol.direction, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    assert vol.orientation_code() == "LPS"


def test_dicom_oblique_series(tmp_path):
    c, s = np.cos(0.4), np.sin(0.4)
    iop = (c, s, 0.0, 0.0, 0.0, -1.0)  # tilted rows, columns going down (coronal-ish)
    data = RNG.integers(0, 100, size=(4, 6, 5)).astype(np.uint16)
    write_dicom_series(tmp_path / "s", data, iop=iop, spacing=(3.0, 1.0, 1.0))
    vol = voxray.load(tmp_path / "s")
    normal = np.cross(iop[:3], iop[3:])
    flip = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(vol.direction, flip @ np.stack([iop[:3], iop[3:], normal], 1), atol=1e-9)
    # Voxel [k, j, i] sits at IPP_0 + i*dx*row + j*dy*col + k*dz*normal (LPS), here in RAS.
    want = flip @ (np.array([10.0, -20.0, 30.0]) + 2 * 1.0 * np.array(iop[:3]) + 3 * 1.0 * np.array(iop[3:])
                   + 1 * 3.0 * normal)
    np.testing.assert_allclose(vol.index_to_world((2, 3, 1)), want, atol=1e-9)


def test_dicom_problems_are_reported(tmp_path):
    data = RNG.integers(0, 100, size=(5, 4, 4)).astype(np.uint16)
    write_dicom_series(tmp_path / "dup", data, positions=[0, 2, 2, 4, 6])
    with pytest.raises(ReadError, match="duplicate slice position"):
        voxray.load(tmp_path / "dup")
    write_dicom_series(tmp_path / "gap", data, positions=[0, 2, 4, 8, 10])
    with pytest.raises(ReadError, match="1 missing slice"):
        voxray.load(tmp_path / "gap")
    write_dicom_series(tmp_path / "uneven", data, positions=[0, 2, 4.2, 6, 8])
    with pytest.raises(ReadError, match="uneven slice spacing"):
        voxray.load(tmp_path / "uneven")


def test_dicom_series_choice(tmp_path):
    write_dicom_series(tmp_path / "mix", RNG.integers(0, 9, size=(5, 3, 3)).astype(np.uint16), uid="1.1")
    write_dicom_series(tmp_path / "mix", RNG.integers(0, 9, size=(3, 3, 3)).astype(np.uint16), uid="2.2")
    from voxray.io.dicom import list_series

    # Files that are not DICOM images, as scanners and people leave them, are passed over.
    (tmp_path / "mix" / "README.txt").write_text("exported by the scanner")
    (tmp_path / "mix" / "DICOMDIR").write_bytes(b"\0" * 128 + b"DICM" + b"\0" * 40)
    found = list_series(tmp_path / "mix")
    assert [(s.uid, s.count) for s in found] == [("1.1", 5), ("2.2", 3)]
    assert voxray.load(tmp_path / "mix").shape[0] == 5
    assert voxray.load(tmp_path / "mix", series="2.2").shape[0] == 3
    with pytest.raises(ReadError, match=r"no series '9\.9'; found 1\.1 \(5 files\), 2\.2 \(3 files\)"):
        voxray.load(tmp_path / "mix", series="9.9")


def test_real_dicom_series(shared_data):
    import pydicom

    folder = data_file(shared_data, "dicom-mr-head")
    vol = voxray.load(folder)
    assert vol.shape == (120, 512, 512)
    np.testing.assert_allclose(vol.spacing, (1.5, 0.41015625, 0.41015625), rtol=1e-6)
    files = sorted(folder.iterdir())
    z = [float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2]) for f in files]
    order = np.argsort(z)
    for k in (0, 37, 119):
        ds = pydicom.dcmread(files[order[k]])
        assert np.array_equal(vol.data[k], ds.pixel_array)
    first = pydicom.dcmread(files[order[0]]).ImagePositionPatient
    np.testing.assert_allclose(vol.origin, (-first[0], -first[1], first[2]), atol=1e-6)


# -- NRRD ----------------------------------------------------------------------------------------

def test_nrrd_lps_space_becomes_ras(tmp_path):
    import nrrd

    data = RNG.integers(0, 1000, size=(4, 5, 6)).astype(np.int16)  # z, y, x
    dirs = np.array([[0.0, 0.7, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.0, 2.0]])  # rows: i, j, k vectors
    header = {"space": "left-posterior-superior", "space directions": dirs, "space origin": np.array([1.0, 2.0, 3.0])}
    nrrd.write(str(tmp_path / "a.nrrd"), data, header, index_order="C")
    vol = voxray.load(tmp_path / "a.nrrd")
    assert np.array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (2.0, 0.5, 0.7))
    np.testing.assert_allclose(vol.origin, (-1.0, -2.0, 3.0))
    lin = np.diag([-1.0, -1.0, 1.0]) @ dirs.T
    np.testing.assert_allclose(vol.affine[:3, :3], lin, atol=1e-12)
    # Detached header, gzip.
    nrrd.write(str(tmp_path / "b.nhdr"), data, {"encoding": "gzip"}, index_order="C", detached_header=True)
    assert np.array_equal(voxray.load(tmp_path / "b.nhdr").data, data)


# -- MetaImage -----------------------------------------------------------------------------------

def _mha_header(dims, etype, extra=""):
    return (f"ObjectType = Image\nNDims = 3\nBinaryData = True\n{extra}"
            f"TransformMatrix = 0 1 0 -1 0 0 0 0 1\nOffset = 5 6 7\nElementSpacing = 0.5 0.25 2\n"
            f"DimSize = {dims[0]} {dims[1]} {dims[2]}\nElementType = {etype}\n")


def test_metaimage_inline_detached_big_endian_and_compressed(tmp_path):
    data = RNG.integers(0, 60000, size=(3, 4, 5)).astype(np.uint16)  # z, y, x; DimSize is x y z
    hdr = _mha_header((5, 4, 3), "MET_USHORT")
    (tmp_path / "a.mha").write_bytes((hdr + "ElementDataFile = LOCAL\n").encode() + data.astype("<u2").tobytes())
    (tmp_path / "b.raw").write_bytes(data.astype(">u2").tobytes())
    (tmp_path / "b.mhd").write_text(_mha_header((5, 4, 3), "MET_USHORT", "BinaryDataByteOrderMSB = True\n")
                                    + "ElementDataFile = b.raw\n")
    import zlib

    comp = zlib.compress(data.astype("<u2").tobytes())
    (tmp_path / "c.mha").write_bytes((hdr + f"CompressedData = True\nCompressedDataSize = {len(comp)}\n"
                                      "ElementDataFile = LOCAL\n").encode() + comp)
    for name in ("a.mha", "b.mhd", "c.mha"):
        vol = voxray.load(tmp_path / name)
        assert np.array_equal(vol.data, data), name
        np.testing.assert_allclose(vol.spacing, (2.0, 0.25, 0.5))
        np.testing.assert_allclose(vol.origin, (-5.0, -6.0, 7.0))
        # Rows of TransformMatrix are the index axes (ITK's direction columns), LPS -> RAS.
        np.testing.assert_allclose(vol.direction, np.diag([-1.0, -1.0, 1.0]) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))
    (tmp_path / "short.mha").write_bytes((hdr + "ElementDataFile = LOCAL\n").encode() + b"\x00" * 10)
    with pytest.raises(ReadError, match="needs 120 bytes of voxels, its data holds 10"):
        voxray.load(tmp_path / "short.mha")


# -- TIFF and slices -----------------------------------------------------------------------------

def test_imagej_and_ome_tiff_spacing(tmp_path):
    import tifffile

    data = RNG.integers(0, 255, size=(5, 6, 7)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "ij.tif", data, imagej=True, resolution=(1 / 0.2, 1 / 0.3),
                     metadata={"spacing": 1.5, "unit": "um", "axes": "ZYX"})
    vol = voxray.load(tmp_path / "ij.tif")
    assert np.array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (1.5, 0.3, 0.2), rtol=1e-6)
    tifffile.imwrite(tmp_path / "o.ome.tif", data, ome=True,
                     metadata={"axes": "ZYX", "PhysicalSizeX": 0.11, "PhysicalSizeY": 0.22, "PhysicalSizeZ": 0.9})
    vol = voxray.load(tmp_path / "o.ome.tif")
    assert np.array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (0.9, 0.22, 0.11), rtol=1e-6)


def test_folder_of_slices_in_natural_order(tmp_path):
    from PIL import Image

    data = RNG.integers(0, 255, size=(12, 4, 5)).astype(np.uint8)
    for k, sl in enumerate(data):
        Image.fromarray(sl).save(tmp_path / f"slice{k}.png")
    assert np.array_equal(voxray.load(tmp_path).data, data)


# -- raw -----------------------------------------------------------------------------------------

def test_raw_file_and_slice_glob(tmp_path):
    data = RNG.integers(0, 4095, size=(4, 6, 8)).astype(np.uint16)
    (tmp_path / "v.bin").write_bytes(b"HDR!" + data.astype(">u2").tobytes())
    vol = voxray.load(tmp_path / "v.bin", shape=(4, 6, 8), dtype="uint16", endian="big", offset=4, spacing=(2, 1, 1))
    assert np.array_equal(vol.data, data) and vol.spacing == (2.0, 1.0, 1.0)
    for k, sl in enumerate(data):  # like the CT head: name.1 ... name.N, big-endian
        (tmp_path / f"head.{k + 1}").write_bytes(sl.astype(">u2").tobytes())
    vol = voxray.load(str(tmp_path / "head.*"), shape=(6, 8), dtype="uint16", endian="big")
    assert np.array_equal(vol.data, data)
    with pytest.raises(ReadError, match="388 bytes, but offset 5 .* needs 389"):
        voxray.load(tmp_path / "v.bin", shape=(4, 6, 8), dtype="uint16", offset=5)
    with pytest.raises(voxray.ParameterError, match="`endian`"):
        voxray.load(tmp_path / "v.bin", shape=(4, 6, 8), dtype="uint16", endian="middle")


def test_native_raw_is_memory_mapped(tmp_path):
    data = RNG.random((3, 4, 5)).astype(np.float32)
    (tmp_path / "f.raw").write_bytes(data.tobytes())
    vol = voxray.load(tmp_path / "f.raw", shape=(3, 4, 5), dtype="float32")
    assert isinstance(vol.data.base, np.memmap) or isinstance(vol.data, np.memmap)
    assert np.array_equal(vol.data, data)


# -- zarr, writers and convert ------------------------------------------------------------------

def test_plain_zarr_array(tmp_path):
    import zarr

    data = RNG.integers(0, 9, size=(4, 5, 6)).astype(np.uint8)
    z = zarr.open_array(str(tmp_path / "a.zarr"), mode="w", shape=data.shape, dtype=data.dtype, chunks=(2, 2, 2))
    z[...] = data
    assert np.array_equal(voxray.load(tmp_path / "a.zarr").data, data)


def test_ome_zarr_levels(tmp_path):
    import zarr

    root = zarr.open_group(str(tmp_path / "m.zarr"), mode="w", zarr_format=2)
    full = RNG.integers(0, 9, size=(8, 8, 8)).astype(np.uint16)
    for lvl, arr in enumerate((full, full[::2, ::2, ::2])):
        a = root.create_array(str(lvl), shape=arr.shape, dtype=arr.dtype, chunks=(4, 4, 4))
        a[...] = arr
    root.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": n, "type": "space"} for n in "zyx"],
                                  "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [2, 1, 1]}]},
                                               {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [4, 2, 2]}]}]}]
    assert voxray.load(tmp_path / "m.zarr").spacing == (2.0, 1.0, 1.0)
    coarse = voxray.load(tmp_path / "m.zarr", level=1)
    assert coarse.shape == (4, 4, 4) and coarse.spacing == (4.0, 2.0, 2.0)
    with pytest.raises(voxray.ParameterError, match="levels 0 to 1"):
        voxray.load(tmp_path / "m.zarr", level=2)


@pytest.mark.parametrize("suffix", [".nii.gz", ".nii", ".nrrd", ".zarr", ".raw"])
def test_writers_round_trip_values_and_geometry(tmp_path, suffix):
    c, s = np.cos(0.3), np.sin(0.3)
    vol = voxray.Volume(RNG.integers(-500, 1500, size=(5, 6, 7)).astype(np.int16), spacing=(2.5, 0.8, 0.6),
                        origin=(3.0, -4.0, 5.0), direction=[[c, -s, 0], [s, c, 0], [0, 0, 1]])
    path = voxray.io.save(vol, tmp_path / f"out{suffix}")
    back = voxray.load(path)
    assert back.dtype == vol.dtype and np.array_equal(back.data, vol.data)
    np.testing.assert_allclose(back.affine, vol.affine, atol=1e-5)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".part")]


def test_convert_cli(tmp_path):
    from test_errors import run_cli

    r = run_cli("convert", "sample:ellipsoid", str(tmp_path / "e.nrrd"))
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout
    vol = voxray.load(tmp_path / "e.nrrd")
    ref = voxray.load("sample:ellipsoid")
    assert np.array_equal(vol.data, ref.data) and vol.spacing == ref.spacing
    r = run_cli("convert", "sample:ball", str(tmp_path / "x.bmp"))
    assert r.returncode == 2 and "volume file type '.bmp'" in r.stderr


def test_dicom_transfer_syntaxes(tmp_path):
    """pydicom's own sample files: RLE decodes natively; JPEG-LS needs an optional decoder,
    and without one the error names what to install."""
    import importlib.util
    import shutil

    import pydicom.data

    def one(name):
        folder = tmp_path / name
        folder.mkdir()
        shutil.copy(pydicom.data.get_testdata_file(name), folder / name)
        return folder

    plain = voxray.load(one("MR_small.dcm"))
    rle = voxray.load(one("MR_small_RLE.dcm"))
    assert plain.shape == (1, 64, 64) and np.array_equal(rle.data, plain.data)
    jls = one("MR_small_jpeg_ls_lossless.dcm")
    if importlib.util.find_spec("libjpeg") or importlib.util.find_spec("gdcm"):
        assert np.array_equal(voxray.load(jls).data, plain.data)
    else:
        with pytest.raises(ReadError, match=r"JPEG-LS.*needs a decoder: pip install pylibjpeg"):
            voxray.load(jls)


def test_zarr_opens_lazily(tmp_path):
    import zarr

    data = RNG.integers(0, 9, size=(6, 5, 4)).astype(np.uint16)
    z = zarr.open_array(str(tmp_path / "a.zarr"), mode="w", shape=data.shape, dtype=data.dtype, chunks=(2, 5, 4))
    z[...] = data
    vol = voxray.load(tmp_path / "a.zarr")
    assert not vol.is_loaded and vol.shape == (6, 5, 4) and vol.dtype == np.uint16 and vol.nbytes == data.nbytes
    assert np.array_equal(vol.data, data) and vol.is_loaded
    # A chunk lost after opening: reported when the voxels are read, naming the store.
    vol = voxray.load(tmp_path / "a.zarr")
    for chunk in (tmp_path / "a.zarr").rglob("*"):
        if chunk.is_file() and "zarr.json" not in chunk.name and not chunk.name.startswith("."):
            chunk.write_bytes(b"garbage")
    with pytest.raises(ReadError, match=r"a\.zarr.*chunk data is damaged"):
        voxray.render(vol, "mip", size=8)


def test_uncompressed_nifti_is_memory_mapped(tmp_path):
    import nibabel as nib

    arr = RNG.integers(0, 255, size=(8, 9, 10)).astype(np.uint8)
    nib.save(nib.Nifti1Image(arr, np.eye(4)), tmp_path / "m.nii")
    vol = voxray.load(tmp_path / "m.nii")
    base = vol.data
    while base is not None and not isinstance(base, np.memmap):
        base = base.base
    assert isinstance(base, np.memmap), "the voxels were copied instead of mapped"
    assert np.array_equal(vol.data, arr.T)


def test_info_lists_the_dicom_series(tmp_path):
    from test_errors import run_cli

    write_dicom_series(tmp_path / "mix", RNG.integers(0, 9, size=(4, 3, 3)).astype(np.uint16), uid="1.1")
    write_dicom_series(tmp_path / "mix", RNG.integers(0, 9, size=(2, 3, 3)).astype(np.uint16), uid="2.2")
    r = run_cli("info", str(tmp_path / "mix"))
    assert r.returncode == 0, r.stderr
    assert "format:      DICOM series" in r.stdout
    assert "series:      1.1  4 files  MR" in r.stdout and "series:      2.2  2 files  MR" in r.stdout
    r = run_cli("info", str(tmp_path / "mix"), "--series", "2.2")
    assert "shape:       (2, 3, 3)" in r.stdout
