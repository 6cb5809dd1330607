"""Renders against analytic answers: chords through balls and ellipsoids, Gaussian maxima,
constant boxes, and the orientation phantom's layout."""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray import Camera, Volume

from rays import distance_to_point, look_at_rays


def chord_ellipsoid(origins, dirs, center, semi_axes_xyz):
    """Analytic chord length through an axis-aligned ellipsoid (written for the test)."""
    a = np.asarray(semi_axes_xyz, dtype=np.float64)
    o = (origins - np.asarray(center)) / a
    d = dirs / a
    qa = np.sum(d * d, -1)
    qb = 2 * np.sum(o * d, -1)
    qc = np.sum(o * o, -1) - 1
    disc = np.maximum(qb * qb - 4 * qa * qc, 0)
    # Normalised distance of the line from the centre, to select p < 0.95 r.
    pn = np.sqrt(np.maximum(np.sum(o * o, -1) - (np.sum(o * d, -1) ** 2) / qa, 0))
    return np.sqrt(disc) / qa, pn


DIRECTIONS = {
    "along z": ((0, 0, -1), (0, -1, 0)),
    "along x": ((1, 0, 0), (0, 0, 1)),
    "oblique": ((0.6, -0.48, 0.64), (0, 0, 1)),
}


@pytest.mark.parametrize("view", list(DIRECTIONS))
def test_xray_of_a_ball_matches_the_chord(view):
    r, d = 24.0, 1.7
    vol = voxray.phantoms.ball(64, r, density=d)
    c = vol.center
    back, up = DIRECTIONS[view]
    eye = c + 200 * np.asarray(back) / np.linalg.norm(back)
    cam = Camera.look_at(eye, c, up, view_width=60.0)
    img = voxray.render(vol, "xray", camera=cam, size=80)
    o, dirs = look_at_rays(eye, c, up, 80, 80, view_width=60.0)
    p = distance_to_point(o, dirs, c)
    want = 2 * d * np.sqrt(np.maximum(r * r - p * p, 0))
    sel = p < 0.95 * r
    rel = np.abs(img.values[sel] - want[sel]) / want[sel]
    assert sel.sum() > 2000
    assert rel.mean() < 0.005, f"mean relative error {rel.mean():.4%}"
    assert np.all(np.isfinite(img.values))


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("view", list(DIRECTIONS))
def test_xray_of_an_anisotropic_ellipsoid_matches_the_chord(projection, view):
    # Slices four times as far apart as the in-plane pixels, as in many CT and MR series.
    spacing = (2.4, 0.6, 0.7)  # z, y, x
    axes_zyx = (45.0, 30.0, 33.0)
    vol = voxray.phantoms.ellipsoid((44, 112, 104), axes_zyx, spacing=spacing, density=1.0)
    c = vol.center
    back, up = DIRECTIONS[view]
    eye = c + 260 * np.asarray(back) / np.linalg.norm(back)
    n = 72
    if projection == "orthographic":
        cam = Camera.look_at(eye, c, up, view_width=96.0)
        o, dirs = look_at_rays(eye, c, up, n, n, view_width=96.0)
    else:
        cam = Camera.look_at(eye, c, up, projection="perspective", fov=21.0)
        o, dirs = look_at_rays(eye, c, up, n, n, fov=21.0)
    img = voxray.render(vol, "xray", camera=cam, size=n)
    want, pn = chord_ellipsoid(o, dirs, c, axes_zyx[::-1])
    sel = pn < 0.95
    rel = np.abs(img.values[sel] - want[sel]) / want[sel]
    assert sel.sum() > 1000
    assert rel.mean() < 0.005, f"mean relative error {rel.mean():.4%}"


