"""Layers: several volumes in one ray pass. Oracles: SciPy's resampling of an overlay onto the
base grid, numpy's first labelled voxel of each column and colour tables read from files,
the sum of single-channel renders, and voxray's MIP (tested against numpy elsewhere) coloured
by numpy's interpolation of the transfer function."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import voxray
from voxray import Camera, TransferFunction, Volume
from voxray.labels import default_label_table, read_label_table
from voxray.layers import Layer, render_layers

from conftest import data_file
from test_errors import run_cli


def _labelled_phantom(n: int = 40):
    """Two balls and a box of labels 1, 2, 3 (the box overlaps ball 2, which wins there)."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float64)
    lab = np.zeros((n, n, n), np.uint8)
    lab[(x - 12) ** 2 + (y - 20) ** 2 + (z - 20) ** 2 <= 7 ** 2] = 1
    lab[5:15, 25:35, 22:34] = 3
    lab[(x - 28) ** 2 + (y - 20) ** 2 + (z - 20) ** 2 <= 6 ** 2] = 2
    return lab


def test_label_layer_shows_each_columns_first_label_in_its_table_colour():
    """Looking along +z, one pixel per voxel, opaque labels: every pixel is exactly the table
    colour of the first labelled voxel of its column (numpy), and no other colour appears."""
    lab = _labelled_phantom()
    n = lab.shape[0]
    table = default_label_table([0, 1, 2, 3])
    img = render_layers([Layer(Volume(lab), labels=table)], Camera(view_width=n), size=n, background=None)
    rgba = img.values
    hit = (lab > 0).any(axis=0)
    first = np.argmax(lab > 0, axis=0)
    front = np.take_along_axis(lab, first[None], axis=0)[0]
    want = np.array([table[int(v)].color if v else (0, 0, 0) for v in front.ravel()]).reshape(n, n, 3)
    np.testing.assert_allclose(rgba[hit][:, :3], want[hit], atol=1e-5)
    assert (rgba[~hit] == 0).all()
    colours = np.array([table[v].color for v in (1, 2, 3)])
    dist = np.abs(rgba[hit][:, None, :3] - colours[None]).max(axis=-1)
    assert dist.min(axis=1).max() < 1e-5  # no colour outside the table
    assert len(set(dist.argmin(axis=1))) == 3


@pytest.mark.parametrize("table_file", ["AllenAtlas.json", "AllenAtlas_itksnap.txt"])
def test_atlas_labels_over_anatomy_show_their_table_colours(shared_data, table_file):
    """The AllenAtlas as a label layer over its own intensities drawn faintly: where a label is
    frontmost and opaque, the pixel has that structure's colour from either table file."""
    atlas = voxray.load(data_file(shared_data, "AllenAtlas.nii.gz"))
    table = read_label_table(data_file(shared_data, table_file))
    nz, ny, nx = atlas.shape
    anatomy = Volume((atlas.data > 0).astype(np.float32), spacing=atlas.spacing, origin=atlas.origin,
                     direction=atlas.direction)
    faint = TransferFunction([(0, 0, 0, 0, 0), (1, 1, 1, 1, 0.0)])
    cam = Camera()
    img = render_layers([Layer(anatomy, transfer_function=faint), Layer(atlas, labels=table)], cam,
                        size=(nx, ny), background=None)
    data = atlas.data
    hit = (data > 0).any(axis=0)
    first = np.argmax(data > 0, axis=0)
    front = np.take_along_axis(data, first[None], axis=0)[0]
    known = hit & np.isin(front, [v for v in table.labels if v])
    want = np.array([table[int(v)].color for v in front[known]])
    assert known.sum() > 0.3 * hit.sum()
    np.testing.assert_allclose(img.values[known][:, :3], want, atol=1e-5)


def _overlay_look(stat: Volume) -> dict:
    return dict(colormap="hot", threshold=3.0, window=(-7.0, 12.0), opacity=0.6)


