"""Scene files: round trip, validation, and `voxray render --scene` against the API."""

from __future__ import annotations

import json

import numpy as np
import pytest

import voxray
from voxray.scene import Scene, load_scene

from test_errors import run_cli


def test_a_scene_round_trips_and_renders_what_the_api_renders(tmp_path):
    s = Scene(volume="sample:ball", mode="dvr", size=(48, 40), camera={"azimuth": 30, "elevation": 20, "zoom": 1.2},
              transfer_function={"points": [[0, 0, 0, 0, 0], [1, 1, 0.5, 0.2, 0.3]]}, shade=True, light=(1, 0, -1),
              clip_planes=[[[31.5, 31.5, 31.5], [1, 0, 0]]], crop=(0, 64, 0, 64, 10, 50), background=(0.1, 0.2, 0.3))
    path = s.save(tmp_path / "s.json")
    back = load_scene(path)
    assert json.loads(json.dumps(back.to_dict())) == json.loads(path.read_text())
    img = back.render()
    direct = voxray.render(voxray.phantoms.ball(64), "dvr", size=(48, 40),
                           camera=voxray.Camera(azimuth=30, elevation=20, zoom=1.2),
                           transfer_function=voxray.TransferFunction([(0, 0, 0, 0, 0), (1, 1, 0.5, 0.2, 0.3)]),
                           shade=True, light=(1, 0, -1), clip_planes=[((31.5, 31.5, 31.5), (1, 0, 0))],
                           crop=(0, 64, 0, 64, 10, 50))
    assert np.array_equal(img.values, direct.values)
    assert img.to_uint8()[0, 0].tolist() == [26, 51, 77]  # the background, written over


def test_render_scene_from_the_shell_with_a_size_and_a_relative_volume(tmp_path):
    from PIL import Image as PILImage
    from voxray.io import save

    save(voxray.phantoms.ellipsoid(24), tmp_path / "e.nii.gz")
    (tmp_path / "scenes").mkdir()
    scene = {"voxray_scene": 1, "volume": "../e.nii.gz", "mode": "mip", "size": [20, 20], "colormap": "hot",
             "window": 1.0, "level": 0.5}
    (tmp_path / "scenes" / "s.json").write_text(json.dumps(scene))
    r = run_cli("render", "--scene", str(tmp_path / "scenes" / "s.json"), "--size", "64x32", "-o", str(tmp_path / "o.png"))
    assert r.returncode == 0, r.stderr
    img = np.asarray(PILImage.open(tmp_path / "o.png"))
    assert img.shape == (32, 64, 3)
    ref = voxray.render(voxray.load(tmp_path / "e.nii.gz"), "mip", size=(64, 32))
    assert np.array_equal(img, ref.to_uint8(window=1.0, level=0.5, colormap="hot"))


@pytest.mark.parametrize(
    "content, problem",
    [
        ('{"volume": "sample:ball", "mdoe": "mip"}', "`scene.mdoe`: unknown key"),
        ('{"mode": "mip"}', "`scene.volume`: missing"),
        ('{"volume": "sample:ball", "voxray_scene": 7}', "version 7 is not supported"),
        ('{"volume": "sample:ball", "camera": {"azimut": 3}}', "`scene.camera`: unknown key 'azimut'"),
        ('{"volume": "sample:ball", "transfer_function": {"colours": []}}', "`scene.transfer_function`"),
        ("[1, 2", "not JSON"),
    ],
)
def test_a_bad_scene_file_gets_one_line(tmp_path, content, problem):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(voxray.ReadError, match=problem):
        load_scene(path)
    r = run_cli("render", "--scene", str(path), "-o", str(tmp_path / "x.png"))
    assert r.returncode != 0 and "bad.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


def test_render_needs_an_input_or_a_scene(tmp_path):
    r = run_cli("render", "-o", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "give an input volume or --scene" in r.stderr
    (tmp_path / "s.json").write_text('{"volume": "sample:ball"}')
    r = run_cli("render", "sample:ball", "--scene", str(tmp_path / "s.json"), "-o", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "--scene names its own volume" in r.stderr


def test_a_scene_file_finds_its_volume_from_anywhere(tmp_path):
    """The issue's case: ``cp scene.json ~/Downloads && cd ~/Downloads && voxray render --scene
    scene.json`` (the absolute path), and a folder moved with its scene (the relative one)."""
    import os
    import shutil
    import subprocess
    import sys

    from voxray.io import save

    work = tmp_path / "work"
    work.mkdir()
    save(voxray.phantoms.ellipsoid(20), work / "e.nii.gz")
    path = Scene(volume=str(work / "e.nii.gz"), mode="mip", size=(16, 16)).save(work / "scene.json")
    stored = json.loads(path.read_text())
    assert stored["volume"] == str((work / "e.nii.gz").resolve()) and stored["volume_relative"] == "e.nii.gz"
    want = voxray.render(voxray.load(work / "e.nii.gz"), "mip", size=16).values

    downloads = tmp_path / "Downloads"
    downloads.mkdir()
    shutil.copy(path, downloads / "scene.json")
    r = subprocess.run([sys.executable, "-m", "voxray.cli", "render", "--scene", "scene.json", "-o", "p.npy"],
                       cwd=downloads, capture_output=True, text=True, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(np.load(downloads / "p.npy"), want)

    moved = tmp_path / "moved"
    shutil.move(str(work), moved)  # the absolute path is gone; the relative one is beside the scene
    assert np.array_equal(load_scene(moved / "scene.json").render().values, want)

    with pytest.raises(voxray.ReadError, match="not found: tried .*Downloads.*e.nii.gz' and '.*work.*e.nii.gz'"):
        load_scene(downloads / "scene.json")
