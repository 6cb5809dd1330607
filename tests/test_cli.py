"""The command line: render, info, demo."""

from __future__ import annotations

import numpy as np
import tifffile
from PIL import Image as PILImage

import voxray
from voxray import Camera

from test_errors import run_cli


def test_render_writes_png_and_raw_values(tmp_path):
    r = run_cli("render", "sample:shepp-logan", "--mode", "xray", "--azimuth", "30", "--elevation", "20",
                "--size", "64x48", "-o", "sl.npy", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "wrote sl.npy (64x48, xray" in r.stdout
    raw = np.load(tmp_path / "sl.npy")
    want = voxray.render(voxray.load("sample:shepp-logan"), "xray", camera=Camera(azimuth=30, elevation=20), size=(64, 48))
    assert raw.dtype == np.float32 and np.array_equal(raw, want.values)
    r = run_cli("render", "sample:ball", "--size", "40", "-o", "b.tif", "--depth", "d.npy", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert tifffile.imread(tmp_path / "b.tif").dtype == np.float32
    assert np.load(tmp_path / "d.npy").shape == (40, 40)
    r = run_cli("render", "sample:ball", "--size", "40", "-o", "b.png", "--window", "1", "--level", "0.5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    png = np.asarray(PILImage.open(tmp_path / "b.png"))
    assert png.dtype == np.uint8 and png.shape == (40, 40) and png.max() == 255


def test_render_camera_options_match_the_api(tmp_path):
    vol = voxray.load("sample:orientation")
    cases = [
        (["--rotate", "10,20,30"], Camera.rotated(10, 20, 30)),
        (["--eye", "100,30,40", "--target", "31.5,31.5,31.5", "--up", "0,0,1"],
         Camera.look_at((100, 30, 40), (31.5, 31.5, 31.5), (0, 0, 1))),
        (["--perspective", "--fov", "40", "--zoom", "1.5", "--azimuth", "45"],
         Camera(azimuth=45, projection="perspective", fov=40, zoom=1.5)),
        (["--view-width", "80", "--roll", "15"], Camera(view_width=80, roll=15)),
    ]
    for n, (args, cam) in enumerate(cases):
        r = run_cli("render", "sample:orientation", "--size", "32", *args, "-o", f"{n}.npy", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert np.array_equal(np.load(tmp_path / f"{n}.npy"), voxray.render(vol, camera=cam, size=32).values)


def test_info_describes_a_sample():
    r = run_cli("info", "sample:ellipsoid")
    assert r.returncode == 0, r.stderr
    assert "shape:       (40, 96, 80) (z, y, x)" in r.stdout
    assert "spacing:     (2, 0.8, 1) (z, y, x)" in r.stdout
    assert "orientation: RAS" in r.stdout
    assert "histogram:" in r.stdout


def test_demo_renders_every_sample_in_every_mode(tmp_path):
    import numpy as np

    r = run_cli("demo", "-o", str(tmp_path / "demo"), "--size", "48", cwd=tmp_path)  # no ../shared/data there
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in (tmp_path / "demo").iterdir())
    assert len(files) == len(voxray.phantoms.SAMPLES) * (len(voxray.MODES) * 2 + 4 + 3)
    assert "ball-dvr-oblique.png" in files and "ball-iso-oblique.png" in files and "ball-dvr-clipped.png" in files
    for name in ("shepp-logan-mip-oblique.png", "ball-mesh.ply", "ball-mesh-oblique.png", "orientation-slice-z.png",
                 "marschner-lobb-contours-z.svg"):
        assert name in files
    assert f"{len(files)} files" in r.stdout
    # Every picture shows something: none is one value all over (MinIP included, through a slab).
    for name in files:
        if name.endswith(".png"):
            a = np.asarray(PILImage.open(tmp_path / "demo" / name))
            assert a.min() != a.max(), name


def test_demo_renders_a_real_volume_when_given_one(tmp_path):
    from voxray.io import save

    save(voxray.phantoms.shepp_logan(40), tmp_path / "head.nii.gz")
    r = run_cli("demo", str(tmp_path / "head.nii.gz"), "-o", str(tmp_path / "demo"), "--size", "32", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name in ("head-mip.png", "head-dvr.png", "head-iso.png", "head-slice-z.png"):
        assert (tmp_path / "demo" / name).exists(), name
    assert "head.nii.gz" in r.stdout


def test_help_is_complete():
    r = run_cli("render", "--help")
    for flag in ("--mode", "--azimuth", "--elevation", "--roll", "--rotate", "--eye", "--perspective",
                 "--zoom", "--view-width", "--size", "--step", "--interpolation", "--window", "--depth", "--threads"):
        assert flag in r.stdout


def test_eye_without_target_looks_at_the_volume_centre(tmp_path):
    r = run_cli("render", "sample:orientation", "--eye", "120,30,40", "--mode", "mip", "--size", "32",
                "-o", str(tmp_path / "a.npy"))
    assert r.returncode == 0, r.stderr
    vol = voxray.load("sample:orientation")
    want = voxray.render(vol, "mip", size=32, camera=Camera(eye=(120, 30, 40), target=tuple(vol.center)))
    assert np.array_equal(np.load(tmp_path / "a.npy"), want.values)


def test_a_dask_run_ends_quietly(tmp_path):
    import pytest

    pytest.importorskip("distributed")
    for args in (("render", "sample:ball", "--size", "32"), ("movie", "sample:ball", "--turntable", "3", "--size", "16")):
        out = tmp_path / ("d.png" if args[0] == "render" else "d.gif")
        r = run_cli(*args, "--dask", "local:2", "-o", str(out))
        assert r.returncode == 0 and out.exists(), r.stderr
        assert "Traceback" not in r.stderr and "Error" not in r.stderr, r.stderr


def test_named_views_show_the_anatomy_whatever_the_storage(tmp_path):
    """--view anterior: superior (the +z cylinder) up and the patient's right (the +x ball) on
    the left; inferior (axial from the feet): anterior (the +y cube) up, right on the left. A
    file storing the same world with x and y flipped renders the same picture."""
    import numpy as np

    from voxray.io import save

    ph = voxray.phantoms.orientation(40)
    n = ph.shape[0] - 1
    save(ph, tmp_path / "ras.nii.gz")
    save(voxray.Volume(np.ascontiguousarray(ph.data[:, ::-1, ::-1]), origin=(n, n, 0),
                       direction=np.diag([-1.0, -1.0, 1.0])), tmp_path / "lps.nii.gz")
    for view, top, left in (("anterior", 0.5, 1.0), ("inferior", 0.75, 1.0)):
        imgs = []
        for name in ("ras", "lps"):
            out = tmp_path / f"{name}-{view}.npy"
            r = run_cli("render", str(tmp_path / f"{name}.nii.gz"), "--view", view, "--size", "64", "-o", str(out))
            assert r.returncode == 0, r.stderr
            imgs.append(np.load(out))
        np.testing.assert_allclose(imgs[0], imgs[1], atol=1e-5)
        img = imgs[0]
        rows, _ = np.nonzero(np.isclose(img, top))
        _, cols = np.nonzero(np.isclose(img, left))
        assert rows.mean() < 28 and cols.mean() < 28, view  # above the centre; on the left
    r = run_cli("render", "sample:ball", "--view", "anterior", "--azimuth", "30", "-o", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "--view sets the direction" in r.stderr


def test_colorbar_ticks_name_the_window_and_the_bar_shows_the_colormap(tmp_path):
    import numpy as np

    from voxray.colormaps import apply_colormap
    from voxray.figure import annotate

    vol = voxray.load("sample:shepp-logan")
    img = voxray.render(vol, "mip", size=200)
    window, level = 0.8, 0.5
    pixels = img.to_uint8(window=window, level=level, colormap="viridis")
    out, where = annotate(pixels, img, colorbar=True, window=window, level=level, colormap="viridis",
                          scale_bar=True, triad=True)
    values = [v for v, _ in where["ticks"]]
    assert values == [0.2, 0.4, 0.6, 0.8]  # round values inside level -+ window / 2 = 0.1 .. 0.9
    x0, x1, top, bottom = where["bar"]
    for value, row in where["ticks"]:
        # The bar's colour at a tick's row is the colormap's colour of the tick's value.
        want = apply_colormap(np.array([[value]]), "viridis", window, level)[0, 0]
        assert np.abs(out[row, (x0 + x1) // 2].astype(int) - want).max() <= 3, value
    assert out[top, (x0 + x1) // 2].tolist() == apply_colormap(np.array([[0.9]]), "viridis", window, level)[0, 0].tolist()
    length, npx = where["scale"]
    # 128 units across 200 pixels: a fifth is 25.6 units, the round length below it 20.
    assert length == 20.0 and npx == round(20.0 / img.camera["pixel"])
    r = run_cli("render", "sample:shepp-logan", "--colorbar", "--scale-bar", "--triad", "--window", "0.8",
                "--level", "0.5", "--colormap", "viridis", "--size", "200", "-o", str(tmp_path / "f.png"))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(np.asarray(PILImage.open(tmp_path / "f.png")), out)
    r = run_cli("render", "sample:ball", "--colorbar", "-o", str(tmp_path / "f.npy"))
    assert r.returncode == 2 and "draw on a PNG" in r.stderr
    r = run_cli("render", "sample:ball", "--mode", "dvr", "--colorbar", "-o", str(tmp_path / "g.png"))
    assert r.returncode == 2 and "projection modes" in r.stderr
