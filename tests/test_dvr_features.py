"""DVR features through Python and the CLI: presets, colormaps, 2D and gradient-modulated
transfer functions, pre-integration, clipping, background, compositing, the box overlay."""

from __future__ import annotations

import json

import numpy as np
import pytest

import voxray
import voxray.colormaps
from voxray import Camera, TransferFunction, TransferFunction2D, Volume

from conftest import data_file
from test_errors import run_cli


@pytest.fixture(scope="module")
def engine(request):
    shared = request.getfixturevalue("shared_data")
    return voxray.load(data_file(shared, "engine.nii.gz"))


def psnr(a, ref):
    mse = float(np.mean((np.asarray(a, np.float64) - ref) ** 2))
    return 10 * np.log10(1.0 / mse) if mse > 0 else np.inf


# --- transfer functions -------------------------------------------------------------------


def test_transfer_functions_round_trip_through_json(tmp_path):
    one = TransferFunction([(0, 0, 0, 0, 0), (100, 1, 0.5, 0.2, 0.4)], gradient_opacity=[(0, 0), (10, 1)])
    two = TransferFunction2D([
        {"value": [50, 200], "gradient": [5, None], "color": [1, 1, 1], "opacity": 0.6},
        {"value": [10, 60], "gradient": [0, 4], "color": [0.2, 0.4, 1], "opacity": 0.1},
    ])
    for tf in (one, two):
        path = tf.save(tmp_path / "tf.json")
        json.loads(path.read_text())  # plain JSON
        assert voxray.load_transfer_function(path) == tf


@pytest.mark.parametrize(
    "content, problem",
    [
        ('{"points": [[10, 0, 0, 0, 0], [5, 1, 1, 1, 1]]}', r"values must increase \(point 1 at 5 after 10\)"),
        ('{"points": [[0, 0, 0, 0, 0], [5, 1, 1.2, 1, 1]]}', "green of point 1: 1.2 is outside 0..1"),
        ('{"points": [[0, 0, 0, 0, -0.1]]}', "opacity of point 0: -0.1 is outside 0..1"),
        ('{"colors": []}', "missing key 'points'"),
        ('{"points": [[0, 1, 1, 1]]}', "point 0 has 4 numbers, not 5"),
        ('{"regions": [{"value": [0, 1], "color": [1, 1, 1], "opacity": 1}]}', "region 0 is missing key 'gradient'"),
        ('{"regions": [{"value": [5, 1], "gradient": [0, 1], "color": [1, 1, 1], "opacity": 1}]}',
         "value range .* must be finite and increasing"),
        ('{"points": [[0, 0, 0, 0, 0]], "gradient_opacity": [[0, 3]]}', "gradient_opacity factor of point 0: 3"),
        ("{not json", "not JSON"),
    ],
)
def test_a_malformed_transfer_function_file_gets_one_line_naming_the_problem(tmp_path, content, problem):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(voxray.ReadError, match=problem) as e:
        voxray.load_transfer_function(path)
    assert "bad.json" in str(e.value) and "\n" not in str(e.value)
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--tf", str(path), "--size", "8", "-o", str(tmp_path / "x.png"))
    assert r.returncode != 0 and "bad.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("name", voxray.transfer.PRESETS)
def test_every_preset_renders_something(name):
    # A CT-like phantom in Hounsfield units: air around, soft tissue, a bone shell, a vessel.
    z, y, x = np.mgrid[:40, :40, :40] - 19.5
    r = np.sqrt(x**2 + y**2 + z**2)
    hu = np.where(r < 18, 40.0, -1000.0)
    hu = np.where((r > 14) & (r < 17), 900.0, hu)
    hu = np.where(np.hypot(x, y) < 3, 300.0, hu)
    vol = Volume(hu.astype(np.int16))
    img = voxray.render(vol, "dvr", transfer_function=name, size=32, shade=True)
    assert img.values[..., 3].max() > 0.05
    assert np.all(img.values[..., :3] <= img.values[..., 3:4] + 1e-6)  # premultiplied


