"""Readers and writers against the reference libraries (SimpleITK, nibabel, pynrrd, tifffile,
zarr) and against the data README; the mutation test for damaged files."""

from __future__ import annotations

import os
import shutil
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest

import voxray
from voxray import VoxrayError

from conftest import data_file

RNG = np.random.default_rng(11)
LPS = np.diag([-1.0, -1.0, 1.0])


def tilted_volume(dtype=np.int16):
    c, s = np.cos(0.5), np.sin(0.5)
    return voxray.Volume(RNG.integers(-300, 3000, size=(5, 6, 7)).astype(dtype), spacing=(2.5, 0.8, 0.6),
                         origin=(3.0, -4.0, 5.0), direction=[[c, 0, s], [0, 1, 0], [-s, 0, c]])


def sitk_geometry(img):
    """SimpleITK's own geometry, in RAS: affine from index (i, j, k) to world."""
    d = np.array(img.GetDirection()).reshape(3, 3)
    lin = LPS @ d @ np.diag(img.GetSpacing())
    return lin, LPS @ np.array(img.GetOrigin())


@pytest.mark.parametrize("suffix", [".mha", ".nrrd", ".nii.gz"])
def test_voxray_writes_what_simpleitk_reads(tmp_path, suffix):
    import SimpleITK as sitk

    vol = tilted_volume()
    path = voxray.io.save(vol, tmp_path / f"v{suffix}")
    img = sitk.ReadImage(str(path))
    assert np.array_equal(sitk.GetArrayFromImage(img), vol.data)
    lin, origin = sitk_geometry(img)
    np.testing.assert_allclose(lin, vol.affine[:3, :3], atol=1e-5)
    np.testing.assert_allclose(origin, vol.origin, atol=1e-5)


@pytest.mark.parametrize("suffix", [".mha", ".mhd", ".nrrd", ".nii.gz"])
def test_voxray_reads_what_simpleitk_writes(tmp_path, suffix):
    import SimpleITK as sitk

    arr = RNG.integers(0, 60000, size=(4, 5, 6)).astype(np.uint16)
    img = sitk.GetImageFromArray(arr)
    img.SetSpacing((0.7, 0.9, 3.0))
    img.SetOrigin((12.0, -7.0, 4.0))
    c, s = np.cos(0.3), np.sin(0.3)
    img.SetDirection((c, -s, 0, s, c, 0, 0, 0, 1))
    sitk.WriteImage(img, str(tmp_path / f"v{suffix}"))
    vol = voxray.load(tmp_path / f"v{suffix}")
    assert np.array_equal(vol.data, arr)
    lin, origin = sitk_geometry(img)
    np.testing.assert_allclose(vol.affine[:3, :3], lin, atol=1e-6)
    np.testing.assert_allclose(vol.origin, origin, atol=1e-6)


def test_tiff_written_by_voxray_reads_in_tifffile(tmp_path):
    import tifffile

    vol = voxray.Volume(RNG.integers(0, 255, size=(4, 5, 6)).astype(np.uint8), spacing=(2.0, 0.5, 0.25))
    path = voxray.io.save(vol, tmp_path / "v.tif")
    with tifffile.TiffFile(path) as tif:
        assert np.array_equal(tif.asarray(), vol.data)
        assert tif.imagej_metadata["spacing"] == 2.0
    back = voxray.load(path)
    assert back.spacing == pytest.approx((2.0, 0.5, 0.25))


def test_ome_zarr_written_by_voxray_reads_in_zarr(tmp_path):
    import zarr

    vol = tilted_volume(np.uint16)
    path = voxray.io.save(vol, tmp_path / "v.zarr")
    root = zarr.open_group(str(path), mode="r")
    ms = root.attrs["multiscales"][0]
    assert [a["name"] for a in ms["axes"]] == ["z", "y", "x"]
    assert ms["datasets"][0]["coordinateTransformations"][0]["scale"] == list(vol.spacing)
    assert np.array_equal(root["0"][...], vol.data)


def test_nifti_written_by_voxray_reads_in_nibabel(tmp_path):
    import nibabel as nib

    vol = tilted_volume()
    img = nib.load(str(voxray.io.save(vol, tmp_path / "v.nii")))
    assert np.array_equal(np.asarray(img.dataobj).T, vol.data)
    np.testing.assert_allclose(img.affine, vol.affine, atol=1e-5)


# -- the shared data, as its README describes it -------------------------------------------------

