"""The Volume: a 3D scalar grid with its placement in world space."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from voxray._errors import VolumeError

__all__ = ["Volume", "SUPPORTED_DTYPES"]

#: dtypes the core reads directly, without a copy when the array is C-contiguous.
SUPPORTED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.int16), np.dtype(np.float32))


def _convert(data: np.ndarray) -> np.ndarray:
    """Bring ``data`` to a supported dtype by the documented rule (see :class:`Volume`)."""
    dt = data.dtype
    if dt in SUPPORTED_DTYPES:
        return data
    if dt == np.bool_:
        return data.astype(np.uint8)
    if dt == np.int8:
        return data.astype(np.int16)
    if np.issubdtype(dt, np.integer):
        if data.size:
            lo, hi = int(data.min()), int(data.max())
            if 0 <= lo and hi <= np.iinfo(np.uint16).max:
                return data.astype(np.uint16)
            if np.iinfo(np.int16).min <= lo and hi <= np.iinfo(np.int16).max:
                return data.astype(np.int16)
        return data.astype(np.float32)
    if np.issubdtype(dt, np.floating):
        return data.astype(np.float32)
    raise VolumeError(f"volume dtype {dt} is not supported (use an integer or float array)")


def _c_aligned(data: np.ndarray) -> np.ndarray:
    """``data`` C-contiguous and aligned for its type (copied only where it is not): arrays
    that arrive through a transport's buffers (Dask's) can sit at any byte offset."""
    return np.require(data, requirements=("C", "A"))


class Volume:
    """A 3D scalar grid placed in world space.

    Parameters
    ----------
    data : (Z, Y, X) array_like
        Voxel values, indexed ``[z, y, x]`` (C order, x fastest) as in scikit-image and napari.
        uint8, uint16, int16 and float32 arrays are used without a copy when C-contiguous.
        Other types are converted: bool to uint8, int8 to int16, wider integers to uint16 or
        int16 when their values fit and to float32 otherwise, float16 and float64 to float32.
    spacing : (3,) sequence of float, optional
        Distance between voxel centres along the array axes ``(z, y, x)``, in world units
        (millimetres for medical data). Anisotropic spacing is rendered with true proportions.
    origin : (3,) sequence of float, optional
        World position ``(x, y, z)`` of the centre of voxel ``[0, 0, 0]``.
    direction : (3, 3) array_like, optional
        Columns are the world ``(x, y, z)`` directions of the index axes i, j, k, i.e. of the
        array's x, y and z axes, as in ITK and the NIfTI affine. Identity by default.
    name : str, optional
        A label for messages and file names.

    Notes
    -----
    Voxel values sit at voxel centres. The volume's box reaches half a voxel beyond the outer
    centres; between the last centre and the box face a sample takes the value of the nearest
    centre. The world position of array index ``[k, j, i]`` is
    ``origin + direction @ ((i, j, k) * (sx, sy, sz))``.

    Examples
    --------
    >>> import numpy as np
    >>> from voxray import Volume
    >>> vol = Volume(np.zeros((20, 30, 40), np.uint8), spacing=(2.0, 1.0, 1.0))
    >>> vol.dims, vol.extent
    ((40, 30, 20), (40.0, 30.0, 40.0))
    """

    def __init__(
        self,
        data: np.ndarray,
        spacing: Sequence[float] = (1.0, 1.0, 1.0),
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        direction: np.ndarray | Sequence[Sequence[float]] | None = None,
        *,
        name: str | None = None,
    ) -> None:
        # An array-like that is not a numpy array (a zarr array, say) is read on first use.
        lazy = not isinstance(data, np.ndarray) and hasattr(data, "shape") and hasattr(data, "dtype")
        shape = tuple(int(n) for n in data.shape) if lazy else np.shape(data)
        if len(shape) != 3:
            raise VolumeError(f"volume data must be 3D, got an array of shape {shape}")
        for axis, n in zip("zyx", shape):
            if n == 0:
                raise VolumeError(f"dimension along {axis} is zero (shape {shape})")
        self._lazy = data if lazy else None
        self._shape = shape
        self._data = None if lazy else _c_aligned(_convert(np.asarray(data)))
        self._kept = None
        #: What the reader noted about the volume (a gantry tilt, a guessed spacing), shown by
        #: ``voxray info``.
        self.notes: dict[str, object] = {}
        #: The imaging modality where the file says (DICOM's ``CT``, ``MR``, ...), else None:
        #: the automatic transfer function reads it.
        self.modality: str | None = None
        #: What the values mean where the file says: ``"label"`` for a label map (NIfTI intent
        #: LABEL), else None. A label map's default DVR shows each label in its own colour.
        self.intent: str | None = None
        self.spacing = _triple("spacing", spacing)
        self.origin = _triple("origin", origin)
        if direction is None:
            direction = np.eye(3)
        dmat = np.array(direction, dtype=np.float64)
        if dmat.shape != (3, 3):
            raise VolumeError(f"direction must be a 3x3 matrix, got shape {dmat.shape}")
        for axis, s in zip("zyx", self.spacing):
            if not (np.isfinite(s) and s > 0):
                raise VolumeError(f"spacing along {axis} must be finite and positive, got {s:.6g}")
            if not MIN_SPACING <= s <= MAX_SPACING:
                raise VolumeError(f"spacing along {axis} of {s:.3g} is outside {MIN_SPACING:g} to {MAX_SPACING:g} "
                                  f"(in the file's unit); give the spacing explicitly")
        if not np.all(np.isfinite(self.origin)):
            raise VolumeError(f"origin must be finite, got {self.origin}")
        if not np.all(np.isfinite(dmat)):
            raise VolumeError("direction matrix must be finite")
        norms = np.linalg.norm(dmat, axis=0)
        if np.any(norms < 1e-12) or abs(np.linalg.det(dmat / np.where(norms > 0, norms, 1))) < 1e-6:
            raise VolumeError("direction matrix is singular")
        self.direction = dmat / norms
        self.name = name

    @property
    def data(self) -> np.ndarray:
        """The voxels, ``(Z, Y, X)``, C-contiguous; read now if the volume was opened lazily.
        After changing them in place, call :meth:`modified`."""
        if self._data is None:
            self._data = _c_aligned(_convert(np.asarray(self._lazy[...])))
            self._lazy = None
        return self._data

    def modified(self) -> None:
        """Say that the voxels changed in place: renders rebuild what they keep from them.

        Renders of a volume keep the structures that depend on its voxels alone (the min/max
        bricks of empty-space skipping), as VTK's mappers do until ``Modified()``. The volume
        cannot see writes to its voxels (``vol.data``, which is the array it was made from
        when that needed no conversion), so call this after such a write; until then renders
        may skip the changed voxels.

        Examples
        --------
        >>> import numpy as np
        >>> import voxray
        >>> arr = np.zeros((16, 16, 16), np.uint8)
        >>> vol = voxray.Volume(arr)
        >>> float(voxray.render(vol, "mip", size=8).values.max())
        0.0
        >>> arr[4:12, 4:12, 4:12] = 200
        >>> vol.modified()
        >>> float(voxray.render(vol, "mip", size=8).values.max())
        200.0
        """
        self._kept = None
        self.__dict__.pop("_label_values", None)

    @property
    def kept_bytes(self) -> int:
        """Bytes held by what renders of this volume built and keep for the next ones (skipping
        blocks, the cell bounds of MIP and MinIP, a padded copy for DVR); 0 before any render.

        Examples
        --------
        >>> import voxray
        >>> vol = voxray.phantoms.ball(32)
        >>> vol.kept_bytes
        0
        >>> _ = voxray.render(vol, "mip", size=16)
        >>> 0 < vol.kept_bytes <= 2 * vol.nbytes
        True
        """
        return 0 if self._kept is None else int(self._kept.kept_bytes)

    def _prepared(self):
        """The structures this volume's renders keep (built by the core on first use)."""
        if self._kept is None:
            from voxray import _core

            self._kept = _core.Prepared()
        return self._kept

    def _core(self, data=None) -> dict:
        """The volume as the core takes it: voxels (``data``, a block of them, when given; its
        kept structures then stay out) and geometry in world order."""
        return {"data": self.data if data is None else data, "spacing": self.spacing_xyz, "origin": self.origin,
                "direction": [tuple(c) for c in self.direction.T],
                "prepared": self._prepared() if data is None else None}

    def __getstate__(self) -> dict:
        # What renders keep is rebuilt where the volume goes (it does not pickle).
        state = self.__dict__.copy()
        state["_kept"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        if state.get("_data") is not None:
            state["_data"] = _c_aligned(state["_data"])
        self.__dict__.update(state)

    def read_block(self, lo: Sequence[int], hi: Sequence[int]) -> np.ndarray:
        """Voxels ``[lo, hi)`` per axis ``(z, y, x)``, C-contiguous, read without loading the
        rest of a lazily opened volume (out-of-core renders read brick by brick this way).

        Examples
        --------
        >>> import numpy as np
        >>> from voxray import Volume
        >>> Volume(np.arange(24, dtype=np.float32).reshape(2, 3, 4)).read_block((1, 0, 2), (2, 2, 4)).tolist()
        [[[14.0, 15.0], [18.0, 19.0]]]
        """
        key = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
        if len(key) != 3 or any(not (0 <= k.start < k.stop <= n) for k, n in zip(key, self._shape)):
            raise VolumeError(f"block {tuple(lo)}..{tuple(hi)} is not inside the volume's shape {self.shape}")
        src = self._data if self._data is not None else self._lazy
        return _c_aligned(_convert(np.asarray(src[key])))

    @property
    def is_loaded(self) -> bool:
        """False while a lazily opened volume has not read its voxels yet."""
        return self._data is not None

    # -- shape and geometry -------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape ``(Z, Y, X)``."""
        return tuple(int(n) for n in self._shape)  # type: ignore[return-value]

    @property
    def dims(self) -> tuple[int, int, int]:
        """Voxels along x, y and z: ``(X, Y, Z)``."""
        z, y, x = self.shape
        return (x, y, z)

    @property
    def dtype(self) -> np.dtype:
        """The voxel type (for a lazy volume of a directly supported type, without reading it)."""
        if self._data is None and np.dtype(self._lazy.dtype) in SUPPORTED_DTYPES:
            return np.dtype(self._lazy.dtype)
        return self.data.dtype

    @property
    def spacing_xyz(self) -> tuple[float, float, float]:
        """Spacing along the index axes i, j, k (x, y, z)."""
        sz, sy, sx = self.spacing
        return (sx, sy, sz)

    @property
    def extent(self) -> tuple[float, float, float]:
        """Size of the box along the array axes ``(z, y, x)``: voxel count times spacing."""
        return tuple(float(n * s) for n, s in zip(self.shape, self.spacing))  # type: ignore

    @property
    def affine(self) -> np.ndarray:
        """4x4 matrix from index ``(i, j, k, 1)`` (x, y, z order) to world ``(x, y, z, 1)``."""
        a = np.eye(4)
        a[:3, :3] = self.direction * np.array(self.spacing_xyz)
        a[:3, 3] = self.origin
        return a

    def index_to_world(self, ijk: Sequence[float]) -> np.ndarray:
        """World ``(x, y, z)`` of continuous index ``(i, j, k)`` (x, y, z order)."""
        return self.affine[:3, :3] @ np.asarray(ijk, dtype=np.float64) + np.asarray(self.origin)

    @property
    def center(self) -> np.ndarray:
        """World position of the box centre."""
        return self.index_to_world([(n - 1) / 2 for n in self.dims])

    def box_corners(self) -> list[tuple[float, float, float]]:
        """World ``(x, y, z)`` of the eight corners of the voxels' box (voxel centres +- half a
        voxel), x varying fastest: the box cameras frame.

        Examples
        --------
        >>> import voxray
        >>> voxray.Volume(__import__("numpy").zeros((2, 3, 4), "uint8")).box_corners()[-1]
        (3.5, 2.5, 1.5)
        """
        nx, ny, nz = self.dims
        return [tuple(float(v) for v in self.index_to_world([i, j, k])) for k in (-0.5, nz - 0.5)
                for j in (-0.5, ny - 0.5) for i in (-0.5, nx - 0.5)]

    @property
    def nbytes(self) -> int:
        """Bytes held by the voxels."""
        return int(np.prod(self.shape)) * self.dtype.itemsize

    def value_range(self) -> tuple[float, float]:
        """Smallest and largest finite value."""
        finite = self.data if self.data.dtype != np.float32 else self.data[np.isfinite(self.data)]
        if finite.size == 0:
            return (float("nan"), float("nan"))
        return (float(finite.min()), float(finite.max()))

    def orientation_code(self) -> str:
        """Three letters naming where each index axis points in RAS+ world, e.g. ``"RAS"``.

        Each of i, j, k (x, y, z index axes) gets the letter of the world axis it is closest to:
        R/L for +x/-x, A/P for +y/-y, S/I for +z/-z (the NIfTI world convention).
        """
        letters = (("R", "L"), ("A", "P"), ("S", "I"))
        code = ""
        for col in self.direction.T:
            axis = int(np.argmax(np.abs(col)))
            code += letters[axis][0 if col[axis] > 0 else 1]
        return code

    def resample(
        self,
        spacing: float | Sequence[float],
        *,
        max_voxels: int = 2**31,
        threads: int | None = None,
    ) -> "Volume":
        """A copy on a grid of ``spacing`` over the same box, by trilinear interpolation.

        Parameters
        ----------
        spacing : float or (3,) sequence of float
            New spacing, one number for a cubic grid or ``(z, y, x)``.
        max_voxels : int
            Refuse to make a larger grid.
        threads : int, optional
            Worker threads (default ``$VOXRAY_THREADS`` or all cores).

        Returns
        -------
        Volume
            Same dtype (integers rounded and clipped to their range), same direction; along
            each axis ``round(n * s / s')`` voxels, the first centre half a new voxel inside the
            box face. Outside the outer centres values are clamped to the edge.

        Examples
        --------
        >>> import numpy as np
        >>> from voxray import Volume
        >>> vol = Volume(np.zeros((10, 32, 32), np.int16), spacing=(3.0, 0.75, 0.75))
        >>> vol.resample(1.5).shape
        (20, 16, 16)
        """
        from voxray import _core
        from voxray._errors import ParameterError

        if np.isscalar(spacing):
            spacing = (spacing,) * 3  # type: ignore[assignment]
        try:
            new = tuple(float(v) for v in spacing)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `spacing`: must be a number or three numbers, got {spacing!r}") from None
        if len(new) != 3 or not all(np.isfinite(v) and v > 0 for v in new):
            raise ParameterError(f"invalid parameter `spacing`: must be a positive number or three, got {spacing!r}")
        if isinstance(max_voxels, bool) or not isinstance(max_voxels, (int, np.integer)) or max_voxels < 1:
            raise ParameterError(f"invalid parameter `max_voxels`: must be a positive integer, got {max_voxels!r}")
        from voxray._execution import execution_args

        values, origin = _core.resample(self._core(), new[::-1], int(max_voxels), execution_args(threads))
        if np.issubdtype(self.dtype, np.integer):
            info = np.iinfo(self.dtype)
            values = np.clip(np.rint(values), info.min, info.max).astype(self.dtype)
        return Volume(values, spacing=new, origin=origin, direction=self.direction, name=self.name)

    def __repr__(self) -> str:
        sp = ", ".join(f"{s:g}" for s in self.spacing)
        name = f"{self.name!r}, " if self.name else ""
        return f"Volume({name}shape={self.shape}, dtype={self.dtype}, spacing=({sp}))"


#: The range of spacings a volume may have (see :class:`Volume`).
MIN_SPACING, MAX_SPACING = 1e-6, 1e6


def _triple(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise VolumeError(f"{name} must be three numbers, got {value!r}") from None
    if len(vals) != 3:
        raise VolumeError(f"{name} must be three numbers, got {len(vals)}")
    return vals  # type: ignore[return-value]
