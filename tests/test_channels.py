"""Images with channels, read one channel at a time from every format that has them. Each file
is written by the format's own library (tifffile, pynrrd, zarr with the NGFF metadata,
nibabel) or, for MetaImage, by its specification's layout (the channels of a voxel together);
the oracle is the array the writer was given."""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray.io.load import channel_count

from conftest import data_file
from test_errors import run_cli


def _channels(n: int = 3, shape=(6, 7, 8)) -> np.ndarray:
    rng = np.random.default_rng(4)
    return rng.integers(0, 60000, (n,) + shape).astype(np.uint16)


def _check(path, data: np.ndarray, **kw) -> None:
    n = data.shape[0]
    assert channel_count(path) == n
    with pytest.raises(voxray.ReadError, match=f"{n} channels; read one with channel=C"):
        voxray.load(path)
    for c in range(n):
        vol = voxray.load(path, channel=c, **kw)
        np.testing.assert_array_equal(vol.data, data[c])
        assert vol.notes["channel"].startswith(f"channel {c}")
    with pytest.raises(voxray.ReadError, match=f"channel {n} is not one of 0 to {n - 1}"):
        voxray.load(path, channel=n)


def test_ome_tiff_channels(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = _channels()
    tifffile.imwrite(tmp_path / "cells.ome.tif", data, ome=True, photometric="minisblack",
                     metadata={"axes": "CZYX", "PhysicalSizeZ": 2.0, "PhysicalSizeY": 0.5, "PhysicalSizeX": 0.5})
    _check(tmp_path / "cells.ome.tif", data)
    assert voxray.load(tmp_path / "cells.ome.tif", channel=1).spacing == pytest.approx((2.0, 0.5, 0.5))
    # ImageJ hyperstacks keep channels inside z (ZCYX).
    tifffile.imwrite(tmp_path / "ij.tif", np.moveaxis(data, 0, 1), imagej=True, metadata={"axes": "ZCYX"})
    _check(tmp_path / "ij.tif", data)


def test_rgb_tiff_stack_samples_are_channels(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = _channels().astype(np.uint8)
    tifffile.imwrite(tmp_path / "rgb.tif", np.moveaxis(data, 0, -1), photometric="rgb")
    _check(tmp_path / "rgb.tif", data)


def test_multi_component_nrrd(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    data = _channels(2)
    # NRRD's axes run fastest first: components, then x, y, z (pynrrd's Fortran order).
    fortran = np.transpose(data, (0, 3, 2, 1))
    header = {"kinds": ["vector", "domain", "domain", "domain"], "space": "left-posterior-superior",
              "space directions": [[np.nan] * 3, [0.5, 0, 0], [0, 0.5, 0], [0, 0, 2.0]], "space origin": [1.0, 2.0, 3.0]}
    nrrd.write(str(tmp_path / "vec.nrrd"), fortran, header)
    _check(tmp_path / "vec.nrrd", data)
    vol = voxray.load(tmp_path / "vec.nrrd", channel=0)
    assert vol.spacing == pytest.approx((2.0, 0.5, 0.5))
    np.testing.assert_allclose(vol.origin, (-1.0, -2.0, 3.0))  # LPS to RAS


def test_multi_channel_metaimage(tmp_path):
    data = _channels(2)
    nz, ny, nx = data.shape[1:]
    header = (f"ObjectType = Image\nNDims = 3\nDimSize = {nx} {ny} {nz}\nElementNumberOfChannels = 2\n"
              "ElementSpacing = 1 1 1\nElementType = MET_USHORT\nElementDataFile = LOCAL\n")
    # MetaImage keeps a voxel's channels together, x fastest among the voxels.
    body = np.moveaxis(data, 0, -1).astype("<u2").tobytes()
    (tmp_path / "two.mha").write_bytes(header.encode() + body)
    _check(tmp_path / "two.mha", data)


def _ome_zarr(path, arr: np.ndarray, axes: list[dict]) -> None:
    import zarr

    root = zarr.open_group(str(path), mode="w", zarr_format=2)
    a = root.create_array("0", shape=arr.shape, dtype=arr.dtype, chunks=tuple(max(1, n // 2) for n in arr.shape))
    a[...] = arr
    root.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
        {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.0] * (arr.ndim - 3) +
                                                     [3.0, 0.5, 0.5]}]}]}]


