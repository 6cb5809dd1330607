"""Reading volumes: one entry point, :func:`load`, dispatching on the name and the content."""

from voxray.io.load import DEFAULT_MAX_VOXELS, load

__all__ = ["load", "DEFAULT_MAX_VOXELS"]
