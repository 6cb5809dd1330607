"""The colour modes through Python and the CLI: DVR and the ray-cast isosurface."""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray import Camera, TransferFunction, Volume

from test_errors import run_cli


def test_dvr_of_a_uniform_slab_follows_beer_lambert():
    vol = Volume(np.ones((12, 10, 10), np.float32), spacing=(0.5, 1.0, 1.0))
    tf = TransferFunction([(0, 1, 1, 1, 0), (1, 1, 1, 1, 0.1)])
    img = voxray.render(vol, "dvr", size=16, transfer_function=tf, step=0.1)
    # Opacity per reference step (the smallest spacing, 0.5) over 6 world units: 12 steps.
    assert img.values.shape == (16, 16, 4)
    assert img.values[8, 8, 3] == pytest.approx(1 - 0.9**12, abs=1e-5)


def test_iso_of_a_ball_has_the_analytic_depth():
    from rays import look_at_rays

    r = 18.0
    ball = voxray.phantoms.ball(48, r)
    c = ball.center
    eye = c + (0.0, 0.0, -200.0)
    cam = Camera.look_at(eye, c, (0, -1, 0), view_width=50.0)
    img = voxray.render(ball, "iso", camera=cam, size=50, iso_level=0.5)
    o, d = look_at_rays(eye, c, (0, -1, 0), 50, 50, view_width=50.0)
    w = c - o
    along = np.sum(w * d, -1)
    dist2 = np.sum(w * w, -1) - along**2
    inside = dist2 < (r - 1.5) ** 2
    t = along - np.sqrt(np.maximum(r * r - dist2, 0))
    assert np.all(img.hit[inside]) and not np.any(img.hit[dist2 > (r + 1.5) ** 2])
    assert np.abs(img.depth[inside] - t[inside]).max() < 0.1


def test_iso_of_a_ball_has_the_analytic_silhouette_and_normals():
    """The ray-cast isosurface of a ball (issue: DVR): the silhouette's radius (from the area of
    the hit pixels) within half a pixel of the analytic one, and the shading normal at the
    centre pixel within 2 degrees of the direction to the camera. The field is the signed
    distance ``r - |p - c|`` (level 0 is the sphere of radius r exactly; its gradient has no
    voxelisation error, which a partial-volume ball's half-voxel differences have, up to 15
    degrees), lit diffusely by the headlight alone, so each pixel is ``color * cos(angle)``
    between its normal and the view: the normals across the disk are checked too."""
    r, n, side = 18.0, 101, 48
    z, y, x = np.mgrid[0:side, 0:side, 0:side].astype(np.float64)
    c = np.full(3, (side - 1) / 2)
    field = r - np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
    vol = Volume(field.astype(np.float32))
    # 101 pixels of 0.5 world units: the centre pixel's ray runs through the ball's centre.
    cam = Camera.look_at(tuple(c + (0.0, 0.0, -200.0)), tuple(c), (0, -1, 0), view_width=50.5)
    img = voxray.render(vol, "iso", camera=cam, size=n, iso_level=0.0, lighting=(0.0, 1.0, 0.0, 1.0),
                        color=(0.5, 0.5, 0.5))
    assert img.camera["pixel"] == pytest.approx(0.5)
    radius = np.sqrt(img.hit.sum() / np.pi)
    assert abs(radius - r / 0.5) < 0.5, radius
    shade = img.values[..., 0] / 0.5  # cos of the angle between normal and view
    assert np.degrees(np.arccos(min(shade[n // 2, n // 2], 1.0))) < 2.0
    rows, cols = np.mgrid[0:n, 0:n]
    d = np.hypot(rows - n // 2, cols - n // 2) * 0.5
    disk = d < 0.9 * r
    want = np.degrees(np.arccos(np.sqrt(1 - (d[disk] / r) ** 2)))
    got = np.degrees(np.arccos(np.clip(shade[disk], 0, 1)))
    assert np.abs(got - want).max() < 0.5


def test_transfer_function_json_and_errors(tmp_path):
    tf = TransferFunction.ramp(0, 1, 0.3)
    path = tf.save(tmp_path / "tf.json")
    assert TransferFunction.load(path).points == tf.points
    with pytest.raises(voxray.ParameterError, match="values must increase"):
        TransferFunction([(1, 0, 0, 0, 0), (0, 1, 1, 1, 1)])
    with pytest.raises(voxray.ParameterError, match=r"opacity of point 0: 2 is outside 0..1"):
        TransferFunction([(0, 0, 0, 0, 2)])
    with pytest.raises(voxray.ReadError, match="missing.json"):
        TransferFunction.load(tmp_path / "missing.json")


def test_color_modes_from_the_cli(tmp_path):
    from PIL import Image as PILImage

    TransferFunction.ramp(0, 1, 0.2).save(tmp_path / "tf.json")
    for args in (["--mode", "dvr", "--tf", str(tmp_path / "tf.json"), "--shade"], ["--mode", "iso", "--iso-level", "0.5"]):
        r = run_cli("render", "sample:ball", *args, "--size", "40", "-o", str(tmp_path / "c.png"))
        assert r.returncode == 0, r.stderr
        img = np.asarray(PILImage.open(tmp_path / "c.png"))
        assert img.shape == (40, 40, 3) and img[20, 20].max() > 30 and img[0, 0].max() == 0


def test_image_repr_names_mode_and_size_for_grey_and_colour():
    vol = voxray.phantoms.ball(16)
    grey = voxray.render(vol, "mip", size=(24, 16))
    colour = voxray.render(vol, "dvr", size=(24, 16))
    assert repr(grey) == "Image(mode='mip', size=24x16)"
    assert repr(colour) == "Image(mode='dvr', size=24x16)"
