"""Slices against scipy.ndimage.map_coordinates and the array itself."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import voxray
from voxray import Volume

from test_errors import run_cli

RNG = np.random.default_rng(21)


def plane_points(s: voxray.Slice) -> np.ndarray:
    """World positions of every pixel centre, from the documented mapping."""
    h, w = s.values.shape
    cols = (np.arange(w) + 0.5 - w / 2) * s.pixel_size[0]
    rows = (np.arange(h) + 0.5 - h / 2) * s.pixel_size[1]
    return s.centre + cols[None, :, None] * s.right - rows[:, None, None] * s.up


def to_index(vol: Volume, pts: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(vol.affine)
    ijk = pts @ inv[:3, :3].T + inv[:3, 3]
    return ijk  # (..., 3) as (i, j, k)


@pytest.mark.parametrize("trial", range(5))
def test_oblique_slices_match_map_coordinates(trial):
    c, s = np.cos(0.4 * trial), np.sin(0.4 * trial)
    vol = Volume(RNG.random((17, 19, 23)).astype(np.float32), spacing=(1.5, 1.0, 0.8), origin=(2, -1, 3),
                 direction=[[c, -s, 0], [s, c, 0], [0, 0, 1]])
    normal = RNG.normal(size=3)
    point = vol.center + RNG.normal(size=3)
    for interp, order in (("trilinear", 1), ("nearest", 0)):
        sl = voxray.slice(vol, point=point, normal=normal, pixel_size=0.7, size=(40, 36), interpolation=interp)
        ijk = to_index(vol, plane_points(sl))
        inside = np.all((ijk >= -0.5) & (ijk <= np.array(vol.dims) - 0.5), axis=-1)
        want = map_coordinates(vol.data.astype(np.float64), [ijk[..., 2], ijk[..., 1], ijk[..., 0]],
                               order=order, mode="nearest")
        assert inside.sum() > 200
        if order == 1:
            np.testing.assert_allclose(sl.values[inside], want[inside], atol=1e-5)
        else:
            assert np.array_equal(sl.values[inside], want[inside].astype(np.float32))
        assert np.all(np.isnan(sl.values[~inside]))


def test_axis_slices_are_the_array_slices():
    vol = Volume(RNG.integers(0, 1000, size=(7, 9, 11)).astype(np.int16), spacing=(2.0, 1.0, 0.5))
    for axis, index, want in (("z", 3, vol.data[3]), ("y", 4, vol.data[:, 4]), ("x", 5, vol.data[:, :, 5])):
        s = voxray.slice(vol, axis=axis, index=index, interpolation="nearest")
        assert np.array_equal(s.values, want.astype(np.float32))
    s = voxray.slice(vol, axis="y", index=0)
    assert s.pixel_size == (0.5, 2.0)
    by_position = voxray.slice(vol, axis="z", position=6.0, interpolation="nearest")  # 6 mm / 2 mm = index 3
    assert np.array_equal(by_position.values, vol.data[3].astype(np.float32))


def test_thick_slab_reductions():
    vol = Volume(RNG.random((12, 10, 8)).astype(np.float32))
    for mode, fn in (("max", np.max), ("min", np.min), ("mean", np.mean)):
        s = voxray.slice(vol, axis="z", index=5, thickness=4.0, slab=mode, step=1.0, interpolation="nearest")
        np.testing.assert_allclose(s.values, fn(vol.data[3:8], axis=0), rtol=1e-6)


def test_slices_do_not_depend_on_the_thread_count():
    vol = Volume(RNG.random((40, 37, 33)).astype(np.float32), spacing=(1.5, 1.0, 0.8))
    for kw in ({}, {"thickness": 3.0, "slab": "mean"}):
        got = [voxray.slice(vol, point=vol.center, normal=(0.3, -0.5, 0.81), pixel_size=0.7, size=(61, 47),
                            threads=t, **kw).values for t in (1, 2, 4)]
        assert np.isfinite(got[0]).sum() > 1000
        for g in got[1:]:
            np.testing.assert_array_equal(g, got[0])
    with pytest.raises(voxray.ParameterError, match="`threads`"):
        voxray.slice(vol, axis="z", index=1, threads=0)


def test_slice_errors():
    vol = voxray.phantoms.ball(8)
    with pytest.raises(voxray.ParameterError, match="`index`: must be 0 to 7"):
        voxray.slice(vol, axis="z", index=8)
    with pytest.raises(voxray.ParameterError, match="`axis`"):
        voxray.slice(vol, axis="w", index=1)
    with pytest.raises(voxray.ParameterError, match="`up`"):
        voxray.slice(vol, point=(3, 3, 3), normal=(0, 0, 1), up=(0, 0, 5))
    with pytest.raises(voxray.ParameterError, match="`slab`"):
        voxray.slice(vol, axis="z", index=1, thickness=2, slab="median")


def test_slice_cli(tmp_path):
    r = run_cli("slice", "sample:shepp-logan", "--axis", "z", "--index", "60", "--threads", "2",
                "-o", str(tmp_path / "s.npy"))
    assert r.returncode == 0, r.stderr
    want = voxray.slice(voxray.load("sample:shepp-logan"), axis="z", index=60)
    np.testing.assert_array_equal(np.load(tmp_path / "s.npy"), want.values)
    r = run_cli("slice", "sample:ball", "--point", "31.5,31.5,31.5", "--normal", "1,1,0", "--thickness", "6",
                "-o", str(tmp_path / "o.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o.png").stat().st_size > 100
    r = run_cli("slice", "sample:ball", "--axis", "q", "--index", "1", "-o", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "voxray: error:" in r.stderr


def _orientation_files(tmp_path):
    """The orientation phantom in one world, stored four ways: RAS, LPS (x and y flipped), with
    the array axes permuted, and tilted 20 degrees about x."""
    from voxray.io import save

    ph = voxray.phantoms.orientation(40)
    d = ph.data
    n = d.shape[0] - 1
    out = {}
    out["ras"] = save(voxray.Volume(d), tmp_path / "ras.nii.gz")
    out["lps"] = save(voxray.Volume(np.ascontiguousarray(d[:, ::-1, ::-1]), origin=(n, n, 0),
                                    direction=np.diag([-1.0, -1.0, 1.0])), tmp_path / "lps.nii.gz")
    # Array [y, z, x]: index i runs along world x, j along world z, k along world y.
    perm = np.ascontiguousarray(d.transpose(1, 0, 2))
    out["permuted"] = save(voxray.Volume(perm, direction=np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]])),
                           tmp_path / "permuted.nii.gz")
    t = np.radians(20)
    tilt = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    out["tilted"] = save(voxray.Volume(d, direction=tilt), tmp_path / "tilted.nii.gz")
    return out


@pytest.mark.parametrize("stored", ["ras", "lps", "permuted", "tilted"])
def test_viewer_panels_follow_the_anatomy_not_the_storage(tmp_path, stored):
    """Coronal: superior (the +z cylinder) up, the patient's right (the +x ball) on the left;
    axial from the feet: anterior (the +y cube) up, right on the left; sagittal: superior up,
    anterior on the left. Whatever order the file keeps its voxels in."""
    import io

    from PIL import Image

    from voxray.viewer.frames import load, slice_view

    path = _orientation_files(tmp_path)[stored]
    loaded = load(str(path), str(path))
    planes = {}
    for axis in "zyx":
        meta, png = slice_view(loaded, axis, loaded.volume.shape["zyx".index(axis)] // 2)
        planes[meta["plane"]] = (meta, np.asarray(Image.open(io.BytesIO(png)).convert("L")).astype(int))
    assert set(planes) == {"axial", "coronal", "sagittal"}

    def centroid(img, lo, hi):
        rows, cols = np.nonzero((img >= lo) & (img <= hi))
        assert len(rows), (lo, hi)
        return rows.mean() / img.shape[0], cols.mean() / img.shape[1]

    # Grey levels over each slice's own range: ball 1.0, cube 0.75, cylinder 0.5, core 0.25.
    meta, img = planes["coronal"]  # ball, cylinder, core: 0.5 -> 128
    assert meta["labels"] == {"top": "S", "bottom": "I", "left": "R", "right": "L"}
    assert centroid(img, 110, 145)[0] < 0.45  # the cylinder above the centre
    assert centroid(img, 240, 255)[1] < 0.45  # the ball on the screen's left
    meta, img = planes["axial"]  # ball, cube (0.75 -> 191), core
    assert meta["labels"] == {"top": "A", "bottom": "P", "left": "R", "right": "L"}
    assert centroid(img, 175, 205)[0] < 0.45  # the cube (anterior) above the centre
    assert centroid(img, 240, 255)[1] < 0.45  # the ball on the left
    meta, img = planes["sagittal"]  # cube (-> 255), cylinder (0.5 -> 170), core
    assert meta["labels"] == {"top": "S", "bottom": "I", "left": "A", "right": "P"}
    assert centroid(img, 155, 185)[0] < 0.45  # the cylinder above
    assert centroid(img, 240, 255)[1] < 0.45  # the cube (anterior) on the left