def test_overlay_on_its_own_grid_equals_the_overlay_resampled_by_scipy(shared_data):
    """spmMotor (2 mm, x flipped) over spm152 (0.74 mm): rendering it in place equals rendering
    it after SciPy resamples it onto spm152's grid (trilinear, through the two world
    placements), within the difference of one more interpolation."""
    from scipy.ndimage import map_coordinates

    base = voxray.load(data_file(shared_data, "spm152.nii.gz"))
    stat = voxray.load(data_file(shared_data, "spmMotor.nii.gz"))
    # The base grid, coarsened to keep the test short (every 2nd voxel).
    b = Volume(np.ascontiguousarray(base.data[::2, ::2, ::2]), spacing=tuple(2 * s for s in base.spacing),
               origin=base.origin, direction=base.direction)
    zz, yy, xx = np.meshgrid(*(np.arange(s) for s in b.shape), indexing="ij")
    idx = np.stack([xx, yy, zz], -1).reshape(-1, 3).astype(np.float64)
    world = idx @ b.affine[:3, :3].T + np.asarray(b.origin)
    ijk = (world - np.asarray(stat.origin)) @ np.linalg.inv(stat.affine[:3, :3]).T  # (x, y, z) of the overlay
    inside = np.all((ijk >= -0.5) & (ijk <= np.array(stat.shape[::-1]) - 0.5), axis=1)
    vals = map_coordinates(stat.data.astype(np.float64), ijk[:, ::-1].T, order=1, mode="nearest")
    vals = np.where(inside, vals, 0.0).reshape(b.shape).astype(np.float32)
    resampled = Volume(vals, spacing=b.spacing, origin=b.origin, direction=b.direction)
    grey = TransferFunction([(0, 0, 0, 0, 0), (40, 0, 0, 0, 0), (255, 1, 1, 1, 0.05)])
    cam = Camera.anatomical("left")
    kw = dict(size=128, background=None, step=0.5 * min(b.spacing))
    a = render_layers([Layer(b, transfer_function=grey), Layer(stat, **_overlay_look(stat))], cam, **kw).values
    r = render_layers([Layer(b, transfer_function=grey), Layer(resampled, **_overlay_look(stat))], cam, **kw).values
    base_only = render_layers([Layer(b, transfer_function=grey)], cam, **kw).values
    coloured = np.abs(a - base_only).max(axis=-1) > 0.05
    assert coloured.sum() > 100  # the map shows
    diff = np.abs(a - r)
    # (Ignoring the overlay's flipped x axis gives 0.017, 0.006 and 0.3.)
    assert np.median(diff[coloured]) < 0.005
    assert np.mean(diff) < 0.002
    assert np.percentile(diff, 99.5) < 0.05


def test_overlay_grid_shifted_by_whole_voxels_equals_the_same_map_on_the_base_grid():
    """An overlay stored as a crop of the base grid (origin moved by whole voxels) renders
    exactly as the same values on the base grid, zero outside the crop."""
    rng = np.random.default_rng(1)
    base = voxray.phantoms.shepp_logan(48)
    full = np.zeros(base.shape, np.float32)
    blob = np.zeros((20, 22, 18), np.float32)
    blob[3:-3, 3:-3, 3:-3] = rng.uniform(0, 10, (14, 16, 12))
    full[10:30, 12:34, 15:33] = blob
    spacing = (1.2, 0.8, 1.0)
    b = Volume(base.data, spacing=spacing, origin=(3.0, -2.0, 1.0))
    crop = Volume(blob, spacing=spacing, origin=tuple(np.asarray(b.index_to_world(np.array([15, 12, 10]))).tolist()))
    on_base = Volume(full, spacing=spacing, origin=b.origin)
    look = dict(colormap="hot", threshold=2.0, window=(0.0, 10.0))
    grey = TransferFunction([(0, 0, 0, 0, 0), (1, 1, 1, 1, 0.1)])
    for view in (Camera(azimuth=30, elevation=20), Camera(azimuth=90)):
        one = render_layers([Layer(b, transfer_function=grey), Layer(crop, **look)], view, size=64, background=None)
        two = render_layers([Layer(b, transfer_function=grey), Layer(on_base, **look)], view, size=64,
                            background=None)
        # (The overlay's positions are carried along the ray in float32: 1e-4 of rounding.)
        np.testing.assert_allclose(one.values, two.values, atol=1e-4)


