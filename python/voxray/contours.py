"""Contour lines on slices (marching squares in the core), and SVG / GeoJSON output."""

from __future__ import annotations

import base64
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError

__all__ = ["Contour", "contours", "save_contours", "CONTOUR_SUFFIXES"]

#: File types :func:`save_contours` writes.
CONTOUR_SUFFIXES = (".svg", ".geojson", ".json")


@dataclass
class Contour:
    """One contour line.

    Attributes
    ----------
    level : float
        The level it traces.
    points : (N, 2) ndarray
        ``(row, col)`` pixel coordinates (pixel centres are at whole numbers).
    closed : bool
        Whether the line closes on itself (the first point is not repeated).
    world : (N, 3) ndarray or None
        World ``(x, y, z)`` of the points, when traced on a :class:`voxray.Slice`.
    """

    level: float
    points: np.ndarray
    closed: bool
    world: np.ndarray | None = None


def contours(image, levels: float | Sequence[float]) -> list[Contour]:
    """Contour lines of a slice or a 2D array at one or several levels.

    Marching squares with the asymptotic decider at saddles; segments joined into open and
    closed polylines; points linearly interpolated on the edges between pixel centres.

    Parameters
    ----------
    image : Slice or (H, W) array_like
        What to trace. For a :class:`voxray.Slice` the lines also get world coordinates.
    levels : float or sequence of float
        The levels.

    Returns
    -------
    list of Contour
        By level, then in the order the lines start along the rows.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> r = np.hypot(*np.mgrid[-10:11, -10:11])
    >>> [c.closed for c in voxray.contours(r, 5.0)]
    [True]
    """
    from voxray import _core
    from voxray.slicing import Slice

    sl = image if isinstance(image, Slice) else None
    arr = np.ascontiguousarray(sl.values if sl is not None else image, dtype=np.float32)
    if arr.ndim != 2:
        raise ParameterError(f"invalid parameter `image`: must be 2D, got shape {arr.shape}")
    lv = [levels] if np.isscalar(levels) else list(levels)  # type: ignore[list-item]
    if not lv:
        raise ParameterError("invalid parameter `levels`: give at least one level")
    out = []
    for level in lv:
        level = float(level)
        if not np.isfinite(level):
            raise ParameterError(f"invalid parameter `levels`: must be finite, got {level}")
        for pts, closed in _core.contours(arr, level):
            world = None
            if sl is not None:
                world = np.array([sl.world(r, c) for r, c in pts]) if len(pts) else np.zeros((0, 3))
            out.append(Contour(level, pts, closed, world))
    return out


def save_contours(path: str | os.PathLike, lines: list[Contour], image=None) -> Path:
    """Write contour lines as SVG (over the slice image, when given) or GeoJSON.

    SVG coordinates are pixels with the image's top-left corner at 0 (pixel centres at
    ``col + 0.5, row + 0.5``); GeoJSON has one Feature per line, a LineString or a Polygon
    for closed lines, in world ``(x, y, z)`` when the lines carry world coordinates and in
    ``(col, row)`` otherwise, with the level in its properties.

    Examples
    --------
    >>> import os, tempfile, numpy as np, voxray
    >>> from voxray.contours import save_contours
    >>> lines = voxray.contours(np.hypot(*np.mgrid[-5:6, -5:6]), 3.0)
    >>> save_contours(os.path.join(tempfile.mkdtemp(), "c.svg"), lines).suffix
    '.svg'
    """
    from voxray.image import atomic_write

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CONTOUR_SUFFIXES:
        raise ParameterError(f"invalid parameter `output`: contour file type {suffix or '(none)'!r} "
                             f"is not one of {', '.join(CONTOUR_SUFFIXES)}")
    if suffix == ".svg":
        text = _svg(lines, image)
    else:
        feats = []
        for c in lines:
            coords = (c.world if c.world is not None else c.points[:, ::-1]).tolist()
            if c.closed and coords:
                geom = {"type": "Polygon", "coordinates": [coords + [coords[0]]]}
            else:
                geom = {"type": "LineString", "coordinates": coords}
            feats.append({"type": "Feature", "geometry": geom, "properties": {"level": c.level, "closed": c.closed}})
        text = json.dumps({"type": "FeatureCollection", "features": feats})
    return atomic_write(path, lambda f: f.write(text.encode()))


def _svg(lines: list[Contour], image) -> str:
    from PIL import Image as PILImage

    if image is not None:
        h, w = image.values.shape
    else:
        allpts = np.concatenate([c.points for c in lines]) if lines else np.zeros((1, 2))
        h, w = int(allpts[:, 0].max()) + 1, int(allpts[:, 1].max()) + 1
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">']
    if image is not None:
        buf = io.BytesIO()
        PILImage.fromarray(image.to_uint8()).save(buf, format="PNG")
        data = base64.b64encode(buf.getvalue()).decode()
        parts.append(f'<image width="{w}" height="{h}" href="data:image/png;base64,{data}"/>')
    levels = sorted({c.level for c in lines})
    palette = ["#ff3b30", "#34c759", "#007aff", "#ffcc00", "#af52de", "#5ac8fa"]
    for c in lines:
        colour = palette[levels.index(c.level) % len(palette)]
        pts = " ".join(f"{col + 0.5:.3f},{row + 0.5:.3f}" for row, col in c.points)
        tag = "polygon" if c.closed else "polyline"
        parts.append(f'<{tag} points="{pts}" fill="none" stroke="{colour}" stroke-width="0.8" data-level="{c.level}"/>')
    parts.append("</svg>")
    return "\n".join(parts)
