"""Every bad input gets a clear error naming what is wrong, through the API and the CLI."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import voxray
from voxray import Camera, ParameterError, ReadError, Volume, VolumeError, VoxrayError


@pytest.fixture(scope="module")
def ball():
    return voxray.phantoms.ball(16)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mode": "mpi"}, r"`mode`: must be one of xray, mip, minip, average, dvr, iso, got 'mpi'"),
        ({"size": 0}, r"`size`"),
        ({"size": (10, -3)}, r"`size`"),
        ({"size": (16384, 16384)}, r"`size`: 16384x16384 is 268435456 pixels, above the limit"),
        ({"step": 0}, r"`step`: must be finite and positive"),
        ({"step": -1.0}, r"`step`"),
        ({"step": float("nan")}, r"`step`"),
        ({"step": 1e-9}, r"`step`: .* samples along the volume's diagonal"),
        ({"interpolation": "cubic"}, r"`interpolation`: must be one of nearest, trilinear"),
        ({"threads": 0}, r"`threads`"),
        ({"mode": "xray", "depth": True}, r"`depth`"),
        ({"background": float("inf")}, r"`background`"),
        ({"jitter": -1}, r"`jitter`"),
    ],
)
def test_bad_render_parameters(ball, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        voxray.render(ball, **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"azimuth": float("nan")}, r"`azimuth`: must be finite"),
        ({"elevation": float("inf")}, r"`elevation`"),
        ({"roll": "left"}, r"`roll`: must be a number"),
        ({"zoom": 0}, r"`zoom`"),
        ({"fov": 180}, r"`fov`"),
        ({"projection": "fisheye"}, r"`projection`"),
        ({"view_width": -2}, r"`view_width`"),
        ({"rotations": (1, 2)}, r"`rotations`"),
    ],
)
def test_bad_camera_parameters(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Camera(**kwargs)


def test_degenerate_look_at_is_refused_by_the_core(ball):
    c = ball.center
    with pytest.raises(ParameterError, match="`up`"):
        voxray.render(ball, camera=Camera.look_at(c + (0, 0, 50), c, (0, 0, 1)))
    with pytest.raises(ParameterError, match="`eye`"):
        voxray.render(ball, camera=Camera.look_at(c, c, (0, 1, 0)))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Volume(np.zeros((0, 4, 4), np.uint8)), "dimension along z is zero"),
        (lambda: Volume(np.zeros((4, 4), np.uint8)), "must be 3D"),
        (lambda: Volume(np.zeros((4, 4, 4)), spacing=(1, 0, 1)), "spacing along y must be finite and positive"),
        (lambda: Volume(np.zeros((4, 4, 4)), spacing=(1, 1, float("nan"))), "spacing along x"),
        (lambda: Volume(np.zeros((4, 4, 4)), direction=[[1, 0, 0], [1, 0, 0], [0, 0, 1]]), "singular"),
        (lambda: Volume(np.zeros((4, 4, 4)), origin=(0, float("inf"), 0)), "origin must be finite"),
        (lambda: Volume(np.zeros((4, 4, 4), complex)), "not supported"),
    ],
)
def test_bad_volumes(make, match):
    with pytest.raises(VolumeError, match=match):
        make()


def test_errors_share_one_base_and_parameter_errors_are_value_errors():
    assert issubclass(ParameterError, VoxrayError) and issubclass(ParameterError, ValueError)
    assert issubclass(ReadError, VoxrayError)


def test_a_rust_panic_arrives_as_voxray_error():
    from voxray import _core

    with pytest.raises(VoxrayError, match="internal error in voxray-core: deliberate test panic"):
        _core._panic_for_tests()


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ReadError, match=r"cannot read '.*nope\.nii': no such file"):
        voxray.load(tmp_path / "nope.nii")
    bad = tmp_path / "bad.nii.gz"
    bad.write_bytes(b"this is not gzip")
    with pytest.raises(ReadError, match=r"bad\.nii\.gz.*not a readable NIfTI"):
        voxray.load(bad)
    odd = tmp_path / "scan.xyz"
    odd.write_bytes(b"\x00" * 400)
    with pytest.raises(ReadError, match="unknown file type"):
        voxray.load(odd)
    with pytest.raises(ReadError, match="the folder holds no DICOM, TIFF or PNG slices"):
        voxray.load(tmp_path)
    with pytest.raises(ParameterError, match="unknown sample 'teapot'"):
        voxray.load("sample:teapot")


def test_save_to_bad_places_leaves_nothing(tmp_path):
    img = voxray.render(voxray.phantoms.ball(8), size=8)
    with pytest.raises(ParameterError, match="file type '.bmp'"):
        img.save(tmp_path / "x.bmp")
    with pytest.raises(ParameterError, match="does not exist"):
        img.save(tmp_path / "no" / "x.png")
    assert list(tmp_path.iterdir()) == []


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "voxray.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


@pytest.mark.parametrize(
    "args, match",
    [
        (["render", "sample:ball", "--mode", "mpi"], "invalid choice: 'mpi'"),
        (["render", "sample:ball", "--size", "0"], "`size`"),
        (["render", "sample:ball", "--size", "big"], "--size must be N or WxH"),
        (["render", "sample:ball", "--step", "0"], "`step`"),
        (["render", "sample:ball", "--step", "-1"], "`step`"),
        (["render", "sample:ball", "--azimuth", "nan"], "`azimuth`: must be finite"),
        (["render", "missing.nii.gz"], "cannot read 'missing.nii.gz': no such file"),
        (["render", "garbage.nii"], "garbage.nii"),
        (["render", "sample:ball", "--eye", "1,2"], "--eye must be 3 comma-separated numbers"),
        (["render", "sample:ball", "--window", "10"], "--window and --level go together"),
        (["info", "missing.nii"], "no such file"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_cli_errors_are_one_line_and_leave_no_output(tmp_path, args, match):
    (tmp_path / "garbage.nii").write_bytes(b"\x01" * 500)
    if args[0] == "render":
        args = args + ["-o", "out.png"]
    r = run_cli(*args, cwd=tmp_path)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("voxray: error: ")
    assert match in lines[0]
    assert "Traceback" not in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["garbage.nii"]


def test_cli_debug_shows_the_traceback(tmp_path):
    r = run_cli("--debug", "info", "missing.nii", cwd=tmp_path)
    assert r.returncode != 0 and "Traceback" in r.stderr
