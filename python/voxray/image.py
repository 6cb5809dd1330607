"""Rendered images: raw float values, 8-bit mapping, and files."""

from __future__ import annotations

import contextlib
import contextvars
import io
import os
import tempfile
from pathlib import Path

import numpy as np

from voxray._errors import ParameterError

__all__ = ["Image", "to_uint8", "atomic_write", "over"]

#: File types :meth:`Image.save` writes, by suffix.
IMAGE_SUFFIXES = (".png", ".npy", ".tif", ".tiff")


def to_uint8(
    values: np.ndarray,
    window: float | None = None,
    level: float | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Map float values to 8 bits by window/level, or by the range of the values.

    Parameters
    ----------
    values : (H, W) ndarray
        Raw values.
    window, level : float, optional
        Give both to map ``[level - window / 2, level + window / 2]`` onto 0..255 (values
        outside are clipped). Without them, the smallest and largest finite value (over
        ``mask`` where given) map to 0 and 255.
    mask : (H, W) bool ndarray, optional
        Pixels to take the automatic range from (a render's ``hit`` mask).

    Returns
    -------
    (H, W) uint8 ndarray

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.image import to_uint8
    >>> to_uint8(np.array([[0.0, 20.0, 100.0]])).tolist()
    [[0, 51, 255]]
    >>> to_uint8(np.array([[0.0, 35.0, 100.0]]), window=50, level=50).tolist()
    [[0, 51, 255]]
    """
    v = np.asarray(values, dtype=np.float64)
    if (window is None) != (level is None):
        raise ParameterError("invalid parameter `window`: window and level go together; give both or neither")
    if window is not None:
        window, level = float(window), float(level)  # type: ignore[arg-type]
        if not (np.isfinite(window) and window > 0):
            raise ParameterError(f"invalid parameter `window`: must be finite and positive, got {window}")
        if not np.isfinite(level):
            raise ParameterError(f"invalid parameter `level`: must be finite, got {level}")
        lo, hi = level - window / 2, level + window / 2
    else:
        sel = v[mask] if mask is not None and mask.any() else v
        sel = sel[np.isfinite(sel)]
        lo, hi = (float(sel.min()), float(sel.max())) if sel.size else (0.0, 1.0)
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.nan_to_num(v, nan=lo) - lo) * scale, 0, 255)
    return np.floor(out + 0.5).astype(np.uint8)


def over(front, back) -> np.ndarray:
    """Composite premultiplied RGBA ``front`` over ``back``: ``front + (1 - front.a) * back``.

    Parameters
    ----------
    front, back : Image or (H, W, 4) ndarray
        Premultiplied RGBA of the same size (colour renders, mesh renders).

    Returns
    -------
    (H, W, 4) float32 ndarray

    Examples
    --------
    >>> import numpy as np, voxray
    >>> red = np.zeros((1, 1, 4), np.float32); red[...] = (0.5, 0, 0, 0.5)
    >>> blue = np.zeros((1, 1, 4), np.float32); blue[...] = (0, 0, 1, 1)
    >>> voxray.over(red, blue)[0, 0].tolist()
    [0.5, 0.0, 0.5, 1.0]
    """
    f, b = (np.asarray(getattr(x, "rgba", getattr(x, "values", x)), dtype=np.float32) for x in (front, back))
    if f.shape != b.shape or f.ndim != 3 or f.shape[-1] != 4:
        raise ParameterError(f"invalid parameter `images`: must be RGBA of the same size, got {f.shape} and {b.shape}")
    return f + (1.0 - f[..., 3:4]) * b


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it into place.

    Nothing half-written is left behind: on any error the temporary file is removed and
    ``path`` is untouched.

    Examples
    --------
    >>> import os, tempfile
    >>> from voxray.image import atomic_write
    >>> p = os.path.join(tempfile.mkdtemp(), "x.txt")
    >>> _ = atomic_write(p, lambda f: f.write(b"hi"))
    >>> open(p, "rb").read()
    b'hi'
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"invalid parameter `output`: folder {str(parent)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=parent)
    os.close(fd)
    try:
        # Opened by name, so writers that want the file's name (tifffile) get a real one.
        with open(tmp, "wb") as f:
            write(f)
        # mkstemp makes the file private; give it the mode a plain open() would have.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        batch = _BATCH.get()
        if batch is not None:
            batch.append((tmp, path))  # renamed with the others when every one is written
        else:
            os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


_BATCH: contextvars.ContextVar[list | None] = contextvars.ContextVar("voxray_output_batch", default=None)


@contextlib.contextmanager
def all_or_nothing():
    """Within the block, files written by :func:`atomic_write` (every writer of voxray's)
    keep their temporary names; they take their own when the block ends without an error, and
    are removed when it raises: a command that writes an image and a depth map leaves both or
    neither.

    Examples
    --------
    >>> import os, tempfile
    >>> from voxray.image import all_or_nothing, atomic_write
    >>> d = tempfile.mkdtemp()
    >>> try:
    ...     with all_or_nothing():
    ...         _ = atomic_write(os.path.join(d, "a.txt"), lambda f: f.write(b"a"))
    ...         _ = atomic_write(os.path.join(d, "no", "b.txt"), lambda f: f.write(b"b"))
    ... except Exception as e:
    ...     print(type(e).__name__)
    ParameterError
    >>> os.listdir(d)
    []
    """
    batch: list = []
    token = _BATCH.set(batch)
    try:
        yield
    except BaseException:
        _BATCH.reset(token)
        for tmp, _ in batch:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        raise
    _BATCH.reset(token)
    for tmp, path in batch:
        os.replace(tmp, path)


class Image:
    """A rendered image: raw float32 values, optionally a depth map, and how it was made.

    Attributes
    ----------
    values : (H, W) float32 ndarray
        The raw values (line integrals, maxima, ...), row 0 at the top.
    depth : (H, W) float32 ndarray or None
        Distance along each ray of the extreme value (MIP, MinIP with ``depth=True``).
    hit : (H, W) bool ndarray
        Where the ray met the volume.
    mode : str
        The render mode.
    step : float
        The sample distance used, world units.
    camera : dict
        The resolved camera: ``right``, ``up``, ``forward``, ``eye``, ``pixel``, ``perspective``.

    Examples
    --------
    >>> import voxray
    >>> img = voxray.render(voxray.phantoms.ball(16), "mip", size=32)
    >>> img.to_uint8().dtype
    dtype('uint8')
    """

    def __init__(self, values, depth, hit, mode, step, camera, background=(0.0, 0.0, 0.0)) -> None:
        self.values = values
        self.depth = depth
        self.hit = hit
        self.mode = mode
        self.step = step
        self.camera = camera
        #: Colour images: the RGB the picture is laid over when written, or None (transparent).
        self.background = background

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``."""
        return self.values.shape[:2]

    def to_uint8(
        self, window: float | None = None, level: float | None = None, colormap: str | None = None
    ) -> np.ndarray:
        """8 bits per channel: float images by window/level (or auto-normalised over the pixels
        that hit) in grey or through ``colormap``; colour images over their background (RGBA,
        straight alpha, when the background is None).

        Examples
        --------
        >>> import voxray
        >>> img = voxray.render(voxray.phantoms.ball(16), "xray", size=8)
        >>> int(img.to_uint8().max())
        255
        >>> img.to_uint8(colormap="viridis").shape
        (8, 8, 3)
        """
        if self.values.ndim == 3:
            if window is not None or level is not None or colormap is not None:
                raise ParameterError(
                    f"invalid parameter `window`: window, level and colormap apply to float images, not {self.mode!r}"
                )
            rgba = self.values
            if self.background is None:  # straight alpha for viewers that composite
                a = rgba[..., 3:4]
                rgb = np.where(a > 0, rgba[..., :3] / np.maximum(a, 1e-12), 0.0)
                out = np.concatenate([rgb, a], axis=-1)
            else:
                out = rgba[..., :3] + (1.0 - rgba[..., 3:4]) * np.asarray(self.background, np.float32)
            return np.floor(np.clip(out, 0, 1) * 255 + 0.5).astype(np.uint8)
        if colormap is not None:
            from voxray.colormaps import apply_colormap

            return apply_colormap(self.values, colormap, window, level, mask=self.hit)
        return to_uint8(self.values, window, level, mask=self.hit)

    def ray(self, row: float, col: float) -> tuple[np.ndarray, np.ndarray]:
        """World origin and unit direction of the ray through pixel ``(row, col)``'s centre.

        Examples
        --------
        >>> import numpy as np, voxray
        >>> img = voxray.render(voxray.phantoms.ball(16), "mip", size=8)
        >>> o, d = img.ray(3.5, 3.5)
        >>> bool(np.allclose(d, [0, 0, 1]))  # the default camera looks along +z
        True
        """
        c = self.camera
        h, w = self.values.shape[:2]
        u = (col + 0.5 - w / 2) * c["pixel"]
        v = (h / 2 - row - 0.5) * c["pixel"]
        right, up, fwd, eye = (np.asarray(c[k]) for k in ("right", "up", "forward", "eye"))
        if c["perspective"]:
            d = fwd + u * right + v * up
            return eye, d / np.linalg.norm(d)
        return eye + u * right + v * up, fwd

    def world_point(self, row: int, col: int) -> np.ndarray | None:
        """World position of the extreme value seen at pixel ``(row, col)`` (needs depth).

        Examples
        --------
        >>> import voxray
        >>> img = voxray.render(voxray.phantoms.ball(16), "mip", size=8, depth=True)
        >>> img.world_point(0, 0) is None or len(img.world_point(0, 0)) == 3
        True
        """
        if self.depth is None:
            raise ParameterError("invalid parameter `depth`: render with depth=True to pick points")
        t = float(self.depth[row, col])
        if not np.isfinite(t):
            return None
        o, d = self.ray(row, col)
        return o + t * d

    def save(
        self,
        path: str | os.PathLike,
        window: float | None = None,
        level: float | None = None,
        colormap: str | None = None,
    ) -> Path:
        """Write the image: ``.png`` as 8 bits (see :meth:`to_uint8`), ``.npy`` and ``.tif``
        with the raw float32 values. Written to a temporary name, then renamed.

        Examples
        --------
        >>> import os, tempfile, voxray
        >>> img = voxray.render(voxray.phantoms.ball(16), "mip", size=16)
        >>> p = img.save(os.path.join(tempfile.mkdtemp(), "ball.png"))
        >>> p.suffix
        '.png'
        """
        return save_array(path, self.values, self.to_uint8(window, level, colormap))

    def _repr_png_(self) -> bytes:
        from PIL import Image as PILImage

        buf = io.BytesIO()
        PILImage.fromarray(self.to_uint8()).save(buf, format="PNG")
        return buf.getvalue()

    def __repr__(self) -> str:
        h, w = self.values.shape[:2]
        return f"Image(mode={self.mode!r}, size={w}x{h})"


def save_array(path: str | os.PathLike, raw: np.ndarray, rgb_or_grey8: np.ndarray | None = None) -> Path:
    """Write ``raw`` (float) as .npy/.tif, or ``rgb_or_grey8`` (uint8) as .png, atomically."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ParameterError(
            f"invalid parameter `output`: file type {suffix or '(none)'!r} is not one of {', '.join(IMAGE_SUFFIXES)}"
        )
    if suffix == ".png":
        from PIL import Image as PILImage

        pic = PILImage.fromarray(rgb_or_grey8 if rgb_or_grey8 is not None else to_uint8(raw))
        return atomic_write(path, lambda f: pic.save(f, format="PNG"))
    if suffix == ".npy":
        return atomic_write(path, lambda f: np.save(f, np.asarray(raw, dtype=np.float32)))
    import tifffile

    return atomic_write(path, lambda f: tifffile.imwrite(f, np.asarray(raw, dtype=np.float32)))