def test_additive_channels_are_the_sum_of_the_single_channel_renders():
    ball = voxray.phantoms.ball(40)
    shepp = voxray.phantoms.shepp_logan(40)
    a, b = Layer(ball, colormap="green"), Layer(shepp, colormap="magenta", window=(0.0, 1.0))
    cam = Camera(azimuth=25, elevation=15)
    kw = dict(size=48, background=None)
    both = render_layers([a, b], cam, blend="additive", **kw).values
    one, two = (render_layers([x], cam, blend="additive", **kw).values for x in (a, b))
    np.testing.assert_allclose(both[..., :3], one[..., :3] + two[..., :3], atol=1e-5)
    np.testing.assert_allclose(1 - both[..., 3], (1 - one[..., 3]) * (1 - two[..., 3]), atol=1e-5)
    assert (both[..., 1] > 0).any() and (both[..., 0] > 0).any()


def test_max_blend_is_each_channels_mip_coloured():
    """Per channel: voxray's MIP (the projection mode, tested against numpy elsewhere) coloured
    by its transfer function (numpy's interpolation of the points), premultiplied, summed."""
    ball = voxray.phantoms.ball(40)
    shepp = voxray.phantoms.shepp_logan(40)
    layers = [Layer(ball, colormap="green", ramp=False, opacity=0.8),
              Layer(shepp, colormap="magenta", window=(0.0, 1.0))]
    cam = Camera(azimuth=40, elevation=-10)
    img = render_layers(layers, cam, blend="max", size=48, background=None).values
    want = np.zeros(img.shape[:2] + (3,))
    keep = np.ones(img.shape[:2])
    for ly in layers:
        mip = voxray.render(ly.volume, "mip", camera=cam, size=48)
        pts = np.array(ly.transfer()[0].points)
        c = np.stack([np.interp(mip.values, pts[:, 0], pts[:, k]) for k in range(1, 5)], -1)
        c[~mip.hit] = 0
        want += c[..., :3] * c[..., 3:]
        keep *= 1 - c[..., 3]
    np.testing.assert_allclose(img[..., :3], want, atol=2e-3)
    np.testing.assert_allclose(img[..., 3], 1 - keep, atol=2e-3)


def test_layers_are_deterministic_across_thread_counts():
    lab = Volume(_labelled_phantom(32))
    base = voxray.phantoms.shepp_logan(32)
    layers = [Layer(base, colormap="gray", opacity=0.2), Layer(lab, labels="default")]
    cam = Camera(azimuth=33, elevation=21)
    one = render_layers(layers, cam, size=40, threads=1, background=None).values
    two = render_layers(layers, cam, size=40, threads=2, background=None).values
    np.testing.assert_array_equal(one, two)


@pytest.mark.parametrize("blend", ["over", "additive", "max"])
def test_layers_vector_kernels_give_the_scalar_picture(blend):
    """Runs of samples taken eight at a time through the AVX2 kernels give, bit for bit, the
    picture of samples taken one by one (the portable kernels), for every voxel type, a layer
    on its own tilted grid, NaN voxels and rays grazing the box's faces."""
    from conftest import needs_cpu
    from voxray import Execution

    needs_cpu("avx2")
    shepp = voxray.phantoms.shepp_logan(40).data
    tilt = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    holed = shepp.copy()
    holed[18:22, 10:30, 15:25] = np.nan
    small = Volume(np.ascontiguousarray(shepp[8:30, 10:34, 6:36]), spacing=(1.3, 0.9, 1.1), origin=(9.0, 12.0, 7.0),
                   direction=tilt)
    points = [(0, 0, 0, 0, 0), (0.15, 0, 0, 0, 0), (0.5, 1, 0.6, 0.3, 0.2), (1, 1, 1, 1, 0.4)]
    for dtype, scale in (("uint8", 250), ("uint16", 60000), ("int16", 30000), ("float32", 1.0)):
        base = Volume((shepp * scale).astype(dtype))
        tf = TransferFunction([(v * scale, *rgba) for v, *rgba in points])
        layers = [Layer(base, transfer_function=tf),
                  Layer(small, colormap="hot", threshold=(-1.0, 0.3), window=(0.0, 1.0)),
                  Layer(Volume(holed), colormap="green", window=(0.2, 1.0), opacity=0.3)]
        for cam in (Camera(azimuth=30, elevation=20), Camera(), Camera(azimuth=90, elevation=45)):
            kw = dict(blend=blend, size=40, background=None)
            vector = render_layers(layers, cam, execution=Execution(kernels="auto"), **kw).values
            scalar = render_layers(layers, cam, execution=Execution(kernels="portable"), **kw).values
            assert vector[..., 3].max() > 0.3
            np.testing.assert_array_equal(vector, scalar, err_msg=f"{dtype} {cam}")