README = {  # file: (dims i x j x k, spacing (x, y, z), max value)
    "engine.nii.gz": ((256, 256, 128), (1, 1, 1), 255),
    "bonsai.nii.gz": ((256, 256, 256), (1, 1, 1), 255),
    "heptane.nii.gz": ((302, 302, 302), (1, 1, 1), 255),
    "fuel.nii.gz": ((64, 33, 32), (1, 1, 1), 255),
    "CT_AVM.nii.gz": ((256, 242, 154), (0.72, 0.72, 1), 563.2),
    "chris_MRA.nii.gz": ((200, 256, 120), (0.52, 0.52, 0.65), 254),
    "MR_Gd.nii.gz": ((176, 188, 144), (0.98, 0.98, 1.0), 1653),
    "stroke_T1.nii.gz": ((124, 160, 140), (1, 1, 1), 252),
}


@pytest.mark.parametrize("name", list(README))
def test_shared_data_matches_its_readme(shared_data, name):
    dims, spacing, top = README[name]
    vol = voxray.load(data_file(shared_data, name))
    assert vol.dims == dims
    np.testing.assert_allclose(vol.spacing_xyz, spacing, atol=0.011)
    lo, hi = vol.value_range()
    assert lo >= 0
    assert hi == pytest.approx(top, rel=0.002)


def test_real_dicom_shuffled_and_with_a_slice_removed(shared_data, tmp_path):
    folder = data_file(shared_data, "dicom-mr-head")
    files = sorted(folder.iterdir())
    ref = voxray.load(folder)
    rng = np.random.default_rng(5)
    shuffled = voxray.load([files[i] for i in rng.permutation(len(files))])
    assert np.array_equal(shuffled.data, ref.data) and shuffled.origin == pytest.approx(ref.origin)
    copy = tmp_path / "dicom"
    shutil.copytree(folder, copy)
    import pydicom

    z = [float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2]) for f in sorted(copy.iterdir())]
    middle = sorted(copy.iterdir())[int(np.argsort(z)[60])]
    middle.unlink()
    with pytest.raises(voxray.ReadError, match=r"1 missing slice\(s\) between positions"):
        voxray.load(copy)


# -- geometry honoured in renders ----------------------------------------------------------------

def test_anisotropic_ball_is_a_round_disc_from_every_side():
    # A ball of radius 20 sampled with slices 4x further apart than the in-plane voxels.
    r = 20.0
    vol = voxray.phantoms.ball((14, 56, 56), r, spacing=(4.0, 1.0, 1.0))
    for cam in (voxray.Camera(), voxray.Camera(azimuth=90), voxray.Camera(elevation=-90),
                voxray.Camera(azimuth=40, elevation=30)):
        cam = cam.replace(view_width=64.0)
        img = voxray.render(vol, "xray", camera=cam, size=64)
        mask = img.values > 0.5 * img.values.max()
        rows, cols = np.nonzero(mask)
        h, w = rows.max() - rows.min() + 1, cols.max() - cols.min() + 1
        assert abs(h - w) <= 1, f"not round: {h} x {w}"
        # The disc's area at half maximum: chord 2 sqrt(r^2 - p^2) >= r  <=>  p <= r sqrt(3) / 2.
        assert mask.sum() == pytest.approx(np.pi * (r * np.sqrt(3) / 2) ** 2, rel=0.04)


def test_tilted_grid_renders_in_world_space():
    # An ellipsoid aligned with a rotated grid is a rotated ellipsoid in the world: its X-ray
    # along world z must match the analytic chord of that rotated ellipsoid.
    from rays import look_at_rays

    c, s = np.cos(0.6), np.sin(0.6)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    base = voxray.phantoms.ellipsoid((64, 64, 64), (24.0, 18.0, 28.0))
    vol = voxray.Volume(base.data, origin=(5.0, -3.0, 2.0), direction=rot)
    centre = vol.center
    eye = centre + (0, 0, -300)
    img = voxray.render(vol, "xray", camera=voxray.Camera.look_at(eye, centre, (0, -1, 0), view_width=70.0), size=70)
    o, d = look_at_rays(eye, centre, (0, -1, 0), 70, 70, view_width=70.0)
    # Into the ellipsoid's frame (the grid's axes), where it is axis-aligned.
    ol, dl = (o - centre) @ rot, d @ rot
    want = voxray.phantoms.ellipsoid_line_integral(ol, dl, (0, 0, 0), (28.0, 18.0, 24.0))
    sel = want > 0.3 * want.max()
    assert np.mean(np.abs(img.values[sel] - want[sel]) / want[sel]) < 0.005


# -- damaged files -------------------------------------------------------------------------------

