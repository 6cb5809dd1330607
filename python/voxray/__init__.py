"""voxray: volume visualization on CPU cores.

Quick start
-----------
>>> import voxray
>>> vol = voxray.load("sample:shepp-logan")
>>> img = voxray.render(vol, "mip", camera=voxray.Camera(azimuth=30, elevation=20), size=128)
>>> img.values.shape
(128, 128)

Arrays are indexed ``[z, y, x]``; world coordinates are ``(x, y, z)``. See
``docs/conventions.md`` for the camera and sampling conventions.
"""

from voxray import phantoms
from voxray._errors import CancelledError, LimitError, ParameterError, ReadError, VolumeError, VoxrayError
from voxray._execution import Execution
from voxray.camera import Camera
from voxray.cancel import Cancel
from voxray.contours import Contour, contours
from voxray.animation import movie
from voxray.image import Image, over
from voxray.io import load
from voxray.layers import Layer, render_layers
from voxray.mesh import Mesh, isosurface, render_mesh
from voxray.notebook import show
from voxray.render import MODES, render
from voxray.slicing import Slice
from voxray.transfer import TransferFunction, TransferFunction2D, load_transfer_function
from voxray.slicing import slice_volume as slice  # noqa: A001 (the public name, as in the docs)
from voxray.volume import Volume

__all__ = [
    "Camera",
    "Cancel",
    "CancelledError",
    "Contour",
    "Execution",
    "Image",
    "Layer",
    "LimitError",
    "Mesh",
    "MODES",
    "ParameterError",
    "ReadError",
    "Slice",
    "TransferFunction",
    "TransferFunction2D",
    "load_transfer_function",
    "over",
    "Volume",
    "VolumeError",
    "VoxrayError",
    "contours",
    "isosurface",
    "load",
    "movie",
    "phantoms",
    "render",
    "render_layers",
    "render_mesh",
    "show",
    "slice",
]

__version__ = "0.1.0"
