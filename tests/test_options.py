"""One options schema: every render option is a keyword of ``voxray.render``, a key of scene
files and a flag of ``voxray render`` under one name, and each side has nothing else; the old
names still work, with a DeprecationWarning."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json

import numpy as np
import pytest

import voxray
from voxray.options import RENDER_OPTIONS
from voxray.scene import Scene

# What each side has beside the render options.
RENDER_ONLY = {"volume", "mode", "camera", "size", "mesh", "execution", "cancel", "level"}  # level: deprecated
SCENE_ONLY = {"volume", "mode", "size", "camera", "window", "level", "colormap", "layers", "blend"}


def _render_flags() -> dict[str, argparse.Action]:
    from voxray.cli import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {s: a for a in sub.choices["render"]._actions for s in a.option_strings}


def test_every_option_is_a_render_keyword_with_its_default_and_nothing_else_is():
    params = inspect.signature(voxray.render).parameters
    for o in RENDER_OPTIONS:
        assert o.name in params, o.name
        default = params[o.name].default
        assert default == o.default or (o.default == () and default == ()), (o.name, default, o.default)
    extra = set(params) - {o.name for o in RENDER_OPTIONS} - RENDER_ONLY
    assert not extra, f"render keywords missing from the schema: {sorted(extra)}"


def test_every_scene_option_is_a_scene_key_with_its_default_and_nothing_else_is():
    fields = {f.name: f for f in dataclasses.fields(Scene)}
    for o in RENDER_OPTIONS:
        if not o.scene:
            assert o.name not in fields, o.name
            continue
        assert o.name in fields, o.name
        f = fields[o.name]
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        if o.name == "transfer_function":
            assert default == {"preset": "auto"}
        elif o.name == "clip_planes":
            assert list(default) == list(o.default)
        else:
            assert default == o.default, (o.name, default, o.default)
    extra = set(fields) - {o.name for o in RENDER_OPTIONS} - SCENE_ONLY
    assert not extra, f"scene keys missing from the schema: {sorted(extra)}"


def test_every_cli_option_is_a_flag_of_voxray_render():
    flags = _render_flags()
    for o in RENDER_OPTIONS:
        if o.cli is not None:
            assert o.flag in flags, o.flag
            assert o.flag == "--" + (o.name[:-1] if o.repeat else o.name).replace("_", "-")
        else:
            assert "--" + o.name.replace("_", "-") not in flags, o.name
    # Nothing the schema lists twice under another name (the old split of iso and window level).
    assert "--iso-level" in flags and flags["--level"].help.startswith("PNG window centre")


def test_a_scene_with_every_option_set_renders_as_the_api_and_the_cli(tmp_path):
    """Every scene key reaches the render: a scene with each option changed from its default
    gives the picture of voxray.render with those keywords, and so does voxray render with
    the flags."""
    vol = voxray.phantoms.ball(24)
    path = tmp_path / "ball.nii.gz"
    voxray.io.save(vol, path)
    vol = voxray.load(path)
    values = {"step": 0.37, "interpolation": "nearest", "jitter": 5, "skipping": False,
              "clip_planes": [((12.0, 12.0, 12.0), (1.0, 0.2, 0.0))], "crop": (0.0, 20.0, 0.0, 30.0, 0.0, 30.0),
              "shade": True, "light": (1.0, 2.0, -3.0), "lighting": (0.1, 0.5, 0.6, 8.0), "preintegrate": False,
              "iso_level": 0.4, "color": (0.2, 0.9, 0.5), "early_stop": 0.9, "box": False}
    for mode in ("dvr", "iso"):
        kw = {k: v for k, v in values.items() if not (mode == "iso" and k in ("preintegrate",))}
        want = voxray.render(vol, mode, size=40, **kw).values
        scene = Scene(volume=str(path), mode=mode, size=(40, 40),
                      **{k: (list(map(list, v)) if k == "clip_planes" else v) for k, v in kw.items()})
        again = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
        np.testing.assert_array_equal(again.render().values, want)
        # The CLI with the same flags, to a raw float file.
        from voxray.cli import main

        out = tmp_path / f"{mode}.npy"
        args = ["render", str(path), "--mode", mode, "--size", "40", "-q", "-o", str(out), "--step", "0.37",
                "--interpolation", "nearest", "--jitter", "5", "--clip-plane", "12,12,12,1,0.2,0",
                "--crop", "0,20,0,30,0,30", "--shade", "--light", "1,2,-3", "--lighting", "0.1,0.5,0.6,8",
                "--iso-level", "0.4", "--color", "0.2,0.9,0.5", "--early-stop", "0.9"]
        cli_kw = {k: v for k, v in kw.items() if k != "skipping"}
        assert main(args) == 0
        np.testing.assert_array_equal(np.load(out), voxray.render(vol, mode, size=40, **cli_kw).values)


def test_old_names_warn_and_still_work(tmp_path):
    ball = voxray.phantoms.ball(16)
    new = voxray.render(ball, "iso", size=16, iso_level=0.5).values
    with pytest.warns(DeprecationWarning, match="'level' is deprecated: use 'iso_level'"):
        old = voxray.render(ball, "iso", size=16, level=0.5).values
    np.testing.assert_array_equal(old, new)
    with pytest.warns(DeprecationWarning, match="use 'iso_level'"):
        assert len(voxray.isosurface(ball, level=0.5).faces) == len(voxray.isosurface(ball, 0.5).faces)
    mesh = voxray.isosurface(ball, 0.5)
    with pytest.warns(DeprecationWarning, match="use 'lighting'"):
        a = voxray.render_mesh(mesh, size=16, ambient=0.3).rgba
    np.testing.assert_array_equal(a, voxray.render_mesh(mesh, size=16, lighting=(0.3, 0.75, 0.25, 40.0)).rgba)
    from voxray.cli import main

    with pytest.warns(DeprecationWarning, match="--iso-level"):
        assert main(["render", "sample:ball", "--mode", "iso", "--level", "0.5", "--size", "16", "-q",
                     "-o", str(tmp_path / "a.npy")]) == 0
    assert main(["render", "sample:ball", "--mode", "iso", "--iso-level", "0.5", "--size", "16", "-q",
                 "-o", str(tmp_path / "b.npy")]) == 0
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))
    with pytest.warns(DeprecationWarning, match="--iso-level"):
        assert main(["mesh", "sample:ball", "--level", "0.5", "-q", "-o", str(tmp_path / "m.ply")]) == 0
