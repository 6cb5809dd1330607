"""Movies: turntables, sweeps, keyframes, the encoders, fan-out, bounded memory and atomic output.

Oracles: ``voxray.render`` at each frame's camera (a frame is that render, bit-equal), PyAV and
Pillow decoding what was written (frame count, size, looping), and the angle arithmetic of a
turn.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import voxray
from voxray import Camera
from voxray.animation import frame_jobs, frames, render_frame
from voxray.cli import main
from voxray.scene import Scene

N = 12


@pytest.fixture(scope="module")
def orientation():
    return voxray.load("sample:orientation")


def _png_frames(folder: Path) -> list[np.ndarray]:
    names = sorted(folder.iterdir())
    assert [p.name for p in names] == [f"frame_{k:05d}.png" for k in range(len(names))]
    return [np.asarray(Image.open(p).convert("RGB")) for p in names]


def test_turntable_frames_are_renders_at_each_azimuth(orientation, tmp_path):
    out = tmp_path / "spin"
    assert main(["movie", "sample:orientation", "--turntable", str(N), "--size", "48", "--elevation", "20",
                 "-o", str(out), "-q"]) == 0
    got = _png_frames(out)
    assert len(got) == N
    # The window is the first frame's range, the same for every frame.
    first = voxray.render(orientation, "mip", camera=Camera(azimuth=0, elevation=20), size=48)
    lo, hi = float(first.values[first.hit].min()), float(first.values[first.hit].max())
    for k, frame in enumerate(got):
        az = k * 360 / N
        img = voxray.render(orientation, "mip", camera=Camera(azimuth=az, elevation=20), size=48)
        want = img.to_uint8(window=hi - lo, level=(hi + lo) / 2)
        assert np.array_equal(frame, np.repeat(want[..., None], 3, axis=2)), k
    # The turn joins up: one more step after the last frame is the first view again.
    assert (N - 1) * 360 / N + 360 / N == 360
    again = voxray.render(orientation, "mip", camera=Camera(azimuth=360, elevation=20), size=48)
    assert np.abs(again.values - first.values).max() <= 1e-4 * float(first.values.max())


def test_turntable_jobs_render_bit_equal_to_render(orientation):
    vol, size, jobs = frame_jobs(orientation, turntable=N, size=40, mode="dvr", transfer_function="grey",
                                 camera=Camera(elevation=-30))
    assert len(jobs) == N and size == (40, 40)
    for k, j in enumerate(jobs):
        want = voxray.render(orientation, "dvr", camera=Camera(azimuth=k * 360 / N, elevation=-30), size=40,
                             transfer_function="grey")
        assert np.array_equal(j.scene.render(volume=vol).values, want.values), k


def test_turntable_about_a_world_axis_turns_the_volume(orientation):
    _, _, jobs = frame_jobs(orientation, turntable=4, axis="x", size=32)
    for k, j in enumerate(jobs):
        want = voxray.render(orientation, "mip", camera=Camera(rotations=(90 * k, 0, 0)), size=32)
        assert np.array_equal(j.scene.render(volume=orientation).values, want.values)


def test_mp4_webm_and_gif_decode_to_every_frame(tmp_path):
    av = pytest.importorskip("av")
    for name in ("spin.mp4", "spin.webm"):
        path = tmp_path / name
        voxray.movie(voxray.load("sample:orientation"), path, turntable=N, size=(64, 48), mode="dvr",
                     transfer_function="grey")
        with av.open(str(path)) as c:
            decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
        assert len(decoded) == N, name
        assert decoded[0].shape == (48, 64, 3), name
        assert len({d.tobytes() for d in decoded}) > 1  # the frames move
    gif, folder = tmp_path / "spin.gif", tmp_path / "spin"
    for out in (gif, folder):
        voxray.movie(voxray.load("sample:orientation"), out, turntable=N, size=40, fps=10)
    im = Image.open(gif)
    assert im.n_frames == N and im.info["loop"] == 0 and im.info["duration"] == 100
    # A grey movie keeps its greys exactly (the palette is the 256 greys).
    for k, png in enumerate(_png_frames(folder)):
        im.seek(k)
        assert np.array_equal(np.asarray(im.convert("RGB")), png), k


def test_odd_sizes_are_padded_for_4_2_0_video(tmp_path):
    av = pytest.importorskip("av")
    path = tmp_path / "odd.mp4"
    voxray.movie(voxray.phantoms.ball(16), path, turntable=3, size=(33, 21))
    with av.open(str(path)) as c:
        f = next(c.decode(video=0))
    assert (f.width, f.height) == (34, 22)


def test_keyframes_between_two_scenes_90_degrees_apart(orientation, tmp_path):
    a = Scene(volume="sample:orientation", mode="dvr", size=(48, 48), camera={"view_width": 100.0},
              transfer_function={"preset": "grey"})
    b = a.with_(camera={"azimuth": 90.0, "view_width": 100.0})
    pa, pb = a.save(tmp_path / "a.json"), b.save(tmp_path / "b.json")
    vol, size, jobs = frame_jobs([pa, pb], frames=5)
    assert len(jobs) == 5
    mid = jobs[2].scene.render(volume=vol)
    want = a.with_(camera={"azimuth": 45.0, "view_width": 100.0}).render(volume=vol)
    assert np.abs(mid.values - want.values).max() <= 1e-5
    # A quarter of the way is 22.5 degrees (slerp turns at a constant rate).
    quarter = jobs[1].scene.render(volume=vol)
    want = a.with_(camera={"azimuth": 22.5, "view_width": 100.0}).render(volume=vol)
    assert np.abs(quarter.values - want.values).max() <= 1e-5
    # Frames on a keyframe render exactly as that scene.
    assert np.array_equal(jobs[0].scene.render(volume=vol).values, a.render(volume=vol).values)
    assert np.array_equal(jobs[-1].scene.render(volume=vol).values, b.render(volume=vol).values)


def test_keyframes_land_on_every_key_and_interpolate_what_matches(orientation):
    base = Scene(volume="sample:orientation", mode="mip", size=(32, 32), window=1.0, level=0.5)
    keys = [base, base.with_(camera={"azimuth": 60.0}, window=0.5, level=0.25),
            base.with_(camera={"azimuth": 60.0, "elevation": 40.0, "zoom": 2.0}, window=1.0, level=0.5)]
    _, _, jobs = frame_jobs(keys, frames=9)
    for k, key in enumerate(keys):
        assert np.array_equal(jobs[4 * k].scene.render(volume=orientation).values,
                              key.render(volume=orientation).values), k
    # Window/level follow the spline through the keys (between the first two keys, within them).
    w = [j.scene.window for j in jobs[:5]]
    assert w[0] == 1.0 and w[4] == 0.5 and all(0.5 <= x <= 1.0 for x in w) and w == sorted(w, reverse=True)
    # Transfer functions of the same shape blend point by point.
    from voxray.animation.keyframes import _tf_between

    ta = {"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]}
    tb = {"points": [[0, 0, 0, 0, 0], [1, 1, 0, 0, 0.5]]}
    half = _tf_between(ta, tb, 0.5)["points"][1]
    assert half == [1.0, 1.0, 0.5, 0.5, 0.75]
    assert _tf_between(ta, {"preset": "ct-bone"}, 0.4) is ta  # no match: the nearer key


def test_sweeps_and_moving_clip_plane(orientation):
    vol, _, jobs = frame_jobs(orientation, sweep="z")
    assert [j.slice_index for j in jobs] == list(range(orientation.shape[0]))
    from voxray.colormaps import apply_colormap
    from voxray.transfer import robust_range

    lo, hi = robust_range(orientation.data)
    frame = render_frame(vol, jobs[20], (0, 0), slice_window=(hi - lo, (hi + lo) / 2))
    sl = voxray.slice(orientation, axis="z", index=20)
    assert np.array_equal(frame, apply_colormap(sl.values, "gray", hi - lo, (hi + lo) / 2,
                                                mask=np.isfinite(sl.values)))
    _, _, jobs = frame_jobs(orientation, sweep="elevation", frames=5, sweep_range=(-60, 60))
    assert [j.scene.camera["elevation"] for j in jobs] == [-60, -30, 0, 30, 60]
    _, _, jobs = frame_jobs(orientation, clip="x", frames=4, size=32)
    xs = [j.scene.clip_planes[-1][0][0] for j in jobs]
    assert xs == sorted(xs) and len(set(xs)) == 4
    seen = [int((j.scene.render(volume=orientation).values > 0).sum()) for j in jobs]
    assert seen == sorted(seen, reverse=True) and seen[0] > seen[-1]  # less is left as the plane moves


def test_frames_fanned_out_equal_one_process(orientation):
    vol, size, jobs = frame_jobs(orientation, turntable=8, size=40, mode="dvr", transfer_function="grey")
    one = list(frames(vol, jobs, size))
    threaded = list(frames(vol, jobs, size, threads=2))
    assert all(np.array_equal(a, b) for a, b in zip(one, threaded)) and len(threaded) == 8
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            Client(c) as client:
        remote = list(frames(vol, jobs, size, client=client))
    assert all(np.array_equal(a, b) for a, b in zip(one, remote)) and len(remote) == 8


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_memory_stays_flat_over_500_frames(tmp_path):
    pytest.importorskip("av")
    if not Path("/proc/self/statm").exists():
        pytest.skip("no /proc here to read the resident memory from")
    seen = {}

    def progress(done, total):
        if done in (50, 500):
            seen[done] = _rss_mb()

    voxray.movie(voxray.phantoms.ball(32), tmp_path / "long.mp4", turntable=500, size=256, progress=progress,
                 quality=2)
    # 450 frames of 256 x 256 RGB are 85 MiB; kept frames would show as that much growth.
    assert seen[500] - seen[50] < 25, seen


def test_an_interrupted_movie_leaves_nothing(tmp_path):
    def stop(done, total):
        if done == 3:
            raise KeyboardInterrupt

    for name in ("cut.gif", "cut.mp4", "cut"):
        with pytest.raises(KeyboardInterrupt):
            voxray.movie(voxray.phantoms.ball(16), tmp_path / name, turntable=10, size=32, progress=stop)
        assert os.listdir(tmp_path) == [], name


def test_bad_movie_requests_say_what_is_wrong(tmp_path, capsys):
    ball = voxray.phantoms.ball(8)
    with pytest.raises(voxray.ParameterError, match="`output`.*not a movie"):
        voxray.movie(ball, tmp_path / "x.avi")
    with pytest.raises(voxray.ParameterError, match="`fps`"):
        voxray.movie(ball, tmp_path / "x.gif", fps=0)
    with pytest.raises(voxray.ParameterError, match="`quality`"):
        voxray.movie(ball, tmp_path / "x.gif", quality=11)
    with pytest.raises(voxray.ParameterError, match="give one of turntable, sweep and clip"):
        voxray.movie(ball, tmp_path / "x.gif", turntable=3, clip="x")
    with pytest.raises(voxray.ParameterError, match="`turntable`"):
        voxray.movie(ball, tmp_path / "x.gif", turntable=0)
    with pytest.raises(voxray.ParameterError, match="`mdoe`"):
        voxray.movie(ball, tmp_path / "x.gif", mdoe="dvr")
    with pytest.raises(voxray.ParameterError, match="orbit camera"):
        voxray.movie(ball, tmp_path / "x.gif", camera=Camera(eye=(0, 0, 50), target=(0, 0, 0)))
    assert os.listdir(tmp_path) == []
    assert main(["movie", "sample:ball", "sample:ball", "-o", str(tmp_path / "x.gif")]) == 2
    assert "give one volume" in capsys.readouterr().err
    assert main(["movie", "sample:ball", "--window", "3", "-o", str(tmp_path / "x.gif")]) == 2
    assert "--window and --level go together" in capsys.readouterr().err


def test_a_4d_series_reads_frame_by_frame_and_its_movie_shows_each(tmp_path, shared_data):
    import nibabel as nib

    from conftest import data_file

    path = data_file(shared_data, "pcasl.nii.gz")
    raw = nib.load(path)
    with pytest.raises(voxray.ReadError, match="a 4D series of 10 frames"):
        voxray.load(path)
    for k in (0, 7):
        vol = voxray.load(path, frame=k)
        np.testing.assert_array_equal(vol.data, np.asarray(raw.dataobj[..., k], np.float32).T)
    with pytest.raises(voxray.ReadError, match="frame 10 is not one of 0 to 9"):
        voxray.load(path, frame=10)
    out = tmp_path / "series"
    assert main(["movie", str(path), "--sweep", "time", "--size", "40", "-o", str(out), "-q"]) == 0
    got = _png_frames(out)
    assert len(got) == 10
    first = voxray.render(voxray.load(path, frame=0), "mip", size=40)
    lo, hi = float(first.values[first.hit].min()), float(first.values[first.hit].max())
    for k in (0, 4, 9):
        img = voxray.render(voxray.load(path, frame=k), "mip", size=40)
        want = img.to_uint8(window=hi - lo, level=(hi + lo) / 2)
        assert np.array_equal(got[k][..., 0], want), k
    assert not all(np.array_equal(got[0], g) for g in got[1:])  # the series changes
