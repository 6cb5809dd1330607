"""Several volumes rendered together in one ray pass: label maps, channels, overlays.

A :class:`Layer` is a volume with its own grid and world placement plus how it is shown: a
transfer function, or a colormap over a window (with thresholds for statistical maps), or a
label table. :func:`render_layers` samples every layer at the same world points along each
ray (no volume is resampled as a whole) and combines them:

- ``over``: the layers' samples fused into one (opacities combine as independent layers,
  colours weighted by opacity) and composited front to back, so a map over anatomy or a
  segmentation in a CT is right wherever they overlap in depth;
- ``additive``: each layer composited on its own along the ray, the colours summed
  (microscopy's channel blend);
- ``max``: each layer's maximum along the ray, coloured by its function, summed.

The first layer is the base: its box, crop and clip planes bound the render and the camera
frames it. The step is half the smallest spacing of any layer unless given.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = ["Layer", "render_layers", "slice_layers", "color_layers", "BLENDS", "CHANNEL_COLORS"]

#: How layers combine.
BLENDS = ("over", "additive", "max", "color")

#: Single-colour ramps (black to the colour), the usual microscopy channel colours; the
#: defaults of channels 0, 1, 2, ... in this order.
CHANNEL_COLORS = {
    "green": (0.0, 1.0, 0.0),
    "magenta": (1.0, 0.0, 1.0),
    "cyan": (0.0, 1.0, 1.0),
    "yellow": (1.0, 1.0, 0.0),
    "red": (1.0, 0.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
    "white": (1.0, 1.0, 1.0),
}

# Points a colormap is sampled at along a window (its tables have 256 entries; 32 linear
# pieces follow them closely).
_COLORMAP_POINTS = 33


@dataclass(frozen=True)
class Layer:
    """One volume of a layered render and how it is shown.

    Parameters
    ----------
    volume : Volume
        The voxels and their world placement (any grid; layers need not share one).
    transfer_function : TransferFunction or str, optional
        Colour and opacity of a value (a preset name or a function). Without it (and without
        ``labels``), ``colormap`` over ``window``.
    colormap : str, optional
        A colormap of :mod:`voxray.colormaps` or a channel colour of :data:`CHANNEL_COLORS`
        (a ramp from black); default ``gray``.
    window : (lo, hi), optional
        Values mapped onto the colormap; default the volume's robust range (0.5 to 99.5 %).
    opacity : float
        A colormap layer's opacity at the top of its window, per reference step; for a
        transfer function or labels, a factor on their opacities.
    threshold : float or (lo, hi), optional
        Values strictly between ``lo`` and ``hi`` are transparent (a float ``t`` is
        ``(-t, t)`` for signed maps, and ``(-inf, t)`` when the data has no negative values);
        above ``hi`` the colormap runs over ``[hi, window hi]``, below ``lo`` the
        ``negative_colormap`` over ``[window lo, lo]`` (deepest colour furthest from zero).
    negative_colormap : str
        The colormap of values below the lower threshold.
    ramp : bool
        Colormap layers without a threshold: opacity rises from 0 at the window's bottom to
        ``opacity`` at its top (so the background is clear); False gives the whole window
        ``opacity``.
    labels : LabelTable, str or path, optional
        Show the volume as a label map: nearest sampling (label numbers are never
        interpolated), each label in its table's colour (a table, a label file read by
        :func:`voxray.labels.read_label_table`, or ``"default"`` for distinct colours).
    hidden_labels : sequence of int
        Label values left out (a label list's toggles).
    surface : bool
        A label layer drawn as shaded surfaces: each ray shows the first visible label it
        meets, where the label's smoothed indicator reaches one half, lit by that smoothed
        boundary's normal (not the blocky voxel faces); ``over`` blend only.
    visible : bool
        A hidden layer is left out of the render.
    name : str, optional
        A name for panels and errors.

    Examples
    --------
    >>> import voxray
    >>> from voxray.layers import Layer
    >>> ball = voxray.phantoms.ball(32)
    >>> Layer(ball, colormap="green").colormap
    'green'
    >>> Layer(ball, opacity=2)
    Traceback (most recent call last):
    ...
    voxray._errors.ParameterError: invalid parameter `opacity`: must be in [0, 1], got 2.0
    """

    volume: Volume
    transfer_function: object = None
    colormap: str | None = None
    window: tuple[float, float] | None = None
    opacity: float = 1.0
    threshold: float | tuple[float, float] | None = None
    negative_colormap: str = "cyan"
    ramp: bool = True
    labels: object = None
    hidden_labels: tuple = ()
    surface: bool = False
    visible: bool = True
    name: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.volume, Volume):
            raise ParameterError(f"invalid parameter `volume`: a layer needs a voxray.Volume, got "
                                 f"{type(self.volume).__name__}")
        try:
            opacity = float(self.opacity)
        except (TypeError, ValueError):
            raise ParameterError(f"invalid parameter `opacity`: must be a number, got {self.opacity!r}") from None
        if not 0 <= opacity <= 1:
            raise ParameterError(f"invalid parameter `opacity`: must be in [0, 1], got {opacity}")
        object.__setattr__(self, "opacity", opacity)
        for name in ("colormap", "negative_colormap"):
            value = getattr(self, name)
            if value is not None:
                _check_colormap(value, name)
        if self.labels is not None and (self.transfer_function is not None or self.colormap is not None):
            raise ParameterError("invalid parameter `labels`: a label layer takes its colours from its table, "
                                 "not from a transfer function or colormap")
        if self.surface and self.labels is None:
            raise ParameterError("invalid parameter `surface`: surfaces are drawn of label layers (give labels)")
        if self.window is not None:
            lo, hi = _pair(self.window, "window")
            if not lo < hi:
                raise ParameterError(f"invalid parameter `window`: needs lo < hi, got ({lo:g}, {hi:g})")
            object.__setattr__(self, "window", (lo, hi))

    def transfer(self):
        """The layer's look as one transfer function (its opacity folded in), and whether it
        is sampled nearest (labels).

        Examples
        --------
        >>> import voxray
        >>> from voxray.layers import Layer
        >>> tf, nearest = Layer(voxray.phantoms.ball(16), colormap="red", window=(0, 1)).transfer()
        >>> tf.points[0], tf.points[-1], nearest
        ((0.0, 0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0, 1.0), False)
        """
        from voxray.transfer import TransferFunction, preset, robust_range

        if self.labels is not None:
            from voxray.labels import label_transfer_function

            values = _label_values(self.volume)
            tf = label_transfer_function(_hide(_table(self.labels, values), values, self.hidden_labels), values)
            return _scaled(tf, self.opacity), True
        tf = self.transfer_function
        if tf is not None:
            if isinstance(tf, str):
                tf = preset(tf, robust_range(self.volume.data) if tf in ("mr", "grey") else None)
            elif not isinstance(tf, TransferFunction):
                tf = TransferFunction(tf)
            return _scaled(tf, self.opacity), False
        window = self.window or _window(self.volume)
        return TransferFunction(_colormap_points(self, window)), False


def _label_values(volume: Volume) -> np.ndarray:
    """The label values of ``volume``, found once per volume (``Volume.modified()`` forgets
    them with the rest of what renders keep)."""
    from voxray.labels import _labels_of

    values = volume.__dict__.get("_label_values")
    if values is None:
        values = np.unique(_labels_of(volume))
        volume.__dict__["_label_values"] = values
    return values


def _pair(value, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be (lo, hi), got {value!r}") from None
    if not (np.isfinite(lo) or lo == -np.inf) or not (np.isfinite(hi) or hi == np.inf):
        raise ParameterError(f"invalid parameter `{name}`: must be numbers, got {value!r}")
    return lo, hi


def _check_colormap(name: str, what: str) -> None:
    from voxray.colormaps import COLORMAPS

    if name not in CHANNEL_COLORS and name not in COLORMAPS and name != "grey":
        raise ParameterError(f"invalid parameter `{what}`: must be one of "
                             f"{', '.join(COLORMAPS + tuple(CHANNEL_COLORS))}, got {name!r}")


def _colors(name: str, n: int) -> np.ndarray:
    """``n`` colours evenly along colormap ``name``, dark end first."""
    t = np.linspace(0, 1, n)
    if name in CHANNEL_COLORS:
        return t[:, None] * np.asarray(CHANNEL_COLORS[name])[None, :]
    from voxray.colormaps import colormap_table

    table = colormap_table(name).astype(np.float64) / 255
    return np.stack([np.interp(t * 255, np.arange(256), table[:, c]) for c in range(3)], axis=1)


def _window(volume: Volume) -> tuple[float, float]:
    from voxray.transfer import robust_range

    lo, hi = robust_range(volume.data)
    return (float(lo), float(hi)) if hi > lo else (float(lo), float(lo) + 1.0)


def _colormap_points(layer: Layer, window: tuple[float, float]) -> list[tuple]:
    lo, hi = window
    cmap = layer.colormap or "gray"
    a = layer.opacity
    if layer.threshold is None:
        v = np.linspace(lo, hi, _COLORMAP_POINTS)
        rgb = _colors(cmap, _COLORMAP_POINTS)
        alpha = np.linspace(0, a, _COLORMAP_POINTS) if layer.ramp else np.full(_COLORMAP_POINTS, a)
        return [(float(x), *map(float, c), float(al)) for x, c, al in zip(v, rgb, alpha)]
    t = layer.threshold
    if isinstance(t, (int, float, np.number)):
        t = abs(float(t))
        signed = float(np.nanmin(layer.volume.data)) < 0
        t_lo, t_hi = (-t, t) if signed else (-np.inf, t)
    else:
        t_lo, t_hi = _pair(t, "threshold")
        if not t_lo <= t_hi:
            raise ParameterError(f"invalid parameter `threshold`: needs lo <= hi, got ({t_lo:g}, {t_hi:g})")
    points: list[tuple] = []
    if np.isfinite(t_lo) and lo < t_lo:
        # Below the lower threshold: the negative colormap, deepest at the window's bottom.
        v = np.linspace(lo, t_lo, _COLORMAP_POINTS)
        rgb = _colors(layer.negative_colormap, _COLORMAP_POINTS)[::-1]
        points += [(float(x), *map(float, c), a) for x, c in zip(v, rgb)]
        points.append((t_lo, *map(float, rgb[-1]), 0.0))
    else:
        points.append((min(lo, t_hi), 0.0, 0.0, 0.0, 0.0))
    top = max(hi, t_hi)
    v = np.linspace(t_hi, top, _COLORMAP_POINTS) if top > t_hi else np.array([t_hi])
    rgb = _colors(cmap, len(v))
    points.append((t_hi, *map(float, rgb[0]), 0.0))
    points += [(float(x), *map(float, c), a) for x, c in zip(v, rgb)]
    return points


def _scaled(tf, opacity: float):
    from voxray.transfer import TransferFunction

    if opacity == 1.0:
        return tf
    return TransferFunction([(p[0], p[1], p[2], p[3], p[4] * opacity) for p in tf.points])


def _table(labels, values, warn: bool = True):
    from voxray.labels import LabelTable, default_label_table, read_label_table

    if isinstance(labels, LabelTable):
        table = labels
    elif isinstance(labels, str) and labels == "default":
        return default_label_table(values)
    elif isinstance(labels, (str, os.PathLike)):
        table = read_label_table(labels)
    else:
        raise ParameterError(f"invalid parameter `labels`: must be a LabelTable, a label file or 'default', got "
                             f"{type(labels).__name__}")
    missing = [int(v) for v in table.labels if int(v) not in set(int(x) for x in values)] if warn else []
    if missing:
        import warnings

        warnings.warn(f"the label table names {len(missing)} labels the volume lacks (e.g. {missing[0]})",
                      stacklevel=3)
    return table


def _hide(table, values, hidden):
    """``table`` with the labels ``hidden`` invisible (the default colours for those it lacks)."""
    if not hidden:
        return table
    from dataclasses import replace

    from voxray.labels import LabelTable, default_label_table

    fallback = default_label_table(sorted(set(int(v) for v in values) | set(int(h) for h in hidden)))
    entries = dict(table.labels)
    for h in hidden:
        h = int(h)
        entries[h] = replace(entries.get(h, fallback[h]), visible=False)
    return LabelTable(entries)


def label_list(layer: Layer, limit: int = 1000) -> list[dict]:
    """The labels of a label layer's volume with their names and colours (for a label list).

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.layers import Layer, label_list
    >>> lab = voxray.Volume(np.array([[[0, 1], [2, 2]]] * 2, np.uint8))
    >>> [d["value"] for d in label_list(Layer(lab, labels="default"))]
    [1, 2]
    """
    from voxray.labels import _labels_of, default_label_table

    values = np.unique(_labels_of(layer.volume))
    table = _table(layer.labels, values, warn=False)
    fallback = default_label_table(values)
    out = []
    for v in values[:limit]:
        if v == 0:
            continue
        entry = table[int(v)] if int(v) in table else fallback[int(v)]
        out.append({"value": int(v), "name": entry.name, "color": [float(c) for c in entry.color]})
    return out


def color_layers(components: Sequence[Volume], *, opacity: float = 0.5,
                 window: Sequence[float] | None = None) -> list[Layer]:
    """The layers of a colour volume, for ``render_layers(..., blend="color")``.

    Parameters
    ----------
    components : sequence of 3 or 4 Volume
        Red, green, blue and, optionally, opacity, on one grid (the channels of an RGB(A)
        NIfTI, for instance: ``voxray.load(path, channel=c)``).
    opacity : float
        The opacity per reference step of a sample at the top of the window: of the opacity
        component when there are four, else of the brightest colour component (black is
        clear).
    window : (lo, hi), optional
        The values shown from none to full colour (and opacity). Default: ``(0, 255)`` for
        uint8 components, else the components' common value range.

    Returns
    -------
    list of Layer
        Each colour layer gives its own component of a sample's colour, linear over the
        window.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.layers import color_layers, render_layers
    >>> shape = (8, 8, 8)
    >>> red = voxray.Volume(np.full(shape, 255, np.uint8))
    >>> black = voxray.Volume(np.zeros(shape, np.uint8))
    >>> img = render_layers(color_layers([red, black, black]), blend="color", size=8, background=None)
    >>> rgba = img.values[4, 4]
    >>> bool(rgba[1] == rgba[2] == 0 and np.isclose(rgba[0], rgba[3]))  # pure red
    True
    """
    from voxray.transfer import TransferFunction

    comps = list(components)
    if len(comps) not in (3, 4) or not all(isinstance(c, Volume) for c in comps):
        raise ParameterError(f"invalid parameter `components`: 3 or 4 volumes (red, green, blue, opacity), "
                             f"got {len(comps)}")
    if any(c.shape != comps[0].shape for c in comps):
        raise ParameterError("invalid parameter `components`: the components differ in shape: "
                             + ", ".join("x".join(map(str, c.shape)) for c in comps))
    if not (np.isfinite(opacity) and opacity > 0):
        raise ParameterError(f"invalid parameter `opacity`: must be positive, got {opacity!r}")
    if window is None:
        if all(c.dtype == np.uint8 for c in comps[:3]):
            lo, hi = 0.0, 255.0
        else:
            ranges = [c.value_range() for c in comps[:3]]
            lo, hi = min(float(r[0]) for r in ranges), max(float(r[1]) for r in ranges)
    else:
        lo, hi = _pair(window, "window")
    if not hi > lo:
        hi = lo + 1.0
    op = float(opacity)
    from_brightness = len(comps) == 3
    layers = []
    for k, c in enumerate(comps[:3]):
        top = [0.0, 0.0, 0.0]
        top[k] = 1.0
        # With an opacity component the colour layers are opaque, so that no colour is lost
        # where their own opacity would be zero; without one, opacity rises with brightness.
        a0, a1 = (0.0, op) if from_brightness else (1.0, 1.0)
        layers.append(Layer(c, transfer_function=TransferFunction([(lo, 0.0, 0.0, 0.0, a0), (hi, *top, a1)])))
    if len(comps) == 4:
        a = comps[3]
        alo, ahi = (0.0, 255.0) if a.dtype == np.uint8 else tuple(float(x) for x in a.value_range())
        if not ahi > alo:
            ahi = alo + 1.0
        layers.append(Layer(a, transfer_function=TransferFunction([(alo, 1, 1, 1, 0.0), (ahi, 1, 1, 1, op)])))
    return layers


def render_layers(
    layers: Sequence[Layer | Volume],
    camera=None,
    *,
    blend: str = "over",
    size: int | Sequence[int] = 512,
    step: float | None = None,
    reference_step: float | None = None,
    early_stop: float = 0.99,
    background: float | Sequence[float] | None = 0.0,
    lighting: Sequence[float] = (0.2, 0.7, 0.3, 40.0),
    light: Sequence[float] | None = None,
    jitter: int | None = None,
    threads: int | None = None,
    clip_planes: Sequence = (),
    crop: Sequence[float] | None = None,
    execution=None,
    max_samples: float = 2.0e11,
    cancel=None,
    skipping: bool = True,
):
    """Render several volumes together in one ray pass.

    Parameters
    ----------
    layers : sequence of Layer (or Volume)
        The first visible layer is the base: its box, ``crop`` and ``clip_planes`` bound the
        render and the camera frames it. A bare Volume is ``Layer(volume)``. At most 8.
    camera : Camera, optional
        As for :func:`voxray.render`.
    blend : {"over", "additive", "max", "color"}
        ``over``: samples fused and composited in depth order; ``additive``: per-layer
        composites summed (the sum of the single-layer renders); ``max``: per-layer maxima
        coloured and summed; ``color``: a colour volume, three layers giving each sample's
        red, green and blue and a fourth its opacity (see :func:`color_layers`).
    size, step, jitter, threads, clip_planes, crop, execution, max_samples, cancel, skipping
        As for :func:`voxray.render`; ``step`` defaults to half the smallest spacing of any
        layer. Skipping jumps over the runs of samples where no layer adds anything (outside
        its box, or in min/max blocks its function leaves clear): the picture is the same.
    reference_step : float, optional
        World length the opacities are given for; default the smallest spacing of any layer.
    early_stop : float
        Rays stop at this opacity.
    background : float or (r, g, b) or None
        Colour behind the volume (None keeps the transparent premultiplied image).
    lighting, light
        Blinn-Phong weights ``(ambient, diffuse, specular, shininess)`` and the light's world
        direction (default a headlight) of label surfaces.

    Returns
    -------
    Image
        Premultiplied RGBA in ``values`` and the depth where the opacity passed one half.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.layers import Layer, render_layers
    >>> ball = voxray.phantoms.ball(32)
    >>> img = render_layers([Layer(ball, colormap="green"), Layer(ball, colormap="magenta")],
    ...                     blend="additive", size=32, background=None)
    >>> img.values.shape, bool(img.values[16, 16, 1] > 0 and img.values[16, 16, 0] > 0)
    ((32, 32, 4), True)
    """
    from voxray import _core
    from voxray.image import Image
    from voxray.render import _cancel_arg

    plan = _plan(layers, camera, blend=blend, size=size, step=step, reference_step=reference_step,
                 early_stop=early_stop, background=background, lighting=lighting, light=light, jitter=jitter,
                 threads=threads, clip_planes=clip_planes, crop=crop, execution=execution,
                 max_samples=max_samples, skipping=skipping)
    p = plan.prepared
    args = [dict(a, volume=ly.volume._core()) for a, ly in zip(plan.args, plan.shown)]
    rgba, depth, cam = _core.render_layers(args, p.camera._core_args(p.width, p.height), dict(p.settings, depth=False),
                                           blend, plan.reference_step, plan.early_stop, plan.lighting,
                                           _cancel_arg(cancel))
    return Image(values=rgba, depth=depth, hit=rgba[..., 3] > 0, mode="dvr", step=None, camera=cam,
                 background=p.background)


@dataclass(frozen=True)
class _LayerPlan:
    """A layered render's checked arguments, as whole and bricked renders share them."""

    shown: list
    #: Per shown layer, the core's layer argument less its volume.
    args: list
    prepared: object
    blend: str
    reference_step: float
    early_stop: float
    lighting: tuple
    #: The step along the rays (half the finest spacing of any layer unless given).
    step: float


def _plan(layers, camera=None, *, blend="over", size=512, step=None, reference_step=None, early_stop=0.99,
          background=0.0, lighting=(0.2, 0.7, 0.3, 40.0), light=None, jitter=None, threads=None, clip_planes=(),
          crop=None, execution=None, max_samples=2.0e11, skipping=True) -> _LayerPlan:
    from voxray.render import _look, prepare

    if blend not in BLENDS:
        raise ParameterError(f"invalid parameter `blend`: must be one of {', '.join(BLENDS)}, got {blend!r}")
    given = [ly if isinstance(ly, Layer) else Layer(ly) for ly in layers]
    shown = [ly for ly in given if ly.visible]
    if not shown:
        raise ParameterError("invalid parameter `layers`: no visible layer to render")
    if len(shown) > 8:
        raise ParameterError(f"invalid parameter `layers`: at most 8 layers, got {len(shown)}")
    base = shown[0].volume
    p = prepare(base, "dvr", camera=camera, size=size, step=step, background=background, jitter=jitter,
                threads=threads, clip_planes=clip_planes, crop=crop, transfer_function=((0, 0, 0, 0, 0),),
                early_stop=early_stop, execution=execution, max_samples=max_samples, skipping=skipping)
    if reference_step is None:
        reference_step = min(min(ly.volume.spacing) for ly in shown)
    reference_step = float(reference_step)
    if not (np.isfinite(reference_step) and reference_step > 0):
        raise ParameterError(f"invalid parameter `reference_step`: must be positive, got {reference_step}")
    if blend == "color" and len(shown) not in (3, 4):
        raise ParameterError(f"invalid parameter `layers`: the color blend takes 3 visible layers (red, green, "
                             f"blue) or 4 (and opacity), got {len(shown)}")
    if blend != "over" and any(ly.surface for ly in shown):
        raise ParameterError("invalid parameter `surface`: label surfaces are drawn with blend='over'")
    look = _look(base, "dvr", ((0, 0, 0, 0, 0),), False, light, lighting, False, None, (1, 1, 1), early_stop)
    args = []
    for ly in shown:
        tf, nearest = ly.transfer()
        if nearest and ly.volume.dtype == np.float32 and ly.volume.data.max(initial=0) >= 2**24:
            raise ParameterError("invalid parameter `labels`: label values from 2^24 on are not exact as float32")
        args.append({"points": tf._core_look()["points"], "nearest": nearest, "surface": bool(ly.surface)})
    ray_step = p.settings["step"]
    if ray_step is None:
        ray_step = 0.5 * min(min(ly.volume.spacing) for ly in shown)
    return _LayerPlan(shown=shown, args=args, prepared=p, blend=blend, reference_step=reference_step,
                      early_stop=float(early_stop), lighting=(look["lighting"], look["light"]), step=float(ray_step))


def slice_layers(
    layers: Sequence[Layer | Volume],
    *,
    label_fill: float = 0.35,
    outline: bool = True,
    threads: int | None = None,
    **plane,
) -> np.ndarray:
    """The layers on one plane, as an RGB image: the base in grey (its colormap over its
    window), overlays blended over it by their transfer functions' opacity, label maps as fills
    of ``label_fill`` opacity with their outlines (pixels beside another label) in full colour.

    Every layer is sampled by :func:`voxray.slice` on the base's plane (the same world point
    per pixel; label maps by nearest sampling); ``plane`` takes that function's plane
    arguments (``axis`` with ``index``, or ``point`` and ``normal`` ...).

    Returns
    -------
    (H, W, 3) float32 ndarray
        RGB in ``[0, 1]``, row 0 at the top as :func:`voxray.slice` lays it out.

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray.layers import Layer, slice_layers
    >>> lab = voxray.Volume((voxray.phantoms.ball(16).data > 0.5).astype(np.uint8))
    >>> rgb = slice_layers([voxray.phantoms.ball(16), Layer(lab, labels="default")], axis="z", index=8)
    >>> rgb.shape
    (16, 16, 3)
    """
    from voxray.slicing import slice_volume

    given = [ly if isinstance(ly, Layer) else Layer(ly) for ly in layers]
    shown = [ly for ly in given if ly.visible]
    if not shown:
        raise ParameterError("invalid parameter `layers`: no visible layer to show")
    base = shown[0]
    first = slice_volume(base.volume, interpolation="nearest" if base.labels is not None else "trilinear",
                         threads=threads, **plane)
    h, w = first.values.shape
    rgb = np.zeros((h, w, 3), np.float32)
    for i, ly in enumerate(shown):
        if i == 0:
            s = first
        else:
            s = slice_volume(ly.volume, point=first.centre, normal=first.normal, up=first.up,
                             pixel_size=first.pixel_size, size=(w, h), threads=threads,
                             interpolation="nearest" if ly.labels is not None else "trilinear")
        v = s.values
        inside = np.isfinite(v)
        if ly.labels is not None:
            colour, alpha = _label_colours(ly, v, inside, label_fill, outline)
        elif i == 0 and ly.transfer_function is None:
            window = ly.window or _window(ly.volume)
            t = np.clip((np.nan_to_num(v, nan=window[0]) - window[0]) / (window[1] - window[0]), 0, 1)
            colour = _colors(ly.colormap or "gray", 256)[np.round(t * 255).astype(int)]
            alpha = np.where(inside, 1.0, 0.0)
        else:
            tf, _ = ly.transfer()
            pts = np.asarray(tf.points)
            vv = np.nan_to_num(v, nan=pts[0, 0])
            colour = np.stack([np.interp(vv, pts[:, 0], pts[:, k]) for k in (1, 2, 3)], -1)
            alpha = np.where(inside, np.interp(vv, pts[:, 0], pts[:, 4]), 0.0)
            if i == 0:
                alpha = np.where(inside, 1.0, 0.0)  # the base is opaque: its grey is the picture
        rgb = rgb * (1 - alpha[..., None]) + colour * alpha[..., None]
    return np.clip(rgb, 0, 1).astype(np.float32)


def _label_colours(ly: Layer, v: np.ndarray, inside: np.ndarray, fill: float, outline: bool):
    """Per pixel of a label slice: the label's colour and its opacity (fill, outline)."""
    lab = np.where(inside, v, 0).astype(np.int64)
    values = np.unique(lab)
    table = _hide(_table(ly.labels, values, warn=False), values, ly.hidden_labels)  # a slice shows some labels
    from voxray.labels import default_label_table

    fallback = default_label_table(values)
    lut_v = values
    cols = np.zeros((len(values), 3))
    shown = np.zeros(len(values))
    for k, val in enumerate(values):
        entry = table[int(val)] if int(val) in table else fallback[int(val)]
        cols[k] = entry.color
        shown[k] = 0.0 if (val == 0 or not entry.visible) else entry.opacity * ly.opacity
    idx = np.searchsorted(lut_v, lab)
    colour = cols[idx]
    alpha = shown[idx] * fill
    if outline:
        edge = np.zeros(lab.shape, bool)
        edge[1:] |= lab[1:] != lab[:-1]
        edge[:-1] |= lab[:-1] != lab[1:]
        edge[:, 1:] |= lab[:, 1:] != lab[:, :-1]
        edge[:, :-1] |= lab[:, :-1] != lab[:, 1:]
        alpha = np.where(edge & (lab > 0), shown[idx], alpha)
    return colour, alpha
