"""Every fast path gives the plain ray walk's picture, on the volumes and views of the
benchmark matrix (benchmarks/bench_matrix.py) at a small image size.

The plain walk is the reference nobody tuned: portable kernels, every ray walking the volume's
blocks in ray order, no padded copy and no empty-space skipping. The fast side is what a user
gets by default: vector kernels, brick footprints or cell bounds where the render plan picks
them, the padded copy, skipping. MIP, MinIP, X-ray and average must be bit-equal (the same
samples summed in the same order); DVR and iso within float rounding (chunk sums grouped by the
runs of visible bricks).
"""

from __future__ import annotations

import numpy as np
import pytest

import voxray
from voxray import Camera, Execution, TransferFunction, phantoms

from conftest import data_file

VIEWS = {"oblique": (30, 20), "front": (0, 0), "side": (90, 0), "below": (0, -90)}
EXACT_MODES = ("mip", "minip", "xray", "average")
PLAIN = Execution(kernels="portable", traversal="walk", padded=False)
SIZE = 40


def _load(name: str, shared) -> voxray.Volume:
    if name == "ct-body":
        return phantoms.ct_body((40, 64, 64))
    if name == "specimen":
        return phantoms.specimen((24, 96, 96))
    files = {"engine": "engine.nii.gz", "mr-head": "dicom-mr-head", "CT_AVM": "CT_AVM.nii.gz",
             "heptane": "heptane.nii.gz"}
    return voxray.load(data_file(shared, files[name]))


@pytest.fixture(scope="module", params=["engine", "mr-head", "CT_AVM", "heptane", "ct-body", "specimen"])
def volume(request):
    name = request.param
    shared = None
    if name not in ("ct-body", "specimen"):
        shared = request.getfixturevalue("shared_data")
    return name, _load(name, shared)


def _ramp(vol: voxray.Volume, peak: float) -> TransferFunction:
    """An opacity ramp over the upper part of the volume's values (the object, not the air)."""
    lo, hi = float(np.nanmin(vol.data)), float(np.nanmax(vol.data))
    a, b = lo + 0.3 * (hi - lo), lo + 0.6 * (hi - lo)
    return TransferFunction([(lo, 0, 0, 0, 0), (a, 0, 0, 0, 0), (b, 0.9, 0.6, 0.3, peak), (hi, 1, 1, 1, peak)])


@pytest.mark.parametrize("view", list(VIEWS))
def test_projections_equal_the_plain_walk(volume, view):
    name, vol = volume
    cam = Camera(azimuth=VIEWS[view][0], elevation=VIEWS[view][1])
    for mode in EXACT_MODES:
        depth = mode in ("mip", "minip")
        fast = voxray.render(vol, mode, camera=cam, size=SIZE, depth=depth)
        plain = voxray.render(vol, mode, camera=cam, size=SIZE, depth=depth, skipping=False, execution=PLAIN)
        if mode != "minip":  # (a MinIP over air at 0 is 0 everywhere; its depths are compared)
            assert np.ptp(plain.values) > 0, (name, view, mode)  # the view shows something
        assert np.array_equal(fast.values, plain.values), (name, view, mode)
        if depth:
            assert np.array_equal(fast.depth, plain.depth, equal_nan=True), (name, view, mode)


@pytest.mark.parametrize("view", list(VIEWS))
def test_dvr_and_iso_equal_the_plain_walk_within_rounding(volume, view):
    name, vol = volume
    cam = Camera(azimuth=VIEWS[view][0], elevation=VIEWS[view][1])
    for peak, shade in ((0.6, False), (0.02, False), (0.6, True)):
        tf = _ramp(vol, peak)
        fast = voxray.render(vol, "dvr", camera=cam, size=SIZE, transfer_function=tf, shade=shade)
        plain = voxray.render(vol, "dvr", camera=cam, size=SIZE, transfer_function=tf, shade=shade,
                              skipping=False, execution=PLAIN)
        assert plain.values[..., 3].max() > 0.01, (name, view, peak)
        assert np.abs(fast.values - plain.values).max() <= 1e-5, (name, view, peak, shade)
    lo, hi = float(np.nanmin(vol.data)), float(np.nanmax(vol.data))
    level = lo + 0.45 * (hi - lo)
    fast = voxray.render(vol, "iso", camera=cam, size=SIZE, iso_level=level)
    plain = voxray.render(vol, "iso", camera=cam, size=SIZE, iso_level=level, skipping=False, execution=PLAIN)
    assert np.ptp(plain.values) > 0, (name, view)
    assert np.abs(fast.values - plain.values).max() <= 1e-4, (name, view)
