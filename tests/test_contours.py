"""Contour lines against skimage.measure.find_contours, closedness, and files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

import voxray

from test_errors import run_cli


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max())


@pytest.mark.parametrize("seed", range(4))
def test_contours_match_scikit_image_on_smooth_random_fields(seed):
    from skimage.measure import find_contours

    field = gaussian_filter(np.random.default_rng(seed).normal(size=(70, 90)), 4).astype(np.float32)
    for level in (np.percentile(field, 30), np.percentile(field, 70)):
        ours = voxray.contours(field, level)
        theirs = find_contours(field, level)
        assert ours and theirs
        a = np.concatenate([c.points for c in ours])
        b = np.concatenate(theirs)
        assert hausdorff(a, b) < 0.01
        # Closed wherever the level set stays inside the image.
        for c in ours:
            touches = (c.points[:, 0].min() <= 0 or c.points[:, 1].min() <= 0
                       or c.points[:, 0].max() >= field.shape[0] - 1 or c.points[:, 1].max() >= field.shape[1] - 1)
            assert c.closed != touches


def test_saddle_follows_the_asymptotic_decider():
    # A 2x2 saddle: diagonal corners 1 and 1 above the level, 0 and 0 below.
    img = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    joined = voxray.contours(img, 0.4)  # saddle value 0.5 > 0.4: the above corners connect
    apart = voxray.contours(img, 0.6)  # saddle value 0.5 < 0.6: they stay apart
    assert len(joined) == 2 and len(apart) == 2
    # Apart, each line cuts off one bright corner: its points are near that corner.
    for c in apart:
        d0 = np.linalg.norm(c.points - [0, 0], axis=1).max()
        d1 = np.linalg.norm(c.points - [1, 1], axis=1).max()
        assert min(d0, d1) < 0.6
    for c in joined:
        assert min(np.linalg.norm(c.points - [0, 1], axis=1).max(), np.linalg.norm(c.points - [1, 0], axis=1).max()) < 0.7


def test_contours_on_a_slice_carry_world_coordinates(tmp_path):
    vol = voxray.phantoms.ball(40, 15.0)
    sl = voxray.slice(vol, axis="z", index=19)
    (c,) = voxray.contours(sl, 0.5)
    assert c.closed
    r = np.linalg.norm(c.world - vol.center, axis=1)
    assert np.abs(r - 15.0).max() < 0.3
    from voxray.contours import save_contours

    path = save_contours(tmp_path / "c.geojson", [c], sl)
    gj = json.loads(path.read_text())
    assert gj["features"][0]["geometry"]["type"] == "Polygon"
    assert gj["features"][0]["properties"]["level"] == 0.5


def test_contour_cli(tmp_path):
    r = run_cli("contour", "sample:shepp-logan", "--axis", "z", "--index", "60", "--levels", "0.15,0.3",
                "-o", str(tmp_path / "c.svg"))
    assert r.returncode == 0, r.stderr
    svg = (tmp_path / "c.svg").read_text()
    assert svg.startswith("<svg") and "data:image/png;base64" in svg and 'data-level="0.3"' in svg
    r = run_cli("contour", "sample:ball", "--axis", "z", "--index", "5", "--levels", "a", "-o", str(tmp_path / "d.svg"))
    assert r.returncode == 2 and "--levels" in r.stderr
