"""The exceptions of voxray, declared once; the compiled core raises these too."""

from __future__ import annotations

__all__ = ["VoxrayError", "ParameterError", "VolumeError", "LimitError", "ReadError", "CancelledError"]


class VoxrayError(Exception):
    """Base of every error voxray raises on purpose. Its message is one line (a file's own
    text quoted in it, a header line say, cannot break it) of at most 600 characters."""

    def __init__(self, message: object = "", *args) -> None:
        text = " ".join(str(message).split())
        if len(text) > 600:
            text = text[:597] + "..."
        super().__init__(text, *args)


class ParameterError(VoxrayError, ValueError):
    """A parameter is outside what is allowed; the message names it and what is allowed."""


class VolumeError(VoxrayError, ValueError):
    """The volume's grid or geometry cannot be used (zero dimension, bad spacing, ...)."""


class LimitError(VoxrayError):
    """A request exceeds a size limit that protects the machine."""


class ReadError(VoxrayError):
    """A file cannot be read; the message names the file and what is wrong with it."""


class CancelledError(VoxrayError):
    """A render was cancelled (:class:`voxray.Cancel`) while it ran."""
