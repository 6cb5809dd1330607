"""Measurements in world units: distances and angles between points, and the statistics of the
voxels inside a box or a sphere (a region of interest)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = ["distance", "angle", "roi_stats"]


def _point(name: str, p) -> np.ndarray:
    try:
        v = np.asarray(p, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be three numbers (x, y, z), got {p!r}") from None
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"invalid parameter `{name}`: must be finite, got {p!r}")
    return v


def distance(a: Sequence[float], b: Sequence[float]) -> float:
    """The world distance between points ``a`` and ``b``.

    Examples
    --------
    >>> from voxray.measure import distance
    >>> distance((0, 0, 0), (3, 4, 0))
    5.0
    """
    return float(np.linalg.norm(_point("b", b) - _point("a", a)))


def angle(a: Sequence[float], vertex: Sequence[float], b: Sequence[float]) -> float:
    """The angle ``a``-``vertex``-``b`` in degrees.

    Examples
    --------
    >>> from voxray.measure import angle
    >>> round(angle((1, 0, 0), (0, 0, 0), (0, 2, 0)), 6)
    90.0
    """
    u = _point("a", a) - _point("vertex", vertex)
    v = _point("b", b) - _point("vertex", vertex)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0 or nv == 0:
        raise ParameterError("invalid parameter `vertex`: an angle needs two points apart from its vertex")
    return math.degrees(math.acos(float(np.clip(u @ v / (nu * nv), -1, 1))))


def roi_stats(volume: Volume, *, box: Sequence[float] | None = None, centre: Sequence[float] | None = None,
              radius: float | None = None) -> dict:
    """Statistics of the voxels whose centres lie in a world box ``(x0, x1, y0, y1, z0, z1)`` or
    in the sphere of ``radius`` about ``centre``: ``voxels``, ``volume`` (world units cubed),
    ``mean``, ``std``, ``min``, ``max`` (NaN voxels left out of the values).

    Only the voxels of the region's bounding index box are read.

    Examples
    --------
    >>> import voxray
    >>> from voxray.measure import roi_stats
    >>> ball = voxray.phantoms.ball(32)
    >>> s = roi_stats(ball, centre=ball.center, radius=4)
    >>> s["voxels"], s["min"], s["max"]
    (280, 1.0, 1.0)
    """
    if (box is None) == (centre is None):
        raise ParameterError("invalid parameter `roi`: give a box (x0, x1, y0, y1, z0, z1) or a centre and radius")
    aff = volume.affine
    inv = np.linalg.inv(aff)
    if box is not None:
        try:
            b = np.asarray(box, dtype=np.float64).reshape(3, 2)
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `box`: must be six numbers x0, x1, y0, y1, z0, z1, got {box!r}") \
                from None
        if not np.all(np.isfinite(b)) or np.any(b[:, 1] < b[:, 0]):
            raise ParameterError(f"invalid parameter `box`: must be finite with each low <= high, got {box!r}")
        corners = np.array([[b[0, i], b[1, j], b[2, k]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    else:
        c = _point("centre", centre)
        try:
            r = float(radius)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `radius`: must be a number, got {radius!r}") from None
        if not (math.isfinite(r) and r > 0):
            raise ParameterError(f"invalid parameter `radius`: must be finite and positive, got {radius!r}")
        corners = np.array([c + r * np.array([i, j, k]) for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
    ijk = (np.c_[corners, np.ones(8)] @ inv.T)[:, :3]
    dims = np.asarray(volume.dims)
    lo = np.clip(np.floor(ijk.min(axis=0)).astype(np.int64), 0, dims)
    hi = np.clip(np.ceil(ijk.max(axis=0)).astype(np.int64) + 1, 0, dims)
    empty = {"voxels": 0, "volume": 0.0, "mean": float("nan"), "std": float("nan"), "min": float("nan"),
             "max": float("nan")}
    if np.any(hi <= lo):
        return empty
    block = volume.read_block(lo[::-1], hi[::-1]).astype(np.float64)  # (z, y, x)
    k, j, i = np.meshgrid(*(np.arange(lo[a], hi[a]) for a in (2, 1, 0)), indexing="ij")
    world = np.stack([i, j, k], axis=-1) @ aff[:3, :3].T + aff[:3, 3]
    if box is not None:
        inside = np.all((world >= b[:, 0]) & (world <= b[:, 1]), axis=-1)
    else:
        inside = np.sum((world - c) ** 2, axis=-1) <= r * r
    n = int(inside.sum())
    if n == 0:
        return empty
    values = block[inside]
    values = values[np.isfinite(values)]
    voxel_volume = abs(float(np.linalg.det(aff[:3, :3])))
    out = {"voxels": n, "volume": n * voxel_volume}
    if values.size:
        out.update(mean=float(values.mean()), std=float(values.std()), min=float(values.min()),
                   max=float(values.max()))
    else:
        out.update(mean=float("nan"), std=float("nan"), min=float("nan"), max=float("nan"))
    return out
