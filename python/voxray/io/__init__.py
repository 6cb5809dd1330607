"""Reading volumes: one entry point, :func:`load`, dispatching on the name and the content."""

from voxray.io.load import DEFAULT_MAX_VOXELS, channel_count, format_of, frame_count, load
from voxray.io.save import save

__all__ = ["load", "save", "channel_count", "frame_count", "format_of", "DEFAULT_MAX_VOXELS"]
