"""The render entry point: validation at the edge, then one call into the core."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.camera import Camera
from voxray.image import Image
from voxray.volume import Volume

__all__ = ["render", "MODES", "INTERPOLATIONS", "resolve_threads"]

#: Projection modes (float images).
MODES = ("xray", "mip", "minip", "average")
#: Colour modes (premultiplied RGBA images).
COLOR_MODES = ("dvr", "iso")
#: Allowed values of ``interpolation``.
INTERPOLATIONS = ("nearest", "trilinear")
#: Largest image side in pixels.
MAX_SIZE = 16384


def resolve_threads(threads: int | None) -> int | None:
    """The thread count to use: ``threads``, else ``$VOXRAY_THREADS``, else all cores (None).

    Examples
    --------
    >>> from voxray.render import resolve_threads
    >>> resolve_threads(2)
    2
    """
    if threads is None:
        env = os.environ.get("VOXRAY_THREADS", "").strip()
        if not env:
            return None
        try:
            threads = int(env)
        except ValueError:
            raise ParameterError(f"invalid parameter `VOXRAY_THREADS`: must be an integer, got {env!r}") from None
        name = "VOXRAY_THREADS"
    else:
        name = "threads"
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= 1024:
        raise ParameterError(f"invalid parameter `{name}`: must be an integer from 1 to 1024, got {threads!r}")
    return int(threads)


def _size(size: int | Sequence[int]) -> tuple[int, int]:
    if isinstance(size, (int, np.integer)) and not isinstance(size, bool):
        w = h = int(size)
    else:
        try:
            w, h = (int(v) for v in size)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `size`: must be N or (width, height), got {size!r}") from None
    if not (1 <= w <= MAX_SIZE and 1 <= h <= MAX_SIZE):
        raise ParameterError(f"invalid parameter `size`: each side must be 1 to {MAX_SIZE} pixels, got {w}x{h}")
    return w, h


def render(
    volume: Volume,
    mode: str = "mip",
    *,
    camera: Camera | None = None,
    size: int | Sequence[int] = 512,
    step: float | None = None,
    interpolation: str = "trilinear",
    depth: bool = False,
    background: float = 0.0,
    jitter: int | None = None,
    threads: int | None = None,
    skipping: bool = True,
    transfer_function=None,
    shade: bool = False,
    level: float | None = None,
    color: Sequence[float] = (0.9, 0.85, 0.75),
    early_stop: float = 0.99,
) -> Image:
    """Ray-cast a projection of ``volume``.

    Parameters
    ----------
    volume : Volume
        The volume to render (world geometry from its spacing, origin and direction).
    mode : {"xray", "mip", "minip", "average", "dvr", "iso"}
        ``xray``: the line integral ``sum f * step`` in value x world units; ``mip`` / ``minip``:
        the maximum / minimum along the ray; ``average``: the line integral over the chord;
        ``dvr``: emission-absorption through ``transfer_function``; ``iso``: the first
        crossing of ``level``, shaded. The colour modes give premultiplied RGBA.
    camera : Camera, optional
        How the volume is seen; default ``Camera()`` (orthographic, looking along +z).
    size : int or (width, height)
        Image size in pixels.
    step : float, optional
        Sample distance in world units; default half the smallest spacing.
    interpolation : {"nearest", "trilinear"}
        How the field is read between voxel centres.
    depth : bool
        For ``mip`` and ``minip``: also return, per pixel, the distance along the ray (from
        the eye, or from the eye plane of an orthographic camera) of the first sample holding
        the extreme value, NaN where the ray misses.
    background : float
        Value of pixels whose ray misses the volume.
    jitter : int, optional
        Seed of a per-pixel random offset of the samples against wood-grain artifacts; the
        same seed gives the same image.
    threads : int, optional
        Worker threads; default ``$VOXRAY_THREADS`` or all cores. The image does not depend
        on it.
    skipping : bool
        Skip empty bricks and stop rays early; the image is identical either way.
    transfer_function : TransferFunction, optional
        ``dvr``: colour and opacity per value (default: a grey ramp over the value range).
    shade : bool
        ``dvr``: Blinn-Phong shading by the gradient under a headlight.
    level : float, optional
        ``iso``: the level (default: the middle of the value range).
    color : (3,) sequence of float
        ``iso``: the surface colour.
    early_stop : float
        ``dvr``: rays stop once their opacity reaches this.

    Returns
    -------
    image : Image
        ``image.values`` is a ``(height, width)`` float32 array of raw values.

    Examples
    --------
    >>> import voxray
    >>> ball = voxray.phantoms.ball(32)
    >>> img = voxray.render(ball, "xray", size=64)
    >>> img.values.shape
    (64, 64)
    >>> bool(abs(img.values.max() - 2 * 0.4 * 32) < 0.5)  # through the centre: the diameter
    True
    """
    if not isinstance(volume, Volume):
        raise ParameterError(f"invalid parameter `volume`: must be a voxray.Volume, got {type(volume).__name__}")
    if mode not in MODES + COLOR_MODES:
        raise ParameterError(f"invalid parameter `mode`: must be one of {', '.join(MODES + COLOR_MODES)}, got {mode!r}")
    if interpolation not in INTERPOLATIONS:
        raise ParameterError(
            f"invalid parameter `interpolation`: must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}"
        )
    camera = Camera() if camera is None else camera
    if not isinstance(camera, Camera):
        raise ParameterError(f"invalid parameter `camera`: must be a voxray.Camera, got {type(camera).__name__}")
    width, height = _size(size)
    if step is not None:
        try:
            step = float(step)
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `step`: must be a number, got {step!r}") from None
        if not (np.isfinite(step) and step > 0):
            raise ParameterError(f"invalid parameter `step`: must be finite and positive, got {step}")
    if depth and mode not in ("mip", "minip"):
        raise ParameterError(f"invalid parameter `depth`: is only defined for mip and minip, not {mode!r}")
    background = float(background)
    if not np.isfinite(background):
        raise ParameterError(f"invalid parameter `background`: must be finite, got {background}")
    if jitter is not None and not (isinstance(jitter, (int, np.integer)) and 0 <= jitter < 2**64):
        raise ParameterError(f"invalid parameter `jitter`: must be a seed from 0 to 2**64 - 1, got {jitter!r}")
    settings = {
        "mode": mode,
        "interpolation": interpolation,
        "step": step,
        "jitter": None if jitter is None else int(jitter),
        "background": background,
        "depth": bool(depth),
        "skipping": bool(skipping),
        "threads": resolve_threads(threads),
    }
    from voxray import _core

    if mode in COLOR_MODES:
        return _render_color(volume, mode, camera, width, height, settings, transfer_function, shade, level, color,
                             early_stop)
    out = _core.render(
        volume.data,
        volume.spacing_xyz,
        volume.origin,
        [tuple(c) for c in volume.direction.T],
        camera._core_args(width, height),
        settings,
    )
    return Image(
        values=out["values"],
        depth=out["depth"],
        hit=out["hit"],
        mode=mode,
        step=out["step"],
        camera=out["camera"],
    )


def _render_color(volume, mode, camera, width, height, settings, tf, shade, level, color, early_stop) -> Image:
    from voxray import _core
    from voxray.transfer import TransferFunction

    lo, hi = volume.value_range()
    if tf is None:
        tf = TransferFunction.ramp(lo, hi)
    elif not isinstance(tf, TransferFunction):
        tf = TransferFunction(tf)
    if level is None:
        level = 0.5 * (lo + hi)
    level = float(level)
    if not np.isfinite(level):
        raise ParameterError(f"invalid parameter `level`: must be finite, got {level}")
    early_stop = float(early_stop)
    if not 0 <= early_stop <= 1:
        raise ParameterError(f"invalid parameter `early_stop`: must be in [0, 1], got {early_stop}")
    look = {
        "kind": mode,
        "points": tf._core_points(),
        "reference_step": float(min(volume.spacing)),
        "early_stop": early_stop,
        "shade": bool(shade),
        "back_to_front": False,
        "level": level,
        "color": tuple(float(c) for c in color),
        "lighting": (0.2, 0.7, 0.3, 40.0),
    }
    rgba, depth, cam = _core.render_rgba(
        volume.data, volume.spacing_xyz, volume.origin, [tuple(c) for c in volume.direction.T],
        camera._core_args(width, height), dict(settings, mode="xray", depth=False), look,
    )
    return Image(values=rgba, depth=depth, hit=rgba[..., 3] > 0, mode=mode, step=None, camera=cam)
