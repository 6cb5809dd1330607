"""The engine CT from ../shared/data in every mode."""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray import Camera

from conftest import data_file


@pytest.fixture(scope="module")
def engine(request):
    shared = request.getfixturevalue("shared_data")
    return voxray.load(data_file(shared, "engine.nii.gz"))


def test_engine_geometry(engine):
    assert engine.shape == (128, 256, 256) and engine.dtype == np.uint8


@pytest.mark.parametrize("mode", voxray.MODES)
def test_engine_renders_in_every_mode(engine, mode, tmp_path):
    img = voxray.render(engine, mode, camera=Camera(azimuth=30, elevation=20), size=128)
    v = img.values
    assert np.all(np.isfinite(v))
    inside = v[img.hit]
    assert inside.size > 0.3 * v.size
    if mode == "mip":
        assert 200 < inside.max() <= 255
    if mode == "minip":
        assert inside.min() == 0  # every ray through the box meets air
    if mode == "xray":
        assert inside.max() > 1000
    if mode == "average":
        assert 0 < inside.mean() < 255
    path = img.save(tmp_path / f"engine-{mode}.png")
    from PIL import Image as PILImage

    assert PILImage.open(path).size == (128, 128)


def test_engine_default_mip_is_numpy_max(engine):
    img = voxray.render(engine, "mip", size=256, interpolation="nearest")
    assert np.array_equal(img.values, engine.data.max(axis=0).astype(np.float32))


@pytest.mark.parametrize("mode", voxray.MODES)
def test_engine_skipping_changes_no_pixel(engine, mode):
    cam = Camera(azimuth=-75, elevation=48)
    depth = mode in ("mip", "minip")
    a = voxray.render(engine, mode, camera=cam, size=96, depth=depth)
    b = voxray.render(engine, mode, camera=cam, size=96, depth=depth, skipping=False)
    assert np.array_equal(a.values, b.values)
    if depth:
        assert np.array_equal(a.depth, b.depth, equal_nan=True)


def test_engine_isosurface_against_scikit_image(engine):
    from scipy.spatial import cKDTree
    from skimage.measure import marching_cubes, mesh_surface_area

    mesh = voxray.isosurface(engine, 100)
    verts, faces, _, _ = marching_cubes(engine.data, 100)  # index space, (z, y, x)
    assert len(mesh.faces) == pytest.approx(len(faces), rel=0.05)
    s = mesh.stats()
    assert s.area == pytest.approx(mesh_surface_area(verts, faces), rel=0.01)
    inv = np.linalg.inv(engine.affine)
    ours = (np.c_[mesh.vertices, np.ones(len(mesh.vertices))] @ inv.T)[:, 2::-1]
    dist, _ = cKDTree(verts).query(ours)
    assert dist.max() < 0.01


def test_engine_dvr_skipping_changes_no_pixel(engine):
    tf = voxray.TransferFunction([(60, 0, 0, 0, 0), (100, 0.9, 0.6, 0.3, 0.05), (255, 1, 1, 1, 0.5)])
    cam = Camera(azimuth=30, elevation=20)
    a = voxray.render(engine, "dvr", camera=cam, size=96, transfer_function=tf, shade=True)
    b = voxray.render(engine, "dvr", camera=cam, size=96, transfer_function=tf, shade=True, skipping=False)
    # The bound; the skipped samples add exactly nothing, and only the grouping of the
    # eight-sample chunks' sums (which follow the runs of visible bricks) differs in rounding.
    assert a.values[..., 3].max() > 0.5
    assert np.abs(a.values - b.values).max() <= 1e-5


def _engine_renders(engine, execution) -> dict:
    """Engine's MIP, MinIP (with depths) and DVR renders under ``execution``."""
    out = {}
    for mode in ("mip", "minip"):
        for az, el in ((30, 20), (0, 0), (-120, -35)):
            img = voxray.render(engine, mode, camera=Camera(azimuth=az, elevation=el), size=80, depth=True,
                                execution=execution)
            out[f"{mode}{az}{el}"] = img.values
            out[f"{mode}{az}{el}depth"] = img.depth
    tf = voxray.TransferFunction([(0, 0, 0, 0, 0), (70, 0, 0, 0, 0), (90, 0.8, 0.5, 0.3, 0.3), (255, 1, 1, 1, 0.9)])
    for az, el in ((30, 20), (90, 0)):
        for shade in (False, True):
            img = voxray.render(engine, "dvr", camera=Camera(azimuth=az, elevation=el), size=80,
                                transfer_function=tf, shade=shade, execution=execution)
            out[f"dvr{az}{el}{shade}"] = img.values
    return out


def test_engine_by_ray_walk_and_by_brick_footprints_agree(engine):
    """Orthographic MIP and MinIP take the blocks best first, and DVR rays start at the first
    visible block found from the blocks' footprints; ``traversal="walk"`` walks each ray
    through the blocks instead (the path perspective cameras take). MIP and MinIP must be the
    plain loop's picture, depth included; DVR the walk's picture within float rounding (a ray
    that can stop soon takes its first samples from the first hit straight, grouping its
    chunks' sums otherwise than the walk does)."""
    from voxray import Execution

    walked = _engine_renders(engine, Execution(traversal="walk"))
    by_footprints = Execution(traversal="footprints")
    for mode in ("mip", "minip"):
        for az, el in ((30, 20), (0, 0), (-120, -35)):
            cam = Camera(azimuth=az, elevation=el)
            plain = voxray.render(engine, mode, camera=cam, size=80, depth=True, skipping=False)
            ordered = voxray.render(engine, mode, camera=cam, size=80, depth=True, execution=by_footprints)
            for got in (ordered.values, walked[f"{mode}{az}{el}"]):
                assert np.array_equal(got, plain.values), (mode, az, el)
            for got in (ordered.depth, walked[f"{mode}{az}{el}depth"]):
                assert np.array_equal(got, plain.depth, equal_nan=True), (mode, az, el)
    # DVR rays start at their first visible block: the same samples, so the same picture (but
    # for the rounding of sums grouped otherwise).
    tf = voxray.TransferFunction([(0, 0, 0, 0, 0), (70, 0, 0, 0, 0), (90, 0.8, 0.5, 0.3, 0.3), (255, 1, 1, 1, 0.9)])
    for az, el in ((30, 20), (90, 0)):
        for shade in (False, True):
            cam = Camera(azimuth=az, elevation=el)
            kw = dict(camera=cam, size=80, transfer_function=tf, shade=shade)
            ordered = voxray.render(engine, "dvr", execution=by_footprints, **kw).values
            assert ordered[..., 3].max() > 0.5
            assert np.abs(ordered - walked[f"dvr{az}{el}{shade}"]).max() < 1e-5, (az, el, shade)
            plain = voxray.render(engine, "dvr", skipping=False, **kw).values
            assert np.abs(ordered - plain).max() < 1e-5
    # Perspective rays always walk.
    cam = Camera(azimuth=40, elevation=25, projection="perspective", fov=35)
    a = voxray.render(engine, "mip", camera=cam, size=80, depth=True)
    b = voxray.render(engine, "mip", camera=cam, size=80, depth=True, skipping=False)
    assert np.array_equal(a.values, b.values) and np.array_equal(a.depth, b.depth, equal_nan=True)
