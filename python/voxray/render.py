"""The render entry point: validation at the edge, then one call into the core."""

from __future__ import annotations

from dataclasses import dataclass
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
#: How much wider than the box the default framing is when the box is drawn.
BOX_MARGIN = 1.1

#: Largest image side in pixels.
MAX_SIZE = 16384


def resolve_threads(threads: int | None) -> int | None:
    """The thread count to use: ``threads``, else ``$VOXRAY_THREADS`` (read once per
    process), else all cores (None).

    Examples
    --------
    >>> from voxray.render import resolve_threads
    >>> resolve_threads(2)
    2
    """
    from voxray._execution import execution_args

    return execution_args(threads)["threads"]


def _size(size: int | Sequence[int]) -> tuple[int, int]:
    def whole(v) -> int:
        if isinstance(v, (bool, str, bytes)) or not isinstance(v, (int, np.integer, float, np.floating)):
            raise TypeError
        if isinstance(v, (float, np.floating)) and not float(v).is_integer():
            raise ValueError
        return int(v)

    try:
        if isinstance(size, (str, bytes)):
            raise TypeError
        w = h = whole(size) if np.isscalar(size) else None
        if w is None:
            w, h = (whole(v) for v in size)  # type: ignore[union-attr]
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"invalid parameter `size`: must be N or (width, height) in whole pixels, got "
                             f"{str(size)[:40]!r}") from None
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
    background: float | Sequence[float] | None = 0.0,
    jitter: int | None = None,
    threads: int | None = None,
    skipping: bool = True,
    clip_planes: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
    crop: Sequence[float] | None = None,
    transfer_function=None,
    shade: bool = False,
    light: Sequence[float] | None = None,
    lighting: Sequence[float] = (0.2, 0.7, 0.3, 40.0),
    preintegrate: bool = False,
    iso_level: float | None = None,
    color: Sequence[float] = (0.9, 0.85, 0.75),
    early_stop: float = 0.99,
    mesh=None,
    box: bool = False,
    execution=None,
    max_samples: float = 2.0e11,
    cancel=None,
    level: float | None = None,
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
        crossing of ``iso_level``, shaded. The colour modes give premultiplied RGBA.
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
    background : float, (r, g, b) or None
        Projections: the value of pixels whose ray misses the volume. Colour modes: the grey
        level or RGB the picture is laid over when written (None: a transparent RGBA PNG);
        ``image.values`` stays premultiplied RGBA over nothing.
    jitter : int, optional
        Seed of a per-pixel random offset of the samples against wood-grain artifacts; the
        same seed gives the same image.
    threads : int, optional
        Worker threads; default ``$VOXRAY_THREADS`` or all cores. The image does not depend
        on it.
    skipping : bool
        Skip empty bricks and stop rays early; the image is identical either way.
    clip_planes : sequence of (point, normal)
        Up to six planes in world coordinates (x, y, z); each keeps the side its normal
        points into. Every mode honours them.
    crop : (x0, x1, y0, y1, z0, z1), optional
        Keep only the world-axis-aligned box between these bounds.
    transfer_function : TransferFunction, TransferFunction2D or str, optional
        ``dvr``: colour and opacity per value (and gradient), or a preset name from
        :data:`voxray.transfer.PRESETS` (default ``"auto"``: chosen from the data so that the
        object shows, see :func:`voxray.transfer.auto_transfer_function`).
    shade : bool
        ``dvr``: Blinn-Phong shading by the gradient (``iso`` is always shaded).
    light : (x, y, z), optional
        World direction from the scene toward the light; default a headlight.
    lighting : (ambient, diffuse, specular, shininess)
        Blinn-Phong weights for ``dvr`` with ``shade`` and for ``iso``.
    preintegrate : bool
        ``dvr``: composite pre-integrated segments between samples (1D transfer functions),
        which removes the slab artifacts of sharp transfer functions without jitter's noise.
    iso_level : float, optional
        ``iso``: the level (default: the middle of the value range).
    color : (3,) sequence of float
        ``iso``: the surface colour.
    early_stop : float
        ``dvr``: rays stop once their opacity reaches this.
    mesh : Mesh, optional
        Colour modes: a surface drawn inside the volume, composited by depth.
    box : bool
        Colour modes: draw the volume's bounding box, its x, y and z edges red, green and blue,
        hidden where the volume in front is opaque. With the default framing the view then
        leaves a margin round the box (``BOX_MARGIN``), so that its edges show in face-on views.
    execution : Execution, optional
        Vector kernels, fast paths and thread pinning (:class:`voxray.Execution`); the image
        is the same either way (default: what the environment says, see
        ``docs/conventions.md``).
    max_samples : float
        Refuse (``LimitError``, before any work) a render that would take more samples than
        this: pixels times the samples of a ray through the volume's diagonal. The default
        is some minutes of work on two cores.
    cancel : Cancel, optional
        Set it (``cancel.cancel()``) from another thread to stop the render, which then
        raises ``CancelledError``.
    level : float, optional
        Deprecated name of ``iso_level``.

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
    if level is not None:
        from voxray.options import deprecated

        deprecated("level", "iso_level")
        iso_level = level if iso_level is None else iso_level
    if mode in MODES and (mesh is not None or box):
        raise ParameterError("invalid parameter `mesh`: meshes and the box overlay go with dvr and iso")
    if box and isinstance(camera, Camera) and camera.view_width is None:
        camera = camera.replace(zoom=camera.zoom / BOX_MARGIN)
    elif box and camera is None:
        camera = Camera(zoom=1 / BOX_MARGIN)
    p = prepare(volume, mode, camera=camera, size=size, step=step, interpolation=interpolation, depth=depth,
                background=background, jitter=jitter, threads=threads, skipping=skipping, clip_planes=clip_planes,
                crop=crop, transfer_function=transfer_function, shade=shade, light=light, lighting=lighting,
                preintegrate=preintegrate, iso_level=iso_level, color=color, early_stop=early_stop, execution=execution,
                max_samples=max_samples)
    camera, width, height, settings = p.camera, p.width, p.height, p.settings
    from voxray import _core

    if mode in COLOR_MODES:
        return _render_color(volume, mode, camera, width, height, settings, p.look, p.background, mesh, box,
                             cancel)
    out = _core.render(volume._core(), camera._core_args(width, height), settings, _cancel_arg(cancel))
    return Image(
        values=out["values"],
        depth=out["depth"],
        hit=out["hit"],
        mode=mode,
        step=out["step"],
        camera=out["camera"],
    )