def test_bad_layers_give_one_line_each(tmp_path):
    ball = voxray.phantoms.ball(16)
    far = Volume(ball.data, origin=(1000.0, 0.0, 0.0))
    with pytest.raises(voxray.ParameterError, match="does not overlap"):
        render_layers([ball, far], size=16)
    with pytest.raises(voxray.ParameterError, match="whole numbers"):
        render_layers([Layer(Volume(np.full((4, 4, 4), 0.5, np.float32)), labels="default")], size=8)
    with pytest.raises(voxray.ParameterError, match="blend"):
        render_layers([ball], blend="screen", size=8)
    with pytest.raises(voxray.ParameterError, match="colormap"):
        Layer(ball, colormap="rainbow")
    with pytest.raises(voxray.ParameterError, match="at most 8"):
        render_layers([ball] * 9, size=8)
    with pytest.raises(voxray.ParameterError, match="visible"):
        render_layers([Layer(ball, visible=False)], size=8)
    lab = Volume(np.array([[[0, 1], [1, 9]]] * 2, np.uint8))
    table = default_label_table([0, 1, 5])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        img = render_layers([Layer(lab, labels=table)], size=8, background=None)
    assert any("lacks" in str(w.message) for w in caught)
    assert img.values[..., 3].max() > 0  # label 9, above the table: the default colours


def test_cli_overlay_and_labels_render_in_one_pass(tmp_path):
    lab = _labelled_phantom(24)
    import nibabel as nib

    nib.save(nib.Nifti1Image(lab, np.eye(4)), tmp_path / "seg.nii.gz")
    stat = np.zeros((24, 24, 24), np.float32)
    stat[8:16, 8:16, 8:16] = 5
    nib.save(nib.Nifti1Image(stat, np.eye(4)), tmp_path / "stat.nii.gz")
    out = tmp_path / "fused.png"
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--labels", str(tmp_path / "seg.nii.gz"),
                "--overlay", str(tmp_path / "stat.nii.gz"), "--overlay-threshold", "2", "--size", "32",
                "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "3 layers" in r.stdout and out.exists()
    r = run_cli("render", "sample:ball", "--labels", str(tmp_path / "seg.nii.gz"), "-o", str(out))
    assert r.returncode == 2 and "--mode dvr" in r.stderr
    # Brick by brick, the same picture (rays not stopping early, as bricks cannot).
    flags = ["render", "sample:ball", "--mode", "dvr", "--labels", str(tmp_path / "seg.nii.gz"), "--overlay",
             str(tmp_path / "stat.nii.gz"), "--overlay-threshold", "2", "--size", "32", "--early-stop", "1",
             "--background", "none"]
    r = run_cli(*flags, "-o", str(tmp_path / "one.npy"))
    assert r.returncode == 0, r.stderr
    r = run_cli(*flags, "--bricked", "--brick", "9", "-o", str(tmp_path / "bricked.npy"))
    assert r.returncode == 0, r.stderr
    one, bricked = np.load(tmp_path / "one.npy"), np.load(tmp_path / "bricked.npy")
    assert one[..., 3].max() > 0.3 and np.abs(one - bricked).max() < 1e-5


