"""Named colormaps for the float images (projections, slices), with window/level.

The tables come from the ``cmap`` package (matplotlib's definitions, without matplotlib).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from voxray._errors import ParameterError

__all__ = ["COLORMAPS", "colormap_table", "apply_colormap"]

#: Colormap names accepted everywhere (``grey`` is an alias of ``gray``).
COLORMAPS = ("gray", "viridis", "magma", "inferno", "hot", "bone")


@lru_cache(maxsize=None)
def colormap_table(name: str) -> np.ndarray:
    """The 256 x 3 uint8 table of colormap ``name``.

    Examples
    --------
    >>> from voxray.colormaps import colormap_table
    >>> colormap_table("gray")[255].tolist()
    [255, 255, 255]
    >>> colormap_table("viridis")[0].tolist()
    [68, 1, 84]
    """
    key = "gray" if name == "grey" else name
    if key not in COLORMAPS:
        raise ParameterError(f"invalid parameter `colormap`: must be one of {', '.join(COLORMAPS)}, got {name!r}")
    import cmap

    lut = cmap.Colormap(key).lut(256)[:, :3]
    table = np.floor(np.clip(lut, 0, 1) * 255 + 0.5).astype(np.uint8)
    table.flags.writeable = False
    return table


def apply_colormap(
    values: np.ndarray,
    colormap: str = "gray",
    window: float | None = None,
    level: float | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Map float values to RGB through a colormap, by window/level or the values' range.

    Parameters
    ----------
    values : (H, W) ndarray
        Raw values.
    colormap : {"gray", "viridis", "magma", "inferno", "hot", "bone"}
        The colormap.
    window, level : float, optional
        Map ``[level - window / 2, level + window / 2]`` onto the colormap; without them the
        finite range (over ``mask`` where given).
    mask : (H, W) bool ndarray, optional
        Pixels to take the automatic range from.

    Returns
    -------
    (H, W, 3) uint8 ndarray

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.colormaps import apply_colormap
    >>> apply_colormap(np.array([[0.0, 1.0]]), "hot")[0, 1].tolist()
    [255, 255, 255]
    """
    from voxray.image import to_uint8

    return colormap_table(colormap)[to_uint8(values, window, level, mask=mask)]