def test_mip_of_a_gaussian_is_the_analytic_maximum():
    n, sigma = 56, 8.0
    k, j, i = np.mgrid[0:n, 0:n, 0:n].astype(np.float64)
    ctr = np.array([25.0, 29.5, 27.25])  # x, y, z, off the grid
    g = np.exp(-((i - ctr[0]) ** 2 + (j - ctr[1]) ** 2 + (k - ctr[2]) ** 2) / (2 * sigma**2))
    vol = Volume(g.astype(np.float32))
    for back, up in DIRECTIONS.values():
        eye = ctr + 150 * np.asarray(back) / np.linalg.norm(back)
        cam = Camera.look_at(eye, ctr, up, view_width=50.0)
        img = voxray.render(vol, "mip", camera=cam, size=64, depth=True)
        o, dirs = look_at_rays(eye, ctr, up, 64, 64, view_width=50.0)
        p = distance_to_point(o, dirs, ctr)
        want = np.exp(-p * p / (2 * sigma**2))
        sel = want > 0.1
        rel = np.abs(img.values[sel] - want[sel]) / want[sel]
        assert rel.max() < 0.01, f"max relative error {rel.max():.4%}"
        # The depth of the maximum is where the ray passes closest to the centre.
        t_closest = np.sum((ctr - o) * dirs, -1)
        assert np.abs(img.depth[sel] - t_closest[sel]).max() < 1.0


def test_default_view_is_the_numpy_max_along_z():
    rng = np.random.default_rng(3)
    arr = rng.integers(0, 4000, size=(9, 12, 16)).astype(np.uint16)
    img = voxray.render(Volume(arr), "mip", size=(16, 12), interpolation="nearest")
    assert np.array_equal(img.values, arr.max(axis=0).astype(np.float32))
    img = voxray.render(Volume(arr), "minip", size=(16, 12), interpolation="nearest")
    assert np.array_equal(img.values, arr.min(axis=0).astype(np.float32))


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_constant_box_is_constant_along_each_axis(interpolation):
    vol = Volume(np.full((10, 14, 18), 3.0, np.float32), spacing=(2.0, 1.0, 0.5))
    # (camera, the world extent along the view): along z, along x, along y.
    views = [(Camera(), 20.0), (Camera(azimuth=90), 9.0), (Camera(elevation=-90), 14.0)]
    for cam, length in views:
        img = voxray.render(vol, "xray", camera=cam.replace(zoom=0.9), size=(61, 47), interpolation=interpolation)
        inside = img.values[img.hit]
        assert inside.size > 500
        assert np.all(np.isfinite(img.values))
        assert np.abs(inside - 3.0 * length).max() <= 1e-6 * 3.0 * length
        avg = voxray.render(vol, "average", camera=cam.replace(zoom=0.9), size=(61, 47))
        assert np.abs(avg.values[avg.hit] - 3.0).max() < 1e-5


def _centroid(mask):
    rows, cols = np.nonzero(mask)
    assert rows.size > 5, "feature not visible"
    return rows.mean(), cols.mean()


@pytest.mark.parametrize(
    "camera, ball, cube, cylinder",
    [
        # Documented layout (docs/conventions.md), as (down, right) signs of each marker's
        # offset from the centre of the image; 0: on the viewing axis.
        (Camera(), (0, +1), (+1, 0), (0, 0)),  # from -z: x right, y down
        (Camera(azimuth=180), (0, -1), (+1, 0), (0, 0)),  # from +z: x left
        (Camera(azimuth=90), (0, 0), (+1, 0), (0, +1)),  # from +x: z right
        (Camera(elevation=-90), (0, +1), (0, 0), (+1, 0)),  # from +y: up is -z
    ],
)
def test_orientation_phantom_shows_each_shape_where_documented(camera, ball, cube, cylinder):
    vol = voxray.phantoms.orientation(64)
    img = voxray.render(vol, "mip", camera=camera, size=128, interpolation="nearest")
    v = img.values
    centre = (63.5, 63.5)
    for value, want in ((1.0, ball), (0.75, cube), (0.5, cylinder)):
        r, c = _centroid(np.abs(v - value) < 1e-6)
        for got, sign in ((r - centre[0], want[0]), (c - centre[1], want[1])):
            if sign == 0:
                assert abs(got) < 6, f"value {value}: offset {got:.1f} should be ~0"
            else:
                assert got * sign > 20, f"value {value}: offset {got:.1f} has the wrong side"


def test_rotations_turn_the_volume():
    vol = voxray.phantoms.orientation(48)
    # Turning the volume +90 degrees about y (right-hand rule: +x goes to -z) turns its +x side
    # toward the default camera, which looks along +z from the -z side: the camera at azimuth
    # 90, looking from +x, sees the same picture.
    a = voxray.render(vol, "mip", camera=Camera.rotated(y=90), size=64, interpolation="nearest")
    b = voxray.render(vol, "mip", camera=Camera(azimuth=90), size=64, interpolation="nearest")
    assert np.array_equal(a.values, b.values)