def test_overlay_on_a_slice_equals_scipys_samples_blended_over_the_base(shared_data):
    """An axial slice of spm152 with spmMotor over it: each pixel's overlay value is SciPy's
    trilinear sample of the overlay at that pixel's world point, coloured by the layer's
    function (numpy's interpolation) and blended over the base grey by its opacity."""
    from scipy.ndimage import map_coordinates

    from voxray.layers import slice_layers

    base = voxray.load(data_file(shared_data, "spm152.nii.gz"))
    stat = voxray.load(data_file(shared_data, "spmMotor.nii.gz"))
    over = Layer(stat, colormap="hot", threshold=2.5, window=(-7.0, 12.0), opacity=0.8)
    window = (0.0, 200.0)
    rgb = slice_layers([Layer(base, window=window), over], axis="z", index=150)
    s = voxray.slice(base, axis="z", index=150)
    h, w = s.values.shape
    rows, cols = np.mgrid[:h, :w]
    world = (s.centre + ((cols + 0.5 - w / 2) * s.pixel_size[0])[..., None] * s.right
             - ((rows + 0.5 - h / 2) * s.pixel_size[1])[..., None] * s.up)
    ijk = (world.reshape(-1, 3) - np.asarray(stat.origin)) @ np.linalg.inv(stat.affine[:3, :3]).T
    inside = np.all((ijk >= -0.5) & (ijk <= np.array(stat.shape[::-1]) - 0.5), axis=1).reshape(h, w)
    vals = map_coordinates(stat.data.astype(np.float64), ijk[:, ::-1].T, order=1, mode="nearest").reshape(h, w)
    pts = np.asarray(over.transfer()[0].points)
    col = np.stack([np.interp(vals, pts[:, 0], pts[:, k]) for k in (1, 2, 3)], -1)
    alpha = np.where(inside, np.interp(vals, pts[:, 0], pts[:, 4]), 0.0)
    grey = np.clip(np.round((s.values - window[0]) / (window[1] - window[0]) * 255) / 255, 0, 1)
    want = grey[..., None] * (1 - alpha[..., None]) + col * alpha[..., None]
    assert (alpha > 0.1).sum() > 200  # the map shows on this slice
    np.testing.assert_allclose(rgb, want, atol=2e-3)


def test_labels_on_a_slice_are_fills_with_outlines_where_the_label_changes():
    from voxray.layers import slice_layers

    lab = _labelled_phantom()
    table = default_label_table([0, 1, 2, 3])
    grey = Volume(np.zeros(lab.shape, np.float32))
    rgb = slice_layers([Layer(grey, window=(0.0, 1.0)), Layer(Volume(lab), labels=table)], axis="z", index=20,
                       label_fill=0.4)
    sl = lab[20]
    edge = np.zeros(sl.shape, bool)
    for axis in (0, 1):
        d = np.diff(sl, axis=axis) != 0
        if axis == 0:
            edge[1:] |= d
            edge[:-1] |= d
        else:
            edge[:, 1:] |= d
            edge[:, :-1] |= d
    for v in (1, 2):
        c = np.asarray(table[v].color)
        np.testing.assert_allclose(rgb[(sl == v) & edge], np.broadcast_to(c, rgb[(sl == v) & edge].shape), atol=1e-6)
        inner = (sl == v) & ~edge
        assert inner.sum() > 20
        np.testing.assert_allclose(rgb[inner], np.broadcast_to(0.4 * c, rgb[inner].shape), atol=1e-6)
    assert (rgb[sl == 0] == 0).all()