def test_colormaps_match_matplotlib_with_window_and_level():
    from matplotlib import colormaps

    values = np.linspace(-50, 150, 4000).reshape(40, 100)
    for name in voxray.colormaps.COLORMAPS:
        ours = voxray.colormaps.apply_colormap(values, name, window=100, level=50)
        # matplotlib's own mapping: normalise the window onto [0, 1], 256 entries.
        norm = np.clip((values - 0.0) / 100.0, 0, 1)
        theirs = colormaps[name].resampled(256)(np.floor(norm * 255 + 0.5).astype(int))[..., :3]
        assert np.abs(ours.astype(int) - np.floor(theirs * 255 + 0.5)).max() <= 1, name
    with pytest.raises(voxray.ParameterError, match="colormap"):
        voxray.colormaps.apply_colormap(values, "jet")


def test_a_projection_png_through_a_colormap(tmp_path):
    from PIL import Image as PILImage

    r = run_cli("render", "sample:ball", "--mode", "xray", "--colormap", "inferno", "--window", "40", "--level", "20",
                "--size", "32", "-o", str(tmp_path / "x.png"))
    assert r.returncode == 0, r.stderr
    img = np.asarray(PILImage.open(tmp_path / "x.png"))
    table = voxray.colormaps.colormap_table("inferno")
    assert img.shape == (32, 32, 3)
    assert (img[0, 0] == table[0]).all() and (img[16, 16] == table[255]).all()


def test_a_slice_png_through_a_colormap(tmp_path):
    from PIL import Image as PILImage

    r = run_cli("slice", "sample:ball", "--axis", "z", "--index", "32", "--colormap", "viridis", "--window", "1",
                "--level", "0.5", "-o", str(tmp_path / "s.png"))
    assert r.returncode == 0, r.stderr
    img = np.asarray(PILImage.open(tmp_path / "s.png"))
    table = voxray.colormaps.colormap_table("viridis")
    assert img.shape == (64, 64, 3)
    assert (img[0, 0] == table[0]).all() and (img[32, 32] == table[255]).all()


# --- clipping -----------------------------------------------------------------------------


def test_a_clip_plane_through_the_ball_centre_removes_half_its_disk():
    r = 20.0
    ball = voxray.phantoms.ball(64, r)
    c = tuple(float(v) for v in ball.center)
    cam = Camera(view_width=64.0)
    kept = voxray.render(ball, "mip", camera=cam, size=128, clip_planes=[(c, (0, 1, 0))])
    whole = voxray.render(ball, "mip", camera=cam, size=128)
    pixel = 0.5
    want = np.pi * r**2 / 2 / pixel**2
    n = int((kept.values > 0.5).sum())
    assert abs(n - want) / want < 0.01, (n, want)
    assert int((whole.values > 0.5).sum()) == pytest.approx(2 * want, rel=0.01)
    # The kept half is +y: rows below the centre (up is -y).
    rows = np.nonzero((kept.values > 0.5).any(axis=1))[0]
    assert rows.min() >= 63
    # Every mode, DVR and iso included, keeps the same side.
    for mode in ("xray", "average", "dvr", "iso"):
        img = voxray.render(ball, mode, camera=cam, size=128, clip_planes=[(c, (0, 1, 0))], iso_level=0.5)
        v = img.values if img.values.ndim == 2 else img.values[..., 3]
        assert not v[:62].any() and v[66:].any(), mode


def test_crop_box_in_world_units_and_its_errors(tmp_path):
    vol = Volume(np.ones((10, 10, 10), np.float32), spacing=(2.0, 1.0, 1.0), origin=(0.0, 0.0, 100.0))
    # World z runs 99 .. 119 (centres 100 .. 118); crop z to 104 .. 110: chords of 6.
    img = voxray.render(vol, "xray", size=8, crop=(-1e3, 1e3, -1e3, 1e3, 104, 110), step=0.1)
    assert np.allclose(img.values[img.hit], 6.0, atol=1e-4)
    with pytest.raises(voxray.ParameterError, match="`crop`: each minimum"):
        voxray.render(vol, "xray", size=8, crop=(1, 0, 0, 1, 0, 1))
    with pytest.raises(voxray.ParameterError, match="`clip_planes`: a normal must not be zero"):
        voxray.render(vol, "mip", size=8, clip_planes=[((0, 0, 0), (0, 0, 0))])
    with pytest.raises(voxray.ParameterError, match="at most 6"):
        voxray.render(vol, "mip", size=8, clip_planes=[((0, 0, 0), (1, 0, 0))] * 7)
    r = run_cli("render", "sample:ball", "--crop", "0,1,2", "-o", str(tmp_path / "c.png"))
    assert r.returncode == 2 and "--crop must be 6" in r.stderr
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--clip-plane", "32,32,32,0,0,1", "--crop", "0,64,0,64,0,40",
                "--size", "16", "-o", str(tmp_path / "c.png"))
    assert r.returncode == 0, r.stderr