def test_ome_zarr_channels_and_time(tmp_path):
    space = [{"name": a, "type": "space", "unit": "micrometer"} for a in "zyx"]
    data = _channels(3)
    _ome_zarr(tmp_path / "c.zarr", data, [{"name": "c", "type": "channel"}] + space)
    _check(tmp_path / "c.zarr", data)
    assert voxray.load(tmp_path / "c.zarr", channel=2).spacing == pytest.approx((3.0, 0.5, 0.5))
    # t, c, z, y, x: a frame and a channel.
    tc = np.stack([data, data[::-1] + 1])
    _ome_zarr(tmp_path / "tc.zarr", tc, [{"name": "t", "type": "time"}, {"name": "c", "type": "channel"}] + space)
    assert channel_count(tmp_path / "tc.zarr") == 3
    np.testing.assert_array_equal(voxray.load(tmp_path / "tc.zarr", frame=1, channel=0).data, data[2] + 1)
    with pytest.raises(voxray.ReadError, match="2 time points; read one with frame=T"):
        voxray.load(tmp_path / "tc.zarr", channel=0)
    with pytest.raises(voxray.ReadError, match="frame 2 is not one of 0 to 1"):
        voxray.load(tmp_path / "tc.zarr", channel=0, frame=2)


def test_rgb_nifti_components(tmp_path):
    nib = pytest.importorskip("nibabel")
    data = _channels(3).astype(np.uint8)
    rgb = np.zeros(data.shape[1:][::-1], dtype=[("R", "u1"), ("G", "u1"), ("B", "u1")])
    for k, name in enumerate("RGB"):
        rgb[name] = data[k].T
    nib.save(nib.Nifti1Image(rgb, np.diag([0.5, 0.5, 2.0, 1.0])), tmp_path / "rgb.nii.gz")
    _check(tmp_path / "rgb.nii.gz", data)


def test_the_cit168_rgba_atlas_reads_as_four_channels(shared_data):
    nib = pytest.importorskip("nibabel")
    path = data_file(shared_data, "CIT168_rgba.nii.gz")
    img = nib.load(path)
    raw = np.asanyarray(img.dataobj)
    assert channel_count(path) == 4
    for c, name in enumerate("RGBA"):
        np.testing.assert_array_equal(voxray.load(path, channel=c).data, raw[name].T)


def test_a_4d_nifti_read_as_channels_equals_its_frames(shared_data):
    path = data_file(shared_data, "pcasl.nii.gz")
    np.testing.assert_array_equal(voxray.load(path, channel=3).data, voxray.load(path, frame=3).data)
    with pytest.raises(voxray.ReadError, match="not both"):
        voxray.load(path, channel=1, frame=1)


