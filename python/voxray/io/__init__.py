"""Reading volumes: one entry point, :func:`load`, dispatching on the name and the content."""

from voxray.io.load import DEFAULT_MAX_VOXELS, format_of, load
from voxray.io.save import save

__all__ = ["load", "save", "format_of", "DEFAULT_MAX_VOXELS"]