def test_a_scene_with_layers_renders_them_and_survives_a_moved_folder(tmp_path):
    import shutil

    import nibabel as nib

    from voxray.scene import Scene, load_scene

    folder = tmp_path / "study"
    folder.mkdir()
    lab = _labelled_phantom(24)
    nib.save(nib.Nifti1Image(lab, np.eye(4)), folder / "seg.nii.gz")
    base = voxray.phantoms.shepp_logan(24)
    nib.save(nib.Nifti1Image(np.ascontiguousarray(base.data.T), np.eye(4)), folder / "base.nii.gz")
    scene = Scene(volume=str(folder / "base.nii.gz"), mode="dvr", size=(32, 32), background=None,
                  transfer_function={"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.05]]},
                  layers=[{"volume": str(folder / "seg.nii.gz"), "labels": "default", "opacity": 0.7}])
    scene.save(folder / "fused.json")
    shutil.move(str(folder), str(tmp_path / "moved"))
    again = load_scene(tmp_path / "moved" / "fused.json")
    assert again.layers[0]["volume"] == str(tmp_path / "moved" / "seg.nii.gz")
    img = again.render()
    want = render_layers([Layer(voxray.load(tmp_path / "moved" / "base.nii.gz"),
                                transfer_function=TransferFunction([(0, 0, 0, 0, 0), (1, 1, 1, 1, 0.05)])),
                          Layer(voxray.load(tmp_path / "moved" / "seg.nii.gz"), labels="default", opacity=0.7)],
                         size=32, background=None)
    np.testing.assert_array_equal(img.values, want.values)
    with pytest.raises(voxray.ParameterError, match="layers\\[0\\].colour"):
        Scene.from_dict({"volume": "sample:ball", "mode": "dvr", "layers": [{"volume": "sample:ball", "colour": 1}]})
    with pytest.raises(voxray.ParameterError, match="drawn in dvr"):
        Scene.from_dict({"volume": "sample:ball", "layers": [{"volume": "sample:ball"}]})


def test_label_surfaces_are_lit_by_the_smoothed_boundary_of_a_ball():
    """A labelled ball of radius 14 voxels as a surface under a headlight, diffuse light only:
    each pixel's shade gives the angle of its normal to the view, which follows the analytic
    sphere's (voxel-face normals would be off by tens of degrees over most of the disc, the
    terraces of the voxelised ball remain within a few). The silhouette is the ball's."""
    n, radius = 48, 14.0
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float64)
    c = (n - 1) / 2
    lab = ((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2 <= radius ** 2).astype(np.uint8)
    table = default_label_table([0, 1])
    colour = np.asarray(table[1].color)
    img = render_layers([Layer(Volume(lab), labels=table, surface=True)], Camera(view_width=n), size=n,
                        background=None, lighting=(0.0, 1.0, 0.0, 40.0)).values
    rows, cols = np.mgrid[:n, :n]
    r = np.hypot(rows - c, cols - c)
    inner = r < 0.8 * radius
    got = np.degrees(np.arccos(np.clip(img[..., 2] / colour[2], 0, 1)))[inner]
    want = np.degrees(np.arcsin(np.clip(r / radius, 0, 1)))[inner]
    err = np.abs(got - want)
    assert np.median(err) < 5 and np.percentile(err, 95) < 12, (np.median(err), np.percentile(err, 95))
    hit = img[..., 3] > 0.5
    assert hit[r < radius - 1].all() and not hit[r > radius + 1].any()


@pytest.mark.parametrize("blend", ["over", "additive"])
def test_skipping_clear_blocks_and_space_outside_a_layer_changes_no_pixel(blend):
    """Jumping over the samples where no layer adds anything (outside a layer's box, or in
    blocks its function leaves clear) gives the image of reading every sample."""
    lab = Volume(_labelled_phantom(40), spacing=(1.0, 1.0, 1.0), origin=(4.0, -3.0, 2.0))
    shepp = voxray.phantoms.shepp_logan(48)
    tilt = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    small = Volume(np.ascontiguousarray(shepp.data[10:30, 12:36, 8:40]), spacing=(1.3, 0.9, 1.1),
                   origin=(12.0, 15.0, 9.0), direction=tilt)
    layers = [Layer(shepp, transfer_function=TransferFunction([(0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0),
                                                               (1, 1, 1, 1, 0.3)])),
              Layer(small, colormap="hot", threshold=(-1.0, 0.5), window=(0.0, 1.0))]
    if blend == "over":
        layers.append(Layer(lab, labels="default", surface=True))
    for cam in (Camera(azimuth=30, elevation=20), Camera(azimuth=90), Camera(elevation=-90)):
        on = render_layers(layers, cam, blend=blend, size=48, background=None).values
        off = render_layers(layers, cam, blend=blend, size=48, background=None, skipping=False).values
        np.testing.assert_array_equal(on, off)
        assert on[..., 3].max() > 0.3


def _colour_box(n: int = 16):
    """Red left of the middle, blue right of it (uint8 components), and a uniform opacity."""
    r, g, b = (np.zeros((n, n, n), np.uint8) for _ in range(3))
    r[:, :, : n // 2] = 255
    b[:, :, n // 2:] = 255
    return r, g, b, np.full((n, n, n), 51, np.uint8)


def test_a_colour_volume_shows_its_voxels_colours_through_a_uniform_medium():
    """An RGBA colour volume (blend ``color``): each half shows its voxels' colour exactly
    (premultiplied colour over opacity), and a ray through the whole box has the opacity of a
    uniform medium, ``1 - (1 - a)^(L / reference_step)``, with ``a = 51 / 255 * 0.25`` per
    voxel and ``L`` the 16 voxels the ray crosses."""
    from voxray.layers import color_layers

    comps = [Volume(c) for c in _colour_box()]
    img = render_layers(color_layers(comps, opacity=0.25), Camera(), blend="color", size=64, step=0.25,
                        background=None)
    rgba = img.values.astype(np.float64)
    want = 1 - (1 - 51 / 255 * 0.25) ** 16
    for col, colour in ((20, (1, 0, 0)), (44, (0, 0, 1))):  # x grows to the right
        px = rgba[32, col]
        assert px[3] == pytest.approx(want, abs=1e-4), col
        np.testing.assert_allclose(px[:3] / px[3], colour, atol=1e-5)
    # Without an opacity component, opacity follows brightness: the black component is clear.
    dark = [Volume(np.zeros((16, 16, 16), np.uint8))] * 3
    assert render_layers(color_layers(dark), blend="color", size=16, background=None).values.max() == 0
    with pytest.raises(voxray.ParameterError, match="the color blend takes 3 visible layers"):
        render_layers(comps[:2], blend="color", size=16)
    with pytest.raises(voxray.ParameterError, match="differ in shape"):
        color_layers(comps[:2] + [Volume(np.zeros((4, 4, 4), np.uint8))])


def test_a_colour_scene_shows_its_components_colours(tmp_path):
    """A scene of blend ``color`` (its volume and two layers the red, green and blue
    components): each half of the box shows its voxels' colour, as the CLI's RGBA render does."""
    import nibabel as nib

    from voxray.scene import Scene

    r, g, b, _ = _colour_box()
    for name, c in zip("rgb", (r, g, b)):
        nib.save(nib.Nifti1Image(np.transpose(c, (2, 1, 0)), np.eye(4)), tmp_path / f"{name}.nii.gz")
    scene = Scene.from_dict({"volume": str(tmp_path / "r.nii.gz"), "mode": "dvr", "blend": "color",
                             "background": None, "layers": [{"volume": str(tmp_path / "g.nii.gz")},
                                                            {"volume": str(tmp_path / "b.nii.gz")}]})
    rgba = scene.render(size=64).values.astype(np.float64)
    for col, colour in ((20, (1, 0, 0)), (44, (0, 0, 1))):
        px = rgba[32, col]
        assert px[3] > 0.5, col
        np.testing.assert_allclose(px[:3] / px[3], colour, atol=1e-5)


def test_cli_renders_an_rgba_nifti_as_a_colour_volume(tmp_path):
    """``render --channels all --blend color`` on an RGBA NIfTI (nibabel's RGBA32 type): the
    colours of the two halves, and a one-line error for a file of the wrong channel count."""
    nib = pytest.importorskip("nibabel")
    r, g, b, a = _colour_box()
    rgba = np.zeros(r.shape[::-1], dtype=[("R", "u1"), ("G", "u1"), ("B", "u1"), ("A", "u1")])
    for name, c in zip("RGBA", (r, g, b, a)):
        rgba[name] = np.transpose(c, (2, 1, 0))
    path = tmp_path / "rgba.nii.gz"
    nib.save(nib.Nifti1Image(rgba, np.eye(4)), path)
    out = tmp_path / "colour.npy"
    r_ = run_cli("render", str(path), "--mode", "dvr", "--channels", "all", "--blend", "color", "--size", "32",
                 "--background", "none", "-o", str(out))
    assert r_.returncode == 0, r_.stderr
    img = np.load(out)
    left, right = img[16, 8], img[16, 24]
    assert left[0] > 0 and left[1] == left[2] == 0
    assert right[2] > 0 and right[0] == right[1] == 0
    r_ = run_cli("render", str(path), "--mode", "dvr", "--channels", "0,1", "--blend", "color", "-o", str(out))
    assert r_.returncode == 2 and "--blend color: a colour volume has 3 channels" in r_.stderr
