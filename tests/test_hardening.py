"""Bad input and unbounded work, as an outside tester found them: each case ends quickly with one
clear error naming the limit or the problem, and no file is half-written or silently wrong."""

from __future__ import annotations

import gzip
import os
import resource
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

import voxray
from voxray import Camera


def run_cli(*args, env=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "voxray.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


# --- unbounded work ------------------------------------------------------------------------------


@pytest.mark.parametrize("shape,step", [((128, 256, 256), 1e-4), ((16, 16, 16), 1e-5)])
def test_a_tiny_step_is_refused_before_any_work(shape, step):
    vol = voxray.Volume(np.ones(shape, np.uint8))
    t0 = time.perf_counter()
    with pytest.raises(voxray.LimitError, match="max_samples"):
        voxray.render(vol, "xray", step=step, size=512)
    assert time.perf_counter() - t0 < 5
    # Raising the limit lets a large (but finite) render through.
    img = voxray.render(voxray.phantoms.ball(8), "xray", step=0.01, size=16, max_samples=1e9)
    assert img.values.max() > 0


def test_a_running_render_stops_when_cancelled():
    import threading

    vol = voxray.phantoms.ball(64)
    cancel = voxray.Cancel()
    threading.Timer(0.2, cancel.cancel).start()
    t0 = time.perf_counter()
    with pytest.raises(voxray.CancelledError):
        voxray.render(vol, "dvr", size=2048, step=0.02, max_samples=1e13, cancel=cancel, threads=2)
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("spacing", [1e-120, 1e-16, 1e9])
def test_spacing_outside_a_sane_range_is_refused(spacing, tmp_path):
    with pytest.raises(voxray.VolumeError, match="outside 1e-06 to 1e"):
        voxray.Volume(np.zeros((4, 4, 4), np.uint8), spacing=(spacing, 1, 1))
    path = tmp_path / "tiny.nrrd"
    path.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: raw\nspacings: "
                     + f"{spacing:g} 1 1".encode() + b"\n\n" + bytes(64))
    t0 = time.perf_counter()
    with pytest.raises(voxray.ReadError, match="outside 1e-06"):
        voxray.load(path)
    assert time.perf_counter() - t0 < 5


def _peak_kib_of(code: str, *args) -> tuple[int, str]:
    """Run ``code`` in a fresh interpreter; its peak memory (KiB) and its stderr."""
    wrapper = code + "\nimport resource, sys\nprint(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)"
    r = subprocess.run([sys.executable, "-c", wrapper, *args], capture_output=True, text=True, timeout=60)
    lines = r.stderr.strip().splitlines()
    return int(lines[-1]), "\n".join(lines[:-1])