# --- pre-integration, step and accelerations on real data ---------------------------------


def test_preintegration_on_the_engine_is_closer_to_the_fine_reference(engine):
    # A sharp transfer function: a band 10 values wide.
    tf = TransferFunction([(0, 0, 0, 0, 0), (150, 0, 0, 0, 0), (155, 1, 0.8, 0.5, 0.6), (160, 0, 0, 0, 0),
                           (255, 0, 0, 0, 0)])
    cam = Camera(azimuth=30, elevation=25)
    kw = dict(camera=cam, size=96, transfer_function=tf, early_stop=1.0)
    ref = voxray.render(engine, "dvr", step=0.5 / 16, **kw).values
    plain = voxray.render(engine, "dvr", **kw).values
    pre = voxray.render(engine, "dvr", preintegrate=True, **kw).values
    p_plain, p_pre = psnr(plain, ref), psnr(pre, ref)
    assert p_pre > p_plain + 1.0, (p_pre, p_plain)


def test_halving_the_step_on_the_engine_changes_shaded_dvr_by_under_one_level(engine):
    tf = TransferFunction([(60, 0, 0, 0, 0), (100, 0.9, 0.6, 0.3, 0.05), (255, 1, 1, 1, 0.5)])
    kw = dict(camera=Camera(azimuth=30, elevation=20), size=128, transfer_function=tf, shade=True)
    a = voxray.render(engine, "dvr", step=0.5, **kw).values
    b = voxray.render(engine, "dvr", step=0.25, **kw).values
    rms = float(np.sqrt(np.mean((a - b) ** 2)))
    assert rms < 1 / 255, rms


def test_early_termination_and_skipping_on_the_engine(engine):
    tf = voxray.transfer.preset("grey", (0, 255))
    tf = TransferFunction([(p[0], *p[1:4], min(1.0, p[4] * 10)) for p in tf.points])
    kw = dict(camera=Camera(azimuth=-40, elevation=30), size=96, transfer_function=tf, shade=True)
    # What a stopped ray leaves out is at most the light it still lets through, 1 - early_stop:
    # 0.01 at the default 0.99, 1/255 at 1 - 1/255.
    off = voxray.render(engine, "dvr", early_stop=1.0, **kw).values
    default = voxray.render(engine, "dvr", **kw).values
    assert 0 < np.abs(default - off).max() <= 0.01 + 1e-6
    fine = voxray.render(engine, "dvr", early_stop=1 - 1 / 255, **kw).values
    assert np.abs(fine - off).max() <= 1 / 255
    on = default
    plain = voxray.render(engine, "dvr", skipping=False, **kw).values
    assert np.abs(on - plain).max() <= 1e-5
    pre_on = voxray.render(engine, "dvr", preintegrate=True, **kw).values
    pre_off = voxray.render(engine, "dvr", preintegrate=True, skipping=False, **kw).values
    assert np.abs(pre_on - pre_off).max() <= 1e-5


def test_2d_transfer_function_picks_the_boundaries_of_the_engine(engine):
    # Value inside the metal, but only where the gradient is steep: the surfaces, not the bulk.
    tf = TransferFunction2D([{"value": [100, 255], "gradient": [40, None], "color": [1, 1, 1], "opacity": 0.5}])
    bulk = TransferFunction([(99, 1, 1, 1, 0), (100, 1, 1, 1, 0.5), (255, 1, 1, 1, 0.5)])
    kw = dict(camera=Camera(azimuth=30, elevation=20), size=96, early_stop=1.0)
    edges = voxray.render(engine, "dvr", transfer_function=tf, **kw).values[..., 3]
    solid = voxray.render(engine, "dvr", transfer_function=bulk, **kw).values[..., 3]
    hit = solid > 0.05
    assert edges[hit].mean() < 0.8 * solid[hit].mean()  # the bulk is let through
    assert (edges > 0.3).sum() > 0.2 * hit.sum()  # but the boundaries show
    off = voxray.render(engine, "dvr", transfer_function=tf, skipping=False, **kw).values[..., 3]
    assert np.abs(edges - off).max() <= 1e-5


