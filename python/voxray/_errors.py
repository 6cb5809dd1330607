"""The exceptions of voxray, declared once; the compiled core raises these too."""

from __future__ import annotations

__all__ = ["VoxrayError", "ParameterError", "VolumeError", "LimitError", "ReadError"]


class VoxrayError(Exception):
    """Base of every error voxray raises on purpose."""


class ParameterError(VoxrayError, ValueError):
    """A parameter is outside what is allowed; the message names it and what is allowed."""


class VolumeError(VoxrayError, ValueError):
    """The volume's grid or geometry cannot be used (zero dimension, bad spacing, ...)."""


class LimitError(VoxrayError):
    """A request exceeds a size limit that protects the machine."""


class ReadError(VoxrayError):
    """A file cannot be read; the message names the file and what is wrong with it."""