def test_one_channel_files_and_formats_without_channels_refuse_a_channel(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    tifffile.imwrite(tmp_path / "one.tif", _channels(1)[0])
    assert channel_count(tmp_path / "one.tif") == 1
    assert voxray.load(tmp_path / "one.tif", channel=0).shape == (6, 7, 8)
    with pytest.raises(voxray.ReadError, match="channel 1 of an image of one channel"):
        voxray.load(tmp_path / "one.tif", channel=1)
    np.save(tmp_path / "a.npy", _channels(1)[0])
    with pytest.raises(voxray.ParameterError, match="npy images have no channels"):
        voxray.load(tmp_path / "a.npy", channel=0)


def test_cli_channels_info_and_additive_render(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = _channels(2, (16, 16, 16))
    tifffile.imwrite(tmp_path / "c.ome.tif", data, ome=True, photometric="minisblack", metadata={"axes": "CZYX"})
    r = run_cli("info", str(tmp_path / "c.ome.tif"))
    assert r.returncode == 0, r.stderr
    assert "channels:    2" in r.stdout
    r = run_cli("info", str(tmp_path / "c.ome.tif"), "--channel", "1")
    assert r.returncode == 0 and "channel 1 of 2" in r.stdout
    both, one, two = (tmp_path / f"{n}.npy" for n in ("both", "one", "two"))
    for out, chans, says in ((both, "all", "2 channels, additive"), (one, "0", "1 channels, additive")):
        r = run_cli("render", str(tmp_path / "c.ome.tif"), "--mode", "dvr", "--channels", chans, "--size", "24",
                    "--background", "none", "-o", str(out))
        assert r.returncode == 0, r.stderr
        assert says in r.stdout
    a, b = np.load(both), np.load(one)
    assert a.shape == (24, 24, 4)
    assert (a[..., 0] > b[..., 0]).any()  # channel 1 (magenta) adds red where channel 0 (green) has none
    np.testing.assert_allclose(a[..., 1], b[..., 1], atol=1e-6)  # magenta adds no green
    r = run_cli("render", str(tmp_path / "c.ome.tif"), "--channels", "0,5", "--mode", "dvr", "-o", str(two))
    assert r.returncode == 2 and "channels 0 to 1" in r.stderr


def test_cli_channel_axis_t_reads_a_series_fourth_axis_as_channels(tmp_path):
    """``--channel-axis t``: a 4D NIfTI's volumes and an OME-Zarr image's time points are
    channels: ``info`` counts them, ``--channel C`` reads entry C (the array nibabel or zarr
    was given), ``render --channels all`` draws each in its own colour; the flag on a file
    without a fourth axis, or beside ``--frame``, is a one-line usage error."""
    nib = pytest.importorskip("nibabel")
    data = _channels(2, (16, 16, 16))
    data[0, :, :, 8:] = 0  # channel 0 (green) only left of the middle, channel 1 (magenta) right
    data[1, :, :, :8] = 0
    nii = tmp_path / "two.nii.gz"
    nib.save(nib.Nifti1Image(np.transpose(data, (3, 2, 1, 0)), np.eye(4)), nii)
    space = [{"name": a, "type": "space", "unit": "micrometer"} for a in "zyx"]
    _ome_zarr(tmp_path / "t.zarr", data, [{"name": "t", "type": "time"}] + space)
    for path in (nii, tmp_path / "t.zarr"):
        r = run_cli("info", str(path), "--channel-axis", "t")
        assert r.returncode == 0 and "channels:    2" in r.stdout, r.stderr
        for c in range(2):
            npy = tmp_path / f"c{c}.npy"
            r = run_cli("convert", str(path), str(npy), "--channel-axis", "t", "--channel", str(c))
            assert r.returncode == 0, r.stderr
            np.testing.assert_array_equal(np.load(npy), data[c])
        out = tmp_path / "both.npy"
        r = run_cli("render", str(path), "--channel-axis", "t", "--mode", "dvr", "--channels", "all", "--size", "24",
                    "--background", "none", "-o", str(out))
        assert r.returncode == 0 and "2 channels, additive" in r.stdout, r.stderr
        rgba = np.load(out)
        left, right = rgba[:, :10], rgba[:, 14:]  # x grows to the right in the default view
        assert left[..., 1].max() > 0 and left[..., 0].max() == 0  # green alone
        assert right[..., 0].max() > 0 and right[..., 1].max() == 0  # magenta alone
    r = run_cli("render", str(nii), "--channel-axis", "t", "--frame", "0", "-o", str(out))
    assert r.returncode == 2 and "give --channel, not --frame" in r.stderr
    npy = tmp_path / "flat.npy"
    np.save(npy, data[0])
    r = run_cli("info", str(npy), "--channel-axis", "t")
    assert r.returncode == 2 and "only 4D NIfTI and OME-Zarr series" in r.stderr


def test_cli_info_describes_a_4d_series_by_its_first_frame(tmp_path):
    """``info`` on a 4D NIfTI names the frame count and shows frame 0 (nibabel's array), where
    reading the series without a frame is refused."""
    nib = pytest.importorskip("nibabel")
    data = _channels(3, (5, 6, 7)).astype(np.float32)
    path = tmp_path / "series.nii.gz"
    nib.save(nib.Nifti1Image(np.transpose(data, (3, 2, 1, 0)), np.eye(4)), path)
    r = run_cli("info", str(path))
    assert r.returncode == 0, r.stderr
    assert "frames:      3 (shown: frame 0" in r.stdout
    lo, hi = float(data[0].min()), float(data[0].max())
    assert f"values:      {lo:g} .. {hi:g}" in r.stdout