@dataclass
class Prepared:
    """A render's arguments, validated and in the form the core takes."""

    camera: Camera
    width: int
    height: int
    settings: dict
    look: dict | None
    background: object


def prepare(
    volume: Volume,
    mode: str,
    *,
    camera=None,
    size=512,
    step=None,
    interpolation="trilinear",
    depth=False,
    background=0.0,
    jitter=None,
    threads=None,
    skipping=True,
    clip_planes=(),
    crop=None,
    transfer_function=None,
    shade=False,
    light=None,
    lighting=(0.2, 0.7, 0.3, 40.0),
    preintegrate=False,
    iso_level=None,
    color=(0.9, 0.85, 0.75),
    early_stop=0.99,
    execution=None,
    max_samples=2.0e11,
) -> Prepared:
    """Validate the arguments of :func:`render` (see there) at the API edge.

    Examples
    --------
    >>> import voxray
    >>> from voxray.render import prepare
    >>> prepare(voxray.phantoms.ball(8), "mip", size=16).settings["mode"]
    'mip'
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
    camera = camera.framing(volume.box_corners())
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
    if mode in MODES:
        try:
            background = float(background)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `background`: must be a number for {mode}, got {background!r}") from None
        if not np.isfinite(background):
            raise ParameterError(f"invalid parameter `background`: must be finite, got {background}")
    if jitter is not None and not (isinstance(jitter, (int, np.integer)) and 0 <= jitter < 2**64):
        raise ParameterError(f"invalid parameter `jitter`: must be a seed from 0 to 2**64 - 1, got {jitter!r}")
    from voxray._execution import execution_args

    settings = {
        # Colour renders draw their look; the mode names projections only.
        "mode": mode if mode in MODES else None,
        "interpolation": interpolation,
        "step": step,
        "jitter": None if jitter is None else int(jitter),
        "background": background if mode in MODES else 0.0,
        "depth": bool(depth),
        "skipping": bool(skipping),
        "exec": execution_args(threads, execution),
        "max_samples": _max_samples(max_samples),
        "clip_planes": _clip_planes(clip_planes),
        "crop": _crop(crop),
    }
    look = None
    if mode in COLOR_MODES:
        look = _look(volume, mode, transfer_function, shade, light, lighting, preintegrate, iso_level, color, early_stop)
        background = _color_background(background)
    return Prepared(camera, width, height, settings, look, background)


def _vector(v, name: str) -> tuple[float, float, float]:
    try:
        x = tuple(float(c) for c in v)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be three numbers, got {v!r}") from None
    if len(x) != 3 or not all(np.isfinite(x)):
        raise ParameterError(f"invalid parameter `{name}`: must be three finite numbers, got {v!r}")
    return x  # type: ignore[return-value]


def _clip_planes(planes) -> list:
    try:
        planes = list(planes)
    except TypeError:
        raise ParameterError("invalid parameter `clip_planes`: must be a list of (point, normal)") from None
    if len(planes) > 6:
        raise ParameterError(f"invalid parameter `clip_planes`: at most 6 planes, got {len(planes)}")
    out = []
    for p in planes:
        try:
            point, normal = p
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `clip_planes`: each plane is (point, normal), got {p!r}") from None
        point, normal = _vector(point, "clip_planes"), _vector(normal, "clip_planes")
        if not any(normal):
            raise ParameterError("invalid parameter `clip_planes`: a normal must not be zero")
        out.append((point, normal))
    return out


def _crop(crop):
    if crop is None:
        return None
    try:
        b = [float(v) for v in np.asarray(crop, dtype=float).ravel()]
    except (TypeError, ValueError):
        b = []
    if len(b) != 6 or not all(np.isfinite(b)):
        raise ParameterError(f"invalid parameter `crop`: must be six finite numbers x0, x1, y0, y1, z0, z1, got {crop!r}")
    if b[0] > b[1] or b[2] > b[3] or b[4] > b[5]:
        raise ParameterError(f"invalid parameter `crop`: each minimum must not exceed its maximum, got {b}")
    return ((b[0], b[2], b[4]), (b[1], b[3], b[5]))


def _color_background(background):
    if background is None:
        return None
    if isinstance(background, (int, float, np.number)) and not isinstance(background, bool):
        background = (background,) * 3
    bg = _vector(background, "background")
    if not all(0 <= c <= 1 for c in bg):
        raise ParameterError(f"invalid parameter `background`: colour channels must be in [0, 1], got {bg}")
    return bg


def _look(volume, mode, tf, shade, light, lighting, preintegrate, level, color, early_stop) -> dict:
    from voxray.transfer import TransferFunction, TransferFunction2D, auto_transfer_function, preset, robust_range

    if tf is None or tf == "auto":
        tf = auto_transfer_function(volume)
    if isinstance(tf, str):
        tf = preset(tf, robust_range(volume.data) if tf in ("mr", "grey") else None)
    elif not isinstance(tf, (TransferFunction, TransferFunction2D)):
        tf = TransferFunction(tf)
    if preintegrate and not isinstance(tf, TransferFunction):
        raise ParameterError("invalid parameter `preintegrate`: needs a 1D transfer function")
    if level is None:
        # Only iso needs it (and reading a lazy volume's range would load it whole).
        lo, hi = volume.value_range() if mode == "iso" else (0.0, 0.0)
        level = 0.5 * (lo + hi)
    level = float(level)
    if not np.isfinite(level):
        raise ParameterError(f"invalid parameter `iso_level`: must be finite, got {level}")
    early_stop = float(early_stop)
    if not 0 <= early_stop <= 1:
        raise ParameterError(f"invalid parameter `early_stop`: must be in [0, 1], got {early_stop}")
    try:
        weights = tuple(float(w) for w in lighting)
    except (TypeError, ValueError):
        weights = ()
    if len(weights) != 4 or not all(np.isfinite(weights)) or min(weights) < 0 or weights[3] <= 0:
        raise ParameterError(
            f"invalid parameter `lighting`: must be (ambient, diffuse, specular, shininess) >= 0, got {lighting!r}"
        )
    return {
        "kind": mode,
        **tf._core_look(),
        "reference_step": float(min(volume.spacing)),
        "early_stop": early_stop,
        "shade": bool(shade),
        "back_to_front": False,
        "level": level,
        "color": _vector(color, "color"),
        "lighting": weights,
        "light": None if light is None else _vector(light, "light"),
        "preintegrated": bool(preintegrate),
    }


def _max_samples(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `max_samples`: must be a number, got {value!r}") from None
    if not v > 0:
        raise ParameterError(f"invalid parameter `max_samples`: must be positive, got {v}")
    return v


def _cancel_arg(cancel):
    if cancel is None:
        return None
    from voxray.cancel import Cancel

    if not isinstance(cancel, Cancel):
        raise ParameterError(f"invalid parameter `cancel`: must be a voxray.Cancel, got {type(cancel).__name__}")
    return cancel._core


def _render_color(volume, mode, camera, width, height, settings, look, background, mesh, box, cancel=None) -> Image:
    from voxray import _core

    behind = None
    if mesh is not None:
        from voxray.mesh import Mesh, render_mesh

        if not isinstance(mesh, Mesh):
            raise ParameterError(f"invalid parameter `mesh`: must be a voxray.Mesh, got {type(mesh).__name__}")
        pic = render_mesh(mesh, camera=camera, size=(width, height), volume=volume, threads=settings["exec"]["threads"])
        behind = (np.ascontiguousarray(pic.rgba, dtype=np.float32), np.ascontiguousarray(pic.depth, np.float32))
    rgba, depth, cam = _core.render_rgba(
        volume._core(), camera._core_args(width, height), dict(settings, depth=False), look, behind, bool(box),
        _cancel_arg(cancel))
    return Image(values=rgba, depth=depth, hit=rgba[..., 3] > 0, mode=mode, step=None, camera=cam,
                 background=background)