# --- lighting, background, compositing ----------------------------------------------------


def test_light_direction_brightens_the_side_it_comes_from():
    ball = voxray.phantoms.ball(48)
    left = voxray.render(ball, "iso", size=64, iso_level=0.5, light=(-1, 0, -0.2)).values[..., 0]
    right = voxray.render(ball, "iso", size=64, iso_level=0.5, light=(1, 0, -0.2)).values[..., 0]
    assert left[32, 12] > right[32, 12] + 0.3 and right[32, 52] > left[32, 52] + 0.3
    with pytest.raises(voxray.ParameterError, match="`light`"):
        voxray.render(ball, "iso", size=8, light=(0, 0))


def test_background_colour_and_transparent_png(tmp_path):
    from PIL import Image as PILImage

    ball = voxray.phantoms.ball(32)
    img = voxray.render(ball, "iso", size=32, iso_level=0.5, background=(0.0, 0.5, 1.0))
    rgb = img.to_uint8()
    assert rgb[0, 0].tolist() == [0, 128, 255] and img.values[0, 0].tolist() == [0, 0, 0, 0]
    clear = voxray.render(ball, "iso", size=32, iso_level=0.5, background=None)
    clear.save(tmp_path / "c.png")
    png = np.asarray(PILImage.open(tmp_path / "c.png"))
    assert png.shape == (32, 32, 4) and png[0, 0, 3] == 0 and png[16, 16, 3] == 255
    r = run_cli("render", "sample:ball", "--mode", "iso", "--background", "none", "--size", "16", "-o",
                str(tmp_path / "d.png"))
    assert r.returncode == 0 and np.asarray(PILImage.open(tmp_path / "d.png")).shape == (16, 16, 4)
    with pytest.raises(voxray.ParameterError, match="`background`"):
        voxray.render(ball, "iso", size=8, background=(2, 0, 0))


def test_a_mesh_inside_semi_transparent_volume_composites_by_depth():
    # A fog ball around a smaller opaque surface: the surface shows, dimmed by the fog in front.
    z, y, x = np.mgrid[:48, :48, :48] - 23.5
    r = np.sqrt(x**2 + y**2 + z**2)
    vol = Volume(np.where(r < 22, 1.0, 0.0).astype(np.float32))
    core = voxray.isosurface(Volume((10 - r).astype(np.float32)), 0.0)
    fog = TransferFunction([(0, 0, 0, 1, 0), (0.5, 0, 0, 1, 0), (1, 0, 0, 1, 0.02)])
    only_fog = voxray.render(vol, "dvr", size=64, transfer_function=fog, early_stop=1.0).values
    both = voxray.render(vol, "dvr", size=64, transfer_function=fog, early_stop=1.0, mesh=core).values
    mesh = voxray.render_mesh(core, size=64, volume=vol).rgba
    c = (32, 32)
    # Fog in front of the surface: from the ball's front (radius 22) to the surface (radius 10).
    front_alpha = 1 - (1 - 0.02) ** 12
    assert both[c][3] == pytest.approx(1.0, abs=1e-5)
    assert both[c][0] == pytest.approx((1 - front_alpha) * mesh[c][0], abs=0.02)
    assert both[c][2] == pytest.approx(front_alpha + (1 - front_alpha) * mesh[c][2], abs=0.02)
    assert only_fog[c][2] == pytest.approx(1 - (1 - 0.02) ** 44, abs=0.02)  # the whole chord, without the surface
    out = voxray.over(voxray.render(vol, "dvr", size=64, transfer_function=fog), mesh)
    assert out.shape == (64, 64, 4) and np.all(out[..., 3] <= 1 + 1e-6)