def test_thread_count_does_not_change_the_image():
    vol = voxray.phantoms.shepp_logan(48)
    cam = Camera(azimuth=31, elevation=17, roll=5)
    for mode in voxray.MODES:
        imgs = [voxray.render(vol, mode, camera=cam, size=70, threads=t, jitter=11) for t in (1, 2, 4)]
        assert np.array_equal(imgs[0].values, imgs[1].values)
        assert np.array_equal(imgs[0].values, imgs[2].values)


def test_threads_from_the_environment_read_once(monkeypatch):
    from voxray._execution import default_execution

    vol = voxray.phantoms.ball(24)
    monkeypatch.setenv("VOXRAY_THREADS", "1")
    default_execution.cache_clear()
    try:
        assert default_execution().threads == 1
        a = voxray.render(vol, "xray", size=32)
        # Read once per process: a later change is not seen until the cache is cleared.
        monkeypatch.setenv("VOXRAY_THREADS", "zero")
        assert default_execution().threads == 1
        default_execution.cache_clear()
        with pytest.raises(voxray.ParameterError, match="VOXRAY_THREADS"):
            voxray.render(vol, "xray", size=32)
        monkeypatch.delenv("VOXRAY_THREADS")
        default_execution.cache_clear()
        assert np.array_equal(a.values, voxray.render(vol, "xray", size=32).values)
    finally:
        default_execution.cache_clear()


def test_skipping_changes_nothing_on_a_sparse_volume():
    vol = voxray.phantoms.orientation(64)
    cam = Camera(azimuth=20, elevation=35)
    for mode in voxray.MODES:
        for interp in ("nearest", "trilinear"):
            depth = mode in ("mip", "minip")
            a = voxray.render(vol, mode, camera=cam, size=64, interpolation=interp, depth=depth)
            b = voxray.render(vol, mode, camera=cam, size=64, interpolation=interp, depth=depth, skipping=False)
            assert np.array_equal(a.values, b.values)
            if depth:
                assert np.array_equal(a.depth, b.depth, equal_nan=True)


def test_step_halving_converges_for_xray():
    vol = voxray.phantoms.shepp_logan(48)
    cam = Camera(azimuth=25, elevation=10)
    ref = voxray.render(vol, "xray", camera=cam, size=48, step=0.05).values
    errs = [np.abs(voxray.render(vol, "xray", camera=cam, size=48, step=s).values - ref).mean() for s in (1.0, 0.5, 0.25)]
    assert errs[0] > errs[1] > errs[2]


def test_jitter_is_seeded():
    vol = voxray.phantoms.marschner_lobb(41)
    a = voxray.render(vol, "xray", size=40, jitter=5).values
    b = voxray.render(vol, "xray", size=40, jitter=5).values
    c = voxray.render(vol, "xray", size=40, jitter=6).values
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_nan_voxels_give_the_same_pixels_with_and_without_skipping():
    arr = np.zeros((40, 40, 40), np.float32)
    arr[5:15, 5:15, 5:15] = 2.0
    arr[20:30, 20:30, 20:30] = 1.0
    arr[25, 25, 25] = np.nan  # inside the dimmer cube
    arr[35, 2, 2] = np.nan  # alone in empty space
    vol = Volume(arr)
    for cam in (Camera(), Camera(azimuth=35, elevation=25)):
        for mode in voxray.MODES:
            # A background unlike any sum, so that a NaN sum (shown as background) shows.
            a = voxray.render(vol, mode, camera=cam, size=48, background=-1)
            b = voxray.render(vol, mode, camera=cam, size=48, background=-1, skipping=False)
            assert np.array_equal(a.values, b.values), mode
            if mode == "xray":
                assert (a.values == -1).sum() > a.hit.size - a.hit.sum()  # some rays met a NaN
    # MIP through the NaN still sees the finite samples around it.
    mip = voxray.render(vol, "mip", size=40, interpolation="nearest").values
    assert mip[25, 25] == 1.0