def test_a_gzip_bomb_stops_at_the_size_the_header_claims(tmp_path):
    # 256 MiB of zeros in a few hundred KB of gzip, under a header claiming 8 voxels.
    path = tmp_path / "bomb.nrrd"
    z = zlib.compressobj(9, zlib.DEFLATED, zlib.MAX_WBITS | 16)
    body = b"".join(z.compress(bytes(1 << 24)) for _ in range(16)) + z.flush()
    path.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n\n" + body)
    assert path.stat().st_size < 2 << 20
    t0 = time.perf_counter()
    peak, err = _peak_kib_of("import sys, voxray\ntry:\n voxray.load(sys.argv[1])\nexcept voxray.ReadError as e:\n"
                             " print(e, file=sys.stderr)", str(path))
    assert time.perf_counter() - t0 < 5
    assert "holds more than the 8 bytes the header claims" in err
    base, _ = _peak_kib_of("import voxray")
    assert peak - base < 64 * 1024, (peak, base)  # never the 256 MiB


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_a_data_file_that_is_a_device_is_refused(device, tmp_path):
    path = tmp_path / "dev.nhdr"
    path.write_text(f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\ndata file: {device}\n\n")
    t0 = time.perf_counter()
    with pytest.raises(voxray.ReadError, match="not a regular file"):
        voxray.load(path)
    assert time.perf_counter() - t0 < 5


def test_a_zarr_of_countless_tiny_chunks_is_refused_quickly(tmp_path):
    zarr = pytest.importorskip("zarr")
    path = tmp_path / "tiny-chunks.zarr"
    zarr.open(str(path), mode="w", shape=(100, 100, 100), chunks=(1, 1, 1), dtype="u1", zarr_format=2)
    t0 = time.perf_counter()
    with pytest.raises(voxray.LimitError, match="1000000 chunks of 1x1x1 voxels"):
        voxray.load(path)
    assert time.perf_counter() - t0 < 5


def test_info_on_a_big_zarr_with_no_chunk_files_reads_nothing(tmp_path):
    """A 1024^3 ``.zarray`` with no chunk files: ``info`` answers from the fill value at once."""
    zarr = pytest.importorskip("zarr")
    path = tmp_path / "empty.zarr"
    zarr.open(str(path), mode="w", shape=(1024, 1024, 1024), chunks=(64, 64, 64), dtype="u2", zarr_format=2)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "voxray.cli", "info", str(path)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert time.perf_counter() - t0 < 5
    assert "values:      0 .. 0" in r.stdout and str(1024 ** 3) in r.stdout


@pytest.mark.parametrize("dtype", ["int16", "uint16", "uint8", "float32"])
def test_info_histogram_read_in_slabs_equals_numpys(dtype):
    from voxray.cli._data import _value_summary

    rng = np.random.default_rng(3)
    data = (rng.normal(0, 900, (70, 33, 41)) if dtype != "uint8" else rng.integers(0, 255, (70, 33, 41)))
    data = np.abs(data) if dtype.startswith("u") else data
    vol = voxray.Volume(data.astype(dtype))
    lo, hi, counts, edges = _value_summary(vol, slab_bytes=33 * 41 * 4 * 9)  # eight slabs
    assert (lo, hi) == (float(vol.data.min()), float(vol.data.max()))
    ref, ref_edges = np.histogram(vol.data, bins=8, range=(lo, hi))
    np.testing.assert_array_equal(edges, ref_edges)
    np.testing.assert_array_equal(counts, ref)


def test_a_mesh_of_too_many_triangles_is_refused_after_counting():
    noise = voxray.Volume(np.random.default_rng(1).integers(0, 255, (40, 40, 40), dtype=np.uint8))
    with pytest.raises(voxray.LimitError, match="triangles, above the limit of 1000"):
        voxray.isosurface(noise, 127.5, max_triangles=1000)
    assert len(voxray.isosurface(noise, 127.5).faces) > 1000


def test_memory_running_out_is_an_error_not_an_abort():
    """Under an address-space limit, a render whose image does not fit raises LimitError (the
    core allocates fallibly) instead of the process aborting."""
    code = """
import resource, sys, numpy as np, voxray
vol = voxray.phantoms.ball(16)
voxray.render(vol, "dvr", size=64)  # load everything before the limit
soft, hard = resource.getrlimit(resource.RLIMIT_AS)
import os
used = int(open("/proc/self/statm").read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
resource.setrlimit(resource.RLIMIT_AS, (used + (400 << 20), hard))
try:
    voxray.render(vol, "dvr", size=(8000, 8000), max_samples=1e15)
except voxray.LimitError as e:
    print("limit:", e)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-500:]
    assert "not enough memory for the image" in r.stdout


# --- silently wrong data or geometry -------------------------------------------------------------


def _nifti_bytes(data: np.ndarray) -> bytes:
    import nibabel as nib

    return nib.Nifti1Image(data, np.eye(4)).to_bytes()


def test_damaged_gzip_in_a_nifti_is_an_error_never_wrong_values(tmp_path):
    data = (np.arange(24 * 20 * 16) % 800 + 101).reshape(24, 20, 16).astype(np.int16)
    packed = gzip.compress(_nifti_bytes(data), mtime=0)
    rng = np.random.default_rng(7)
    errors = 0
    for k in range(20):
        bad = bytearray(packed)
        at = int(rng.integers(20, len(bad) - 8))  # inside the deflate stream
        bad[at] ^= 0xFF
        path = tmp_path / f"bad{k}.nii.gz"
        path.write_bytes(bytes(bad))
        try:
            vol = voxray.load(path)
        except voxray.ReadError:
            errors += 1
            continue
        assert np.array_equal(np.asarray(vol.data).T, data), k  # a harmless flip reads right
    assert errors >= 15


def test_a_nifti_whose_voxels_start_inside_the_header_is_refused(tmp_path):
    import nibabel as nib

    img = nib.Nifti1Image(np.ones((4, 4, 4), np.uint8), np.eye(4))
    raw = bytearray(img.to_bytes())
    raw[108:112] = np.float32(100.0).tobytes()  # vox_offset
    path = tmp_path / "inside.nii"
    path.write_bytes(bytes(raw))
    with pytest.raises(voxray.ReadError, match="vox offset 100 too low|lies inside the header"):
        voxray.load(path)


def _dicom_slice(path: Path, k: int, pos, iop=(1, 0, 0, 0, 1, 0), uid="1.2.3.4", value=None, shape=(6, 5),
                 **extra):
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = pydicom.Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    if uid:
        ds.SeriesInstanceUID = uid
    ds.ImagePositionPatient = [float(v) for v in pos]
    ds.ImageOrientationPatient = list(iop)
    ds.PixelSpacing = [0.5, 0.5]
    ds.Rows, ds.Columns = shape
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    px = np.full(shape, k + 10 if value is None else value, np.uint16)
    px[1, 2] = 500 + k
    ds.PixelData = px.tobytes()
    for key, v in extra.items():
        setattr(ds, key, v)
    ds.save_as(path, enforce_file_format=True)
    return px


def test_a_tilted_gantry_keeps_each_slice_where_the_scanner_put_it(tmp_path):
    """Positions drifting +3 mm in y per 2 mm slice: a sheared grid whose voxel [k, 0, 0] sits
    at slice k's ImagePositionPatient (in RAS+), with the tilt noted; unsheared it would be
    27 mm off at slice 9."""
    folder = tmp_path / "tilt"
    folder.mkdir()
    pos = [(10.0, -20.0 + 3.0 * k, 30.0 + 2.0 * k) for k in range(10)]
    for k, p in enumerate(pos):
        _dicom_slice(folder / f"s{k:02d}.dcm", k, p)
    vol = voxray.load(folder)
    for k, p in enumerate(pos):
        want = np.array([-p[0], -p[1], p[2]])  # LPS to RAS
        np.testing.assert_allclose(vol.index_to_world([0, 0, k]), want, atol=1e-6)
    tilt = np.degrees(np.arctan2(3.0, 2.0))
    assert f"{tilt:.2f} degrees" in vol.notes["gantry tilt"]
    r = run_cli("info", str(folder))
    assert "gantry tilt" in r.stdout
    # Renders take the sheared grid: the bright column of voxels [*, 1, 2] projects where its
    # world positions say (a MIP along the slice normal sees it smeared over 27 mm in y).
    img = voxray.render(vol, "mip", size=64)
    assert np.isfinite(img.values).all()


def test_tiff_resolution_units_and_guessed_spacing(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = np.zeros((5, 8, 10), np.uint16)
    tifffile.imwrite(tmp_path / "dpi.tif", data, resolution=(72, 72), resolutionunit="INCH", photometric="minisblack")
    vol = voxray.load(tmp_path / "dpi.tif")
    assert vol.spacing == (1.0, 1.0, 1.0) and "guessed" in vol.notes["spacing"]
    assert "guessed" in run_cli("info", str(tmp_path / "dpi.tif")).stdout
    tifffile.imwrite(tmp_path / "ij.tif", data, imagej=True, resolution=(1 / 0.25, 1 / 0.5), photometric="minisblack",
                     metadata={"spacing": 2.0, "unit": "um", "axes": "ZYX"})
    vol = voxray.load(tmp_path / "ij.tif")
    assert vol.spacing == pytest.approx((2.0, 0.5, 0.25)) and vol.notes["unit"] == "um"
    tifffile.imwrite(tmp_path / "ome.ome.tif", data, ome=True, photometric="minisblack",
                     metadata={"axes": "ZYX", "PhysicalSizeX": 0.2, "PhysicalSizeY": 0.2, "PhysicalSizeZ": 1.5,
                               "PhysicalSizeZUnit": "mm", "PhysicalSizeXUnit": "µm", "PhysicalSizeYUnit": "µm"})
    vol = voxray.load(tmp_path / "ome.ome.tif")
    assert vol.spacing == pytest.approx((1500.0, 0.2, 0.2))


def test_a_2d_colour_tiff_is_not_read_as_three_slices(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((40, 50, 3), np.uint8), photometric="rgb")
    with pytest.raises(voxray.ReadError, match="2D colour or multichannel image"):
        voxray.load(tmp_path / "rgb.tif")


def test_a_failed_second_output_leaves_no_first_one(tmp_path):
    out = tmp_path / "out.png"
    r = run_cli("render", "sample:ball", "--size", "16", "-o", str(out), "--depth", "/nonexistent/d.npy")
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("size", ["64", b"64", (64.5, 64), (True, 3), [np.inf, 64], None])
def test_sizes_are_checked_by_type(size):
    with pytest.raises(voxray.ParameterError, match="`size`"):
        voxray.render(voxray.phantoms.ball(8), "mip", size=size)


# --- DICOM as scanners write it ------------------------------------------------------------------


def test_a_dicom_file_given_by_name_loads_its_own_series_only(tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    for k in range(4):
        _dicom_slice(folder / f"a{k}.dcm", k, (0, 0, 2.0 * k))
    # Another series in the same folder whose two files share a position, and a file that
    # names no series: neither is the given file's business.
    for k in range(2):
        _dicom_slice(folder / f"other{k}.dcm", k, (0, 0, 5.0), uid="9.9.9")
    _dicom_slice(folder / "loose.dcm", 0, (0, 0, 5.0), uid=None)
    vol = voxray.load(folder / "a2.dcm")
    assert vol.shape == (4, 6, 5) and vol.spacing[0] == pytest.approx(2.0)
    assert voxray.load(folder / "loose.dcm").shape == (1, 6, 5)
    with pytest.raises(voxray.ReadError, match="duplicate slice position"):
        voxray.load(folder / "other0.dcm")


def test_an_enhanced_multiframe_ct_loads_as_its_single_frame_series(tmp_path):
    """highdicom converts a series into one Legacy Converted Enhanced CT file (per-frame
    positions and rescale): the same voxels and geometry as the series."""
    hd = pytest.importorskip("highdicom")
    import pydicom

    folder = tmp_path / "series"
    folder.mkdir()
    for k in range(5):
        _dicom_slice(folder / f"s{k}.dcm", k, (3.0 - 1.5 * k, -4.0, 10.0), iop=(0, 1, 0, 0, 0, -1),
                     RescaleSlope=2.0, RescaleIntercept=-1024.0, StudyInstanceUID="1.2.3", PatientID="p",
                     PatientName="Doe^Jane", StudyDate="20240101", StudyTime="120000", AccessionNumber="1",
                     ReferringPhysicianName="r", Manufacturer="voxray", SeriesNumber=1, InstanceNumber=k + 1,
                     StudyID="1", PatientBirthDate="19700101", PatientSex="O", KVP=120,
                     FrameOfReferenceUID="1.2.3.5", PositionReferenceIndicator="", ImageType=["ORIGINAL", "PRIMARY",
                                                                                              "AXIAL"],
                     ContentDate="20240101", ContentTime="120000", AcquisitionNumber=1,
                     SliceThickness=1.5, BodyPartExamined="HEAD")
    series = voxray.load(folder)
    slices = [pydicom.dcmread(f) for f in sorted(folder.iterdir())]
    enhanced = hd.legacy.LegacyConvertedEnhancedCTImage(
        legacy_datasets=slices, series_instance_uid=hd.UID(), series_number=2, sop_instance_uid=hd.UID(),
        instance_number=1)
    path = tmp_path / "enhanced.dcm"
    enhanced.save_as(path)
    vol = voxray.load(path)
    np.testing.assert_array_equal(np.asarray(vol.data), np.asarray(series.data))
    np.testing.assert_allclose(vol.affine, series.affine, atol=1e-9)
    assert float(np.asarray(series.data).max()) == 2.0 * 504 - 1024


def test_an_rt_dose_grid_loads_with_its_frame_offsets_and_scaling(tmp_path):
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.481.2"
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = pydicom.Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
    ds.Modality, ds.SeriesInstanceUID = "RTDOSE", "1.2.3.9"
    ds.ImagePositionPatient, ds.ImageOrientationPatient = [-10.0, -20.0, 5.0], [1, 0, 0, 0, 1, 0]
    ds.PixelSpacing, ds.NumberOfFrames, ds.Rows, ds.Columns = [2.5, 2.0], 4, 3, 4
    ds.GridFrameOffsetVector = [0.0, 3.0, 6.0, 9.0]
    ds.DoseGridScaling = 0.001
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 32, 32, 31, 0
    px = (np.arange(4 * 3 * 4, dtype=np.uint32).reshape(4, 3, 4) + 1) * 1000
    ds.PixelData = px.tobytes()
    path = tmp_path / "dose.dcm"
    ds.save_as(path, enforce_file_format=True)
    vol = voxray.load(path)
    assert vol.shape == (4, 3, 4) and vol.spacing == pytest.approx((3.0, 2.5, 2.0))
    np.testing.assert_allclose(np.asarray(vol.data), px * 0.001, rtol=1e-6)
    np.testing.assert_allclose(vol.index_to_world([0, 0, 3]), [10.0, 20.0, 14.0], atol=1e-9)


@pytest.mark.parametrize("syntax", ["RLELossless", "JPEG2000Lossless", "JPEGLSLossless"])
def test_compressed_dicom_decodes_to_the_same_voxels(tmp_path, syntax):
    import pydicom
    import pydicom.uid

    pytest.importorskip("pylibjpeg")
    plain, packed = tmp_path / "plain", tmp_path / "packed"
    plain.mkdir()
    packed.mkdir()
    for k in range(3):
        _dicom_slice(plain / f"s{k}.dcm", k, (0, 0, 1.0 * k), shape=(32, 40))
        ds = pydicom.dcmread(plain / f"s{k}.dcm")
        ds.compress(getattr(pydicom.uid, syntax))
        ds.save_as(packed / f"s{k}.dcm")
    np.testing.assert_array_equal(np.asarray(voxray.load(packed).data), np.asarray(voxray.load(plain).data))


def test_a_compressed_series_without_its_decoder_names_the_extra(tmp_path):
    import pydicom
    from pydicom.uid import JPEG2000Lossless

    pytest.importorskip("pylibjpeg")
    folder = tmp_path / "j2k"
    folder.mkdir()
    for k in range(2):
        _dicom_slice(folder / f"s{k}.dcm", k, (0, 0, 1.0 * k), shape=(32, 40))
        ds = pydicom.dcmread(folder / f"s{k}.dcm")
        ds.compress(JPEG2000Lossless)
        ds.save_as(folder / f"s{k}.dcm")
    # The decoders taken away, as on a machine without the extra.
    code = ("import sys\nfrom pydicom.pixels import get_decoder\nfrom pydicom.uid import JPEG2000Lossless\n"
            "d = get_decoder(JPEG2000Lossless)\nfor p in list(d.available_plugins):\n d.remove_plugin(p)\n"
            "import voxray\ntry:\n voxray.load(sys.argv[1])\nexcept voxray.ReadError as e:\n print(e)")
    r = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, text=True, timeout=60)
    assert "pip install 'voxray[dicom]'" in r.stdout and "JPEG 2000" in r.stdout, r.stdout + r.stderr


# --- noise ---------------------------------------------------------------------------------------


def test_a_caught_panic_is_one_line_even_with_rust_backtrace():
    env = dict(os.environ, RUST_BACKTRACE="1")
    code = "import voxray._core as c\ntry:\n c._panic_for_tests()\nexcept Exception as e:\n print(type(e).__name__, e)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert r.stdout.strip() == "VoxrayError internal error in voxray-core: deliberate test panic"
    assert "backtrace" not in r.stderr.lower() and "panicked" not in r.stderr, r.stderr


def test_errors_print_one_line_without_library_warnings_or_huge_numbers(tmp_path):
    import nibabel as nib

    img = nib.Nifti1Image(np.ones((4, 4, 4), np.float32), np.eye(4))
    img.header["pixdim"][1:4] = [0, 0, 0]  # nibabel warns about zero pixdims
    path = tmp_path / "zero.nii"
    nib.save(img, path)
    r = run_cli("info", str(path))
    assert r.returncode == 0 and r.stderr == "", r.stderr  # nibabel's note about the fix stays quiet
    path.write_bytes(path.read_bytes()[:400])  # now truncated: one error line, nothing before it
    r = run_cli("info", str(path))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("voxray: error:")
    huge = tmp_path / "huge.nrrd"
    huge.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: " + b"9" * 100 + b" 2 2\nencoding: raw\n\n")
    r = run_cli("info", str(huge))
    assert r.returncode == 2 and len(r.stderr) < 300, r.stderr


@pytest.mark.parametrize("args,names", [
    (["slice", "sample:ball", "--point", "0,0,0", "--normal", "0,0,1", "--pixel-size", "0"], "pixel_size"),
    (["slice", "sample:ball", "--point", "0,0,0", "--normal", "0,0,1", "--pixel-size", "-1"], "pixel_size"),
    (["slice", "sample:ball", "--point", "1e308,0,0", "--normal", "0,0,1"], "point"),
])
def test_slice_parameters_are_checked_before_any_numpy_warning(args, names, tmp_path):
    r = run_cli(*args, "-o", str(tmp_path / "s.png"))
    assert r.returncode == 2 and f"`{names}`" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "infinity" not in r.stderr


def test_negative_values_need_no_equals_sign(tmp_path):
    r = run_cli("render", "sample:ball", "--mode", "iso", "--light", "-1,0.5,-2", "--size", "16",
                "-o", str(tmp_path / "l.png"))
    assert r.returncode == 0, r.stderr
    r = run_cli("slice", "sample:ball", "--point", "-3,0,0", "--normal", "-1,0,0", "-o", str(tmp_path / "s.png"))
    assert r.returncode == 0, r.stderr


def test_resample_checks_its_limit():
    with pytest.raises(voxray.ParameterError, match="`max_voxels`"):
        voxray.phantoms.ball(8).resample(1.0, max_voxels=-1)
