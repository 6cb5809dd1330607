"""Distances, angles and region statistics in world units, against numpy over the voxel centres."""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray.measure import angle, distance, roi_stats


def _tilted_volume():
    rng = np.random.default_rng(3)
    data = rng.normal(100, 20, (20, 24, 28)).astype(np.float32)
    t = np.radians(25)
    direction = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    return voxray.Volume(data, spacing=(2.0, 0.5, 0.8), origin=(-5, 3, 7), direction=direction)


def _centres(vol):
    k, j, i = np.meshgrid(*(np.arange(n) for n in vol.shape), indexing="ij")
    return np.stack([i, j, k], axis=-1) @ vol.affine[:3, :3].T + vol.affine[:3, 3]


def test_sphere_and_box_statistics_are_those_of_the_voxel_centres_inside():
    vol = _tilted_volume()
    world = _centres(vol)
    centre, radius = vol.center + np.array([1.0, -2.0, 3.0]), 6.5
    inside = np.sum((world - centre) ** 2, axis=-1) <= radius**2
    s = roi_stats(vol, centre=centre, radius=radius)
    want = vol.data[inside].astype(np.float64)
    assert s["voxels"] == inside.sum() > 50
    assert s["volume"] == pytest.approx(inside.sum() * 2.0 * 0.5 * 0.8)
    assert s["mean"] == pytest.approx(want.mean()) and s["std"] == pytest.approx(want.std())
    assert (s["min"], s["max"]) == (float(want.min()), float(want.max()))
    box = (-2.0, 6.0, 4.0, 12.0, 10.0, 30.0)
    inside = np.all((world >= [box[0], box[2], box[4]]) & (world <= [box[1], box[3], box[5]]), axis=-1)
    s = roi_stats(vol, box=box)
    assert s["voxels"] == inside.sum() > 10
    assert s["mean"] == pytest.approx(vol.data[inside].astype(np.float64).mean())


def test_outside_the_volume_and_bad_regions():
    vol = _tilted_volume()
    assert roi_stats(vol, centre=(1e4, 0, 0), radius=1)["voxels"] == 0
    with pytest.raises(voxray.ParameterError, match="`roi`"):
        roi_stats(vol)
    with pytest.raises(voxray.ParameterError, match="`radius`"):
        roi_stats(vol, centre=(0, 0, 0), radius=-1)
    with pytest.raises(voxray.ParameterError, match="`box`"):
        roi_stats(vol, box=(1, 0, 0, 1, 0, 1))


def test_distance_and_angle():
    assert distance((1, 2, 3), (4, 6, 3)) == 5.0
    assert angle((2, 0, 0), (0, 0, 0), (1, 1, 0)) == pytest.approx(45.0)
    with pytest.raises(voxray.ParameterError, match="`vertex`"):
        angle((0, 0, 0), (0, 0, 0), (1, 0, 0))
