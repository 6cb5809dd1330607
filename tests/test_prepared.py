"""What a Volume's renders keep between them (the min/max bricks of empty-space skipping, and
MIP's and MinIP's cell bounds):
kept renders equal renders that skip nothing, a change in place followed by
``Volume.modified()`` is seen, and a Volume still pickles (Dask sends volumes to workers)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import voxray
from voxray import Camera, TransferFunction, Volume

TF = TransferFunction([(0, 0, 0, 0, 0), (60, 0, 0, 0, 0), (120, 0.9, 0.6, 0.3, 0.5), (255, 1, 1, 1, 0.9)])
CAM = Camera(azimuth=30, elevation=20)


def blobs(seed: int = 3) -> np.ndarray:
    """Two solid boxes in a noisy background, so that most bricks are empty and some are not."""
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 40, size=(40, 48, 56), dtype=np.uint8)
    a[8:20, 10:30, 12:40] = 200
    a[24:36, 30:44, 30:50] = 150
    return a


CASES = [
    ("dvr", dict(transfer_function=TF)),
    ("dvr", dict(transfer_function=TF, shade=True)),
    ("iso", dict(iso_level=100.0)),
    ("mip", {}),
    ("xray", {}),
]


def pixels(vol: Volume, mode: str, **kw) -> np.ndarray:
    return np.asarray(voxray.render(vol, mode, camera=CAM, size=64, threads=2, **kw).values, np.float64)


# MinIP too here (a bright box added in place, as below, would not change its picture).
@pytest.mark.parametrize("mode,kw", CASES + [("minip", {})])
def test_kept_bricks_render_what_no_skipping_renders(mode, kw):
    vol = Volume(blobs())
    first = pixels(vol, mode, **kw)
    assert vol._prepared().is_built, "the first render kept no bricks"
    second = pixels(vol, mode, **kw)
    plain = pixels(Volume(blobs()), mode, skipping=False, **kw)
    # Skipping on against off, as the DVR issue asks: equal within 1e-5 (MIP and the line
    # integral exactly or to rounding).
    assert np.abs(first - plain).max() <= 1e-5 * max(1.0, np.abs(plain).max())
    np.testing.assert_array_equal(first, second)


@pytest.mark.parametrize("mode,kw", CASES)
def test_a_change_in_place_is_seen_after_modified(mode, kw):
    arr = blobs()
    vol = Volume(arr)
    before = pixels(vol, mode, **kw)
    # Fill a region the kept bricks recorded as empty: a render still using them would skip it.
    arr[2:10, 34:46, 2:20] = 255
    vol.modified()
    after = pixels(vol, mode, **kw)
    plain = pixels(Volume(arr.copy()), mode, skipping=False, **kw)
    assert np.abs(after - plain).max() <= 1e-5 * max(1.0, np.abs(plain).max())
    assert np.abs(after - before).max() > 0.1, "the new box did not show"


def test_a_volume_uses_its_array_without_a_copy():
    # What makes `modified()` necessary: writes to the caller's array are the volume's voxels.
    arr = blobs()
    vol = Volume(arr)
    assert vol.data is arr


def test_a_volume_that_rendered_still_pickles():
    vol = Volume(blobs(), spacing=(2.0, 1.0, 1.0))
    want = pixels(vol, "dvr", transfer_function=TF)
    back = pickle.loads(pickle.dumps(vol))
    np.testing.assert_array_equal(back.data, vol.data)
    np.testing.assert_array_equal(pixels(back, "dvr", transfer_function=TF), want)


_CONCURRENT = r'''
import itertools, sys, threading
import numpy as np
import voxray
from voxray import Camera, TransferFunction, Volume

TF = TransferFunction([(0, 0, 0, 0, 0), (60, 0, 0, 0, 0), (120, 0.9, 0.6, 0.3, 0.5), (255, 1, 1, 1, 0.9)])
rng = np.random.default_rng(3)
arr = rng.integers(0, 40, size=(40, 48, 56), dtype=np.uint8)
arr[8:20, 10:30, 12:40] = 200
JOBS = {"mip": {}, "minip": {}, "xray": {}, "average": {}, "dvr": dict(transfer_function=TF, shade=True),
        "iso": dict(iso_level=100.0)}
threads = None if sys.argv[1] == "all" else int(sys.argv[1])

def px(vol, mode):
    return np.asarray(voxray.render(vol, mode, camera=Camera(azimuth=30, elevation=20), size=48, threads=threads,
                                    **JOBS[mode]).values)

alone = {m: px(Volume(arr.copy()), m) for m in JOBS}
for a, b in itertools.combinations_with_replacement(JOBS, 2):
    vol, out = Volume(arr.copy()), {}
    ts = [threading.Thread(target=lambda m=m, k=k: out.__setitem__(k, px(vol, m))) for k, m in enumerate((a, b))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for k, m in enumerate((a, b)):
        assert np.array_equal(out[k], alone[m]), (a, b, m)
print("ok")
'''


@pytest.mark.parametrize("threads", ["all", "2"])
def test_first_renders_of_one_volume_at_once_finish_for_every_mode_pair(threads):
    """Two Python threads rendering a fresh Volume at once, each the first to need its kept
    structures, deadlocked in the pool; in a subprocess, so a hang fails instead of freezing."""
    import subprocess
    import sys

    try:
        run = subprocess.run([sys.executable, "-c", _CONCURRENT, threads], capture_output=True, text=True,
                             timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("concurrent first renders did not finish in 120 s: deadlock")
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]
