"""Channels: the one rule every reader follows for an image with a channel axis (OME-Zarr
``c``, OME-TIFF channels and RGB samples, multi-component NRRD and MetaImage, RGB(A) and 4D
NIfTI read as channels).

A reader that finds a channel axis of more than one entry reads the entry ``channel`` asks
for; without ``channel`` it refuses in one line that says how many there are, so a file is
never read as something it is not. :func:`voxray.io.load.channel_count` tells how many a file holds.
"""

from __future__ import annotations

import numpy as np

from voxray._errors import ReadError

__all__ = ["pick_channel", "check_channel", "no_channels"]


def check_channel(name: str, channel, count: int) -> int:
    """``channel`` as an index into ``count`` channels, or a one-line error naming the file.

    Examples
    --------
    >>> from voxray.io.channels import check_channel
    >>> check_channel("cells.ome.tif", 1, 3)
    1
    >>> check_channel("cells.ome.tif", None, 3)
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read 'cells.ome.tif': 3 channels; read one with channel=C (--channel C, 0 to 2)
    """
    if channel is None:
        raise ReadError(f"cannot read {name!r}: {count} channels; read one with channel=C (--channel C, 0 to "
                        f"{count - 1})")
    if isinstance(channel, bool) or not isinstance(channel, (int, np.integer)) or not 0 <= channel < count:
        raise ReadError(f"cannot read {name!r}: channel {channel!r} is not one of 0 to {count - 1}")
    return int(channel)


def pick_channel(name: str, data: np.ndarray, axis: int, channel) -> np.ndarray:
    """Entry ``channel`` of ``data`` along ``axis``, C-contiguous (see :func:`check_channel`)."""
    c = check_channel(name, channel, data.shape[axis])
    return np.ascontiguousarray(np.take(data, c, axis=axis))


def no_channels(name: str, channel) -> None:
    """Refuse ``channel`` (other than 0) for a file of one channel."""
    if channel not in (None, 0):
        raise ReadError(f"cannot read {name!r}: channel {channel!r} of an image of one channel (channel 0)")
