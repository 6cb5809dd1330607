"""Slices: axis-aligned by index or position, oblique by point and normal, thick slabs."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = ["Slice", "slice_volume", "AXES", "SLAB_MODES"]

#: Axis names of axis-aligned slices (array axes).
AXES = ("z", "y", "x")
#: Reductions of a thick slab.
SLAB_MODES = ("max", "min", "mean")


class Slice:
    """A slice image with its physical pixel size and plane.

    Attributes
    ----------
    values : (H, W) float32 ndarray
        Sampled values; ``fill`` (NaN by default) outside the volume's box.
    pixel_size : (float, float)
        World size of a pixel along columns and rows.
    centre, right, up, normal : (3,) ndarray
        The plane: pixel ``(row, col)`` is at
        ``centre + (col + 0.5 - W/2) * pixel_size[0] * right - (row + 0.5 - H/2) * pixel_size[1] * up``.
    """

    def __init__(self, values, pixel_size, centre, right, up, normal) -> None:
        self.values = values
        self.pixel_size = pixel_size
        self.centre, self.right, self.up, self.normal = centre, right, up, normal

    def world(self, row: float, col: float) -> np.ndarray:
        """World ``(x, y, z)`` of pixel ``(row, col)``'s centre.

        Examples
        --------
        >>> import voxray
        >>> s = voxray.slice(voxray.phantoms.ball(8), axis="z", index=3)
        >>> s.world(0, 0).tolist()
        [0.0, 0.0, 3.0]
        """
        h, w = self.values.shape
        return (self.centre + (col + 0.5 - w / 2) * self.pixel_size[0] * self.right
                - (row + 0.5 - h / 2) * self.pixel_size[1] * self.up)

    def to_uint8(
        self, window: float | None = None, level: float | None = None, colormap: str | None = None
    ) -> np.ndarray:
        """8-bit image by window/level or the finite values' range, in grey or through a
        named colormap (see :mod:`voxray.colormaps`)."""
        if colormap is not None:
            from voxray.colormaps import apply_colormap

            return apply_colormap(self.values, colormap, window, level, mask=np.isfinite(self.values))
        from voxray.image import to_uint8

        return to_uint8(self.values, window, level, mask=np.isfinite(self.values))

    def save(
        self,
        path: str | os.PathLike,
        window: float | None = None,
        level: float | None = None,
        colormap: str | None = None,
    ) -> Path:
        """``.png`` (8 bits, grey or through ``colormap``), ``.npy`` or ``.tif`` (raw float32),
        written atomically.

        Examples
        --------
        >>> import os, tempfile, voxray
        >>> s = voxray.slice(voxray.phantoms.ball(8), axis="z", index=3)
        >>> s.save(os.path.join(tempfile.mkdtemp(), "s.npy")).suffix
        '.npy'
        """
        from voxray.image import save_array

        return save_array(path, self.values, self.to_uint8(window, level, colormap))

    def _repr_png_(self) -> bytes:
        import io

        from PIL import Image as PILImage

        buf = io.BytesIO()
        PILImage.fromarray(self.to_uint8()).save(buf, format="PNG")
        return buf.getvalue()


def _vec(name, v) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be three numbers, got {v!r}") from None
    if not np.all(np.isfinite(a)) or np.abs(a).max() > 1e12:
        raise ParameterError(f"invalid parameter `{name}`: must be three finite numbers within 1e12, got "
                             f"{', '.join(f'{x:.6g}' for x in a)}")
    return a


def slice_volume(
    volume: Volume,
    *,
    axis: str | None = None,
    index: int | None = None,
    position: float | None = None,
    point: Sequence[float] | None = None,
    normal: Sequence[float] | None = None,
    up: Sequence[float] | None = None,
    pixel_size: float | Sequence[float] | None = None,
    size: int | Sequence[int] | None = None,
    interpolation: str = "trilinear",
    thickness: float | None = None,
    slab: str = "max",
    step: float | None = None,
    fill: float = float("nan"),
    threads: int | None = None,
    execution=None,
) -> Slice:
    """Sample ``volume`` on a plane.

    Axis-aligned: ``axis`` (``"z"``, ``"y"`` or ``"x"``, array axes) with ``index`` (voxel
    index along it) or ``position`` (world distance from the origin along that axis); the image
    follows the array layout (``slice(axis="z", index=k)`` with nearest sampling is
    ``volume.data[k]``). Oblique: ``point`` and ``normal`` in world ``(x, y, z)``, with ``up``
    shown upward, a square ``pixel_size`` (default the smallest spacing) and ``size`` (default:
    enough to cover the volume).

    Parameters
    ----------
    volume : Volume
        The volume.
    interpolation : {"nearest", "trilinear"}
        How values are read.
    thickness : float, optional
        A thick slab of this world thickness around the plane, reduced by ``slab``
        (``"max"``, ``"min"``, ``"mean"``) over samples ``step`` apart along the normal.
    fill : float
        Value outside the volume's box.
    threads : int, optional
        Worker threads; default ``$VOXRAY_THREADS`` or all cores. The slice does not depend on
        it.
    execution : Execution, optional
        Vector kernels and thread pinning (:class:`voxray.Execution`); the same slice either
        way.

    Returns
    -------
    Slice

    Examples
    --------
    >>> import numpy as np, voxray
    >>> vol = voxray.Volume(np.arange(60, dtype=np.float32).reshape(3, 4, 5))
    >>> bool(np.array_equal(voxray.slice(vol, axis="z", index=1, interpolation="nearest").values, vol.data[1]))
    True
    """
    from voxray import _core
    from voxray._execution import execution_args
    from voxray.render import INTERPOLATIONS

    if not isinstance(volume, Volume):
        raise ParameterError(f"invalid parameter `volume`: must be a voxray.Volume, got {type(volume).__name__}")
    if interpolation not in INTERPOLATIONS:
        raise ParameterError(f"invalid parameter `interpolation`: must be one of nearest, trilinear, got {interpolation!r}")
    if slab not in SLAB_MODES:
        raise ParameterError(f"invalid parameter `slab`: must be one of {', '.join(SLAB_MODES)}, got {slab!r}")
    d = volume.direction  # columns: index axes i (x), j (y), k (z)
    sx, sy, sz = volume.spacing_xyz
    nx, ny, nz = volume.dims
    if axis is not None:
        if axis not in AXES:
            raise ParameterError(f"invalid parameter `axis`: must be one of z, y, x, got {axis!r}")
        if (index is None) == (position is None):
            raise ParameterError("invalid parameter `index`: give exactly one of index and position")
        a = {"x": 0, "y": 1, "z": 2}[axis]
        n_axis = volume.dims[a]
        s_axis = volume.spacing_xyz[a]
        if index is not None:
            if not isinstance(index, (int, np.integer)) or not 0 <= index < n_axis:
                raise ParameterError(f"invalid parameter `index`: must be 0 to {n_axis - 1} along {axis}, got {index!r}")
            c = float(index)
        else:
            c = float(position) / s_axis
            if not math.isfinite(c):
                raise ParameterError(f"invalid parameter `position`: must be finite, got {position!r}")
        ijk = np.array([(nx - 1) / 2, (ny - 1) / 2, (nz - 1) / 2])
        ijk[a] = c
        centre = volume.index_to_world(ijk)
        # (normal, up, pixel sizes, image size): the array layout of volume.data[...].
        if axis == "z":
            nrm, upv, pix, shape = d[:, 2], -d[:, 1], (sx, sy), (nx, ny)
        elif axis == "y":
            nrm, upv, pix, shape = -d[:, 1], -d[:, 2], (sx, sz), (nx, nz)
        else:
            nrm, upv, pix, shape = d[:, 0], -d[:, 2], (sy, sz), (ny, nz)
    else:
        if point is None or normal is None:
            raise ParameterError("invalid parameter `point`: give axis with index/position, or point and normal")
        centre, nrm = _vec("point", point), _vec("normal", normal)
        if np.linalg.norm(nrm) < 1e-12:
            raise ParameterError("invalid parameter `normal`: must not be zero")
        nrm = nrm / np.linalg.norm(nrm)
        if up is None:
            upv = -d[:, 1] if abs(np.dot(nrm, d[:, 1])) < 0.9 else -d[:, 2]
        else:
            upv = _vec("up", up)
        p = min(volume.spacing) if pixel_size is None else pixel_size
        try:
            pix = (float(p), float(p)) if np.isscalar(p) else tuple(float(v) for v in p)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            pix = ()
        if len(pix) != 2 or not all(np.isfinite(v) and v > 0 for v in pix):
            raise ParameterError(f"invalid parameter `pixel_size`: must be one or two positive numbers, got "
                                 f"{str(pixel_size)[:40]!r}")
        if size is None:
            corners = [volume.index_to_world([i, j, k]) for i in (-0.5, nx - 0.5) for j in (-0.5, ny - 0.5)
                       for k in (-0.5, nz - 0.5)]
            reach = 2 * max(np.linalg.norm(q - centre) for q in corners)
            shape = tuple(int(max(1, min(4096, math.ceil(reach / pv)))) for pv in pix)
        else:
            from voxray.render import _size

            shape = _size(size)
    slab_arg = None
    if thickness is not None:
        slab_arg = (float(thickness), slab, None if step is None else float(step))
    values = _core.slice(
        volume._core(), (tuple(centre), tuple(nrm), tuple(upv), pix[0], pix[1], shape[0], shape[1]),
        interpolation, slab_arg, float(fill), execution_args(threads, execution),
    )
    n = np.asarray(nrm, float) / np.linalg.norm(nrm)
    u = np.asarray(upv, float) - n * np.dot(upv, n)
    u /= np.linalg.norm(u)
    return Slice(values, pix, np.asarray(centre, float), np.cross(n, u), u, n)
