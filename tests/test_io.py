"""Reading NIfTI (files written here by nibabel, and real data), and writing images."""

from __future__ import annotations

import nibabel as nib
import numpy as np
import pytest

import voxray
from voxray import LimitError

from conftest import data_file


def test_nifti_geometry_and_scaling_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    ijk = rng.integers(0, 200, size=(7, 5, 3)).astype(np.uint8)  # nibabel order: i, j, k
    c, s = np.cos(0.3), np.sin(0.3)
    affine = np.array([[0.5 * c, -0.7 * s, 0, 10], [0.5 * s, 0.7 * c, 0, -20], [0, 0, 2.5, 5], [0, 0, 0, 1]])
    img = nib.Nifti1Image(ijk, affine)
    img.header.set_slope_inter(0.5, -3.0)
    path = tmp_path / "t.nii.gz"
    nib.save(img, path)
    vol = voxray.load(path)
    assert vol.shape == (3, 5, 7)
    np.testing.assert_allclose(vol.data, ijk.T * 0.5 - 3.0)
    np.testing.assert_allclose(vol.spacing, (2.5, 0.7, 0.5))
    np.testing.assert_allclose(vol.origin, (10, -20, 5))
    np.testing.assert_allclose(vol.affine, affine, atol=1e-12)
    # Index (i, j, k) = (4, 2, 1) lands where the file's affine says.
    np.testing.assert_allclose(vol.index_to_world((4, 2, 1)), (affine @ [4, 2, 1, 1])[:3])


def test_unscaled_nifti_keeps_its_dtype_without_copy(tmp_path):
    arr = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    nib.save(nib.Nifti1Image(arr, np.eye(4)), tmp_path / "a.nii")
    vol = voxray.load(tmp_path / "a.nii")
    assert vol.dtype == np.int16 and np.array_equal(vol.data, arr.T)


def test_voxel_limit_is_checked_before_reading(tmp_path):
    nib.save(nib.Nifti1Image(np.zeros((10, 10, 10), np.uint8), np.eye(4)), tmp_path / "a.nii")
    with pytest.raises(LimitError, match="claims 1000 voxels"):
        voxray.load(tmp_path / "a.nii", max_voxels=999)


def test_4d_nifti_says_its_frames_and_reads_one(tmp_path):
    data = np.arange(4 * 4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 4, 3)
    nib.save(nib.Nifti1Image(data, np.eye(4)), tmp_path / "a.nii")
    with pytest.raises(voxray.ReadError, match=r"a 4D series of 3 frames of \(4, 4, 4\).*--frame T, 0 to 2"):
        voxray.load(tmp_path / "a.nii")
    np.testing.assert_array_equal(voxray.load(tmp_path / "a.nii", frame=2).data, data[..., 2].T)
    nib.save(nib.Nifti1Image(np.zeros((4, 4, 4, 3, 2), np.uint8), np.eye(4)), tmp_path / "b.nii")
    with pytest.raises(voxray.ReadError, match=r"need a 3D image, found shape \(4, 4, 4, 3, 2\)"):
        voxray.load(tmp_path / "b.nii")


def test_dtype_conversion_rule():
    assert voxray.Volume(np.zeros((2, 2, 2), np.int32)).dtype == np.uint16
    assert voxray.Volume(np.full((2, 2, 2), -5, np.int64)).dtype == np.int16
    assert voxray.Volume(np.full((2, 2, 2), 70000, np.int32)).dtype == np.float32
    assert voxray.Volume(np.zeros((2, 2, 2), np.float64)).dtype == np.float32
    assert voxray.Volume(np.zeros((2, 2, 2), np.int8)).dtype == np.int16
    assert voxray.Volume(np.zeros((2, 2, 2), bool)).dtype == np.uint8
    a = np.zeros((3, 3, 3), np.uint16)
    assert voxray.Volume(a).data is a  # no copy


def test_ct_avm_scale_factor_is_applied(shared_data):
    path = data_file(shared_data, "CT_AVM.nii.gz")
    vol = voxray.load(path)
    # The data README: stored bytes 0..255 times the scale factor give 0 .. 563.2.
    assert vol.dtype == np.float32
    np.testing.assert_allclose(vol.value_range(), (0.0, 563.2), atol=0.05)
    raw = np.asarray(nib.load(str(path)).dataobj.get_unscaled())
    assert raw.max() == 255
    np.testing.assert_allclose(vol.spacing[1:], (0.72, 0.72), atol=0.01)


def test_npy_input(tmp_path):
    arr = np.random.default_rng(1).random((4, 5, 6)).astype(np.float32)
    np.save(tmp_path / "v.npy", arr)
    assert np.array_equal(voxray.load(tmp_path / "v.npy").data, arr)