def _mutations(blob: bytes, rng, n: int):
    for k in range(n):
        b = bytearray(blob)
        kind = k % 3
        if kind == 0:  # truncated
            yield bytes(b[: rng.integers(0, len(b))])
        elif kind == 1:  # bytes flipped, mostly in the header
            for _ in range(rng.integers(1, 8)):
                i = int(rng.integers(0, min(len(b), 600)))
                b[i] = int(rng.integers(0, 256))
            yield bytes(b)
        else:  # a header number changed into something large
            text = bytes(b)
            i = int(rng.integers(0, min(len(b), 400)))
            yield text[:i] + b"99999999" + text[i + 8:]


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz", ".nrrd", ".mha", ".tif", ".npy"])
def test_mutated_files_fail_cleanly_within_the_voxel_limit(tmp_path, suffix):
    vol = voxray.Volume(RNG.integers(0, 255, size=(6, 7, 8)).astype(np.uint8), spacing=(2.0, 1.0, 1.0))
    clean = voxray.io.save(vol, tmp_path / f"clean{suffix}")
    blob = Path(clean).read_bytes()
    rng = np.random.default_rng(zlib.crc32(suffix.encode()))
    limit = 20_000
    for n, mutated in enumerate(_mutations(blob, rng, 60)):
        p = tmp_path / f"m{n}{suffix}"
        p.write_bytes(mutated)
        tracemalloc.start()
        try:
            voxray.load(p, max_voxels=limit)
        except VoxrayError:
            pass
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < 64 * limit + 4_000_000, f"mutation {n} allocated {peak} bytes"
        os.unlink(p)


def test_resample_matches_scipy_map_coordinates():
    from scipy.ndimage import map_coordinates

    arr = RNG.random((9, 14, 11)).astype(np.float32)
    vol = voxray.Volume(arr, spacing=(3.0, 1.0, 1.2), origin=(1.0, 2.0, 3.0))
    out = vol.resample((1.0, 0.7, 0.5), threads=2)
    assert out.shape == (27, 20, 26)
    # Old index of each new centre, written here from the documented rule.
    axes = [(-0.5 + (np.arange(n) + 0.5) * s_new / s_old) for n, s_new, s_old in zip(out.shape, out.spacing, vol.spacing)]
    zz, yy, xx = np.meshgrid(*axes, indexing="ij")
    want = map_coordinates(arr.astype(np.float64), [zz, yy, xx], order=1, mode="nearest")
    np.testing.assert_allclose(out.data, want, atol=1e-5)
    # The box is kept: its corners agree.
    np.testing.assert_allclose(out.index_to_world([-0.5] * 3), vol.index_to_world([-0.5] * 3), atol=1e-12)
    ints = voxray.Volume((arr * 1000).astype(np.int16), spacing=(3.0, 1.0, 1.0)).resample(1.0)
    assert ints.dtype == np.int16 and ints.shape == (27, 14, 11)
    with pytest.raises(voxray.LimitError, match="above the limit"):
        vol.resample(0.01, max_voxels=10**6)
    with pytest.raises(voxray.ParameterError, match="`spacing`"):
        vol.resample((1.0, -1.0, 1.0))


def test_headers_claiming_more_than_the_file_holds_are_refused_before_reading(tmp_path):
    import nibabel as nib
    import tifffile

    # NIfTI: a valid header for 10^8 voxels, followed by a few bytes.
    hdr = nib.Nifti1Header()
    hdr.set_data_shape((1000, 1000, 100))
    hdr.set_data_dtype(np.uint8)
    hdr["vox_offset"] = 352
    (tmp_path / "big.nii").write_bytes(hdr.binaryblock + b"\0" * 4 + b"\0" * 100)
    (tmp_path / "big.nii.gz").write_bytes(gzip_bytes(hdr.binaryblock + b"\0" * 104))
    (tmp_path / "big.nrrd").write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1000 1000 100\n"
                                        b"encoding: raw\n\n" + b"\0" * 100)
    (tmp_path / "big.mha").write_bytes(b"ObjectType = Image\nNDims = 3\nDimSize = 1000 1000 100\n"
                                       b"ElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + b"\0" * 100)
    tifffile.imwrite(tmp_path / "big.tif", np.zeros((3, 40, 40), np.uint8), photometric="minisblack")
    blob = bytearray((tmp_path / "big.tif").read_bytes())
    (tmp_path / "big.tif").write_bytes(bytes(blob[: len(blob) // 3]))
    for name in ("big.nii", "big.nii.gz", "big.nrrd", "big.mha", "big.tif"):
        tracemalloc.start()
        with pytest.raises(voxray.ReadError, match=name.replace(".", r"\.")):
            voxray.load(tmp_path / name)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 20_000_000, f"{name}: {peak} bytes allocated before refusing"


def gzip_bytes(b: bytes) -> bytes:
    import gzip

    return gzip.compress(b)