def test_box_overlay_draws_the_axes_in_rgb(tmp_path):
    ball = voxray.phantoms.ball(32)
    img = voxray.render(ball, "dvr", camera=Camera(azimuth=30, elevation=20), size=96, box=True)
    px = img.values.reshape(-1, 4)
    red = (px[:, 0] == 1.0) & (px[:, 1] < 0.3) & (px[:, 3] == 1.0)
    green = (px[:, 1] == 1.0) & (px[:, 0] < 0.3)
    assert red.sum() > 20 and green.sum() > 20
    with pytest.raises(voxray.ParameterError, match="`mesh`"):
        voxray.render(ball, "mip", size=8, box=True)


def test_iso_level_from_the_cli_and_flag_errors(tmp_path):
    r = run_cli("render", "sample:ball", "--mode", "iso", "--iso-level", "0.5", "--light", "1,0,0", "--box",
                "--size", "24", "-o", str(tmp_path / "i.png"))
    assert r.returncode == 0, r.stderr
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--preset", "ct-bone", "--tf", "x.json", "-o",
                str(tmp_path / "i.png"))
    assert r.returncode == 2 and "--tf and --preset" in r.stderr
    r = run_cli("render", "sample:ball", "--preset", "ct-bone", "-o", str(tmp_path / "i.png"))
    assert r.returncode == 2 and "--preset applies to --mode dvr or iso" in r.stderr
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--preset", "ct-soft", "--preintegrate", "--shade",
                "--size", "24", "-o", str(tmp_path / "p.png"))
    assert r.returncode == 0, r.stderr


# --- the vector kernels -------------------------------------------------------------------

def _kernel_renders(execution) -> dict:
    """DVR and projections of the Marschner-Lobb field in every voxel type under ``execution``."""
    from voxray import Camera, TransferFunction, Volume

    vol = voxray.phantoms.marschner_lobb(41)
    tf = TransferFunction([(0, 0, 0, 0, 0), (0.3, 0.9, 0.5, 0.2, 0.05), (0.7, 0.2, 0.6, 1.0, 0.6), (1, 1, 1, 1, 0.9)])
    out = {}
    for dtype, scale in (("float32", 1.0), ("uint8", 255.0), ("uint16", 60000.0), ("int16", 30000.0)):
        data = (vol.data * scale).astype(dtype)
        v = Volume(data, spacing=(1.0, 1.0, 1.6))
        t = TransferFunction([(p[0] * scale, *p[1:]) for p in tf.points])
        for shade in (False, True):
            img = voxray.render(v, "dvr", camera=Camera(azimuth=33, elevation=21), size=96, transfer_function=t,
                                shade=shade, threads=2, execution=execution)
            out[f"{dtype}-{shade}"] = img.values
        for mode in ("mip", "minip", "xray", "average"):
            img = voxray.render(v, mode, camera=Camera(azimuth=33, elevation=21), size=96,
                                depth=mode in ("mip", "minip"), threads=2, execution=execution)
            out[f"{dtype}-{mode}"] = img.values
            if img.depth is not None:
                out[f"{dtype}-{mode}-depth"] = img.depth
    return out


def test_vector_kernels_give_the_scalar_picture():
    """Renders with the AVX2 chunk kernels equal renders sample by sample (the portable
    kernels), for each voxel type: the projections (and MIP / MinIP depths) exactly, DVR
    (shaded and not) within 2e-6."""
    from conftest import needs_cpu
    from voxray import Execution

    needs_cpu("avx2")
    vector, scalar = _kernel_renders(Execution(kernels="auto")), _kernel_renders(Execution(kernels="portable"))
    for key in scalar:
        a, b = vector[key], scalar[key]
        if key.endswith(("True", "False")):
            assert a[..., 3].max() > 0.3, key  # the picture is not empty
            np.testing.assert_allclose(a, b, atol=2e-6, rtol=0, err_msg=key)
        else:
            assert np.nanmax(np.abs(a)) > 0, key
            np.testing.assert_array_equal(a, b, err_msg=key)


