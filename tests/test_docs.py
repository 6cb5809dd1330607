"""Every docstring example runs and shows what it says."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "voxray",
    "voxray.volume",
    "voxray.camera",
    "voxray.render",
    "voxray.image",
    "voxray.phantoms",
    "voxray.io.load",
    "voxray.io.nifti",
    "voxray.io.paths",
    "voxray.io.compressed",
    "voxray.viewer.server",
    "voxray.cli",
    "voxray.mesh",
    "voxray.slicing",
    "voxray.contours",
    "voxray.transfer",
    "voxray.scene",
    "voxray._execution",
    "voxray.viewer.frames",
    "voxray.animation",
    "voxray.animation.paths",
    "voxray.animation.keyframes",
    "voxray.animation.encode",
    "voxray.figure",
    "voxray.measure",
    "voxray.labels",
    "voxray.layers",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