@pytest.mark.parametrize("name", ["engine.nii.gz", "CT_AVM.nii.gz", "MR_Gd.nii.gz", "dicom-mr-head"])
def test_the_default_dvr_shows_the_object(name, shared_data):
    """The first DVR of a file shows it: where scikit-image's Otsu threshold of the MIP says the
    object is, the default render is not black; where it says background, it is."""
    from skimage.filters import threshold_otsu

    from conftest import data_file

    vol = voxray.load(data_file(shared_data, name))
    if name == "dicom-mr-head":
        assert vol.modality == "MR"  # read from the files: the mr preset
    cam = voxray.Camera(azimuth=30, elevation=20)
    mip = voxray.render(vol, "mip", camera=cam, size=96).values
    obj = mip > threshold_otsu(mip)
    img = voxray.render(vol, "dvr", camera=cam, size=96)
    lum = img.to_uint8()[..., :3].max(axis=2)
    assert (lum[obj] > 40).mean() > 0.6, (name, (lum[obj] > 40).mean())
    assert (lum[~obj] > 40).mean() < 0.35, name


def test_the_default_transfer_function_follows_the_modality():
    from voxray.transfer import auto_transfer_function, preset, robust_range

    ct = voxray.phantoms.ct_body((24, 32, 32))  # Hounsfield units, no modality said
    assert auto_transfer_function(ct).points == preset("ct-bone").points
    mr = voxray.Volume(np.random.default_rng(0).integers(0, 900, (16, 16, 16)).astype(np.uint16))
    mr.modality = "MR"
    assert auto_transfer_function(mr).points == preset("mr", robust_range(mr.data)).points


@pytest.mark.parametrize("mode, view", [("dvr", (0, 0)), ("iso", (0, -90)), ("dvr", (90, 0))])
def test_the_box_shows_in_face_on_views(mode, view):
    """Face-on, the box's outline would be the image's border: the framing leaves a margin, and
    the outline is drawn inside it (away from the ball, on the black background)."""
    ball = voxray.phantoms.ball(32)
    cam = Camera(azimuth=view[0], elevation=view[1])
    plain = voxray.render(ball, mode, camera=cam, size=100, iso_level=0.5).to_uint8()[..., :3].max(axis=2)
    boxed = voxray.render(ball, mode, camera=cam, size=100, iso_level=0.5, box=True).to_uint8()[..., :3].max(axis=2)
    assert (boxed[0] == 0).all() and (boxed[:, 0] == 0).all()  # the margin
    rows = np.flatnonzero((boxed > 60).any(axis=1))
    # Lines near the top and bottom of the frame, inside it: the box's edges.
    assert rows.min() in range(1, 8) and rows.max() in range(92, 99)
    # The ball itself is smaller than without the box (the framing widened by BOX_MARGIN):
    # fewer lit pixels, outline included.
    assert (plain > 0).sum() > (boxed > 0).sum() > 0


def test_iso_cut_faces_are_shaded_by_the_cutting_plane(shared_data):
    """Where a clip plane cuts the engine open, the face is flat: one colour, that of the plane
    facing the camera (a solid cube's face under the same plane), not the field's noisy
    gradient."""
    engine = voxray.load(data_file(shared_data, "engine.nii.gz"))
    centre = tuple(float(c) for c in engine.center)
    clip = [(centre, (0.0, 0.0, 1.0))]  # keeps z beyond the centre; the camera looks along +z
    img = voxray.render(engine, "iso", iso_level=100, size=128, clip_planes=clip)
    d = img.depth
    face = np.isfinite(d) & np.isclose(d, np.nanmin(d), atol=1e-3)
    assert face.sum() > 500  # the metal under the plane
    colours = img.values[face][:, :3]
    assert np.ptp(colours, axis=0).max() <= 1e-6
    cube = Volume(np.ones((40, 40, 40), np.float32))
    c = tuple(float(v) for v in cube.center)
    wall = voxray.render(cube, "iso", iso_level=0.5, size=32, clip_planes=[(c, (0.0, 0.0, 1.0))])
    np.testing.assert_allclose(colours[0], wall.values[16, 16, :3], atol=1e-6)
    # Brighter than the ambient term alone (what a flat field's zero gradient gave).
    assert colours[0].max() > 0.5
