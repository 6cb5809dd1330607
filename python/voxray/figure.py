"""Figure furniture drawn over a rendered picture: a colorbar with the window's values, a scale
bar in world units, and an orientation triad (x, y, z, or R, A, S for medical volumes).

They are drawn on the 8-bit picture (what a PNG holds), never on the raw values.
"""

from __future__ import annotations

import math

import numpy as np

from voxray._errors import ParameterError

__all__ = ["annotate", "nice_ticks", "scale_length"]


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round values between ``lo`` and ``hi`` (steps of 1, 2 or 5 times a power of ten), about
    ``count`` of them, as axes label them.

    Examples
    --------
    >>> from voxray.figure import nice_ticks
    >>> nice_ticks(-1000, 1000)
    [-1000.0, -500.0, 0.0, 500.0, 1000.0]
    >>> nice_ticks(0.0, 0.73)
    [0.0, 0.2, 0.4, 0.6]
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [float(lo)]
    raw = (hi - lo) / max(count - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 5, 10) if m * mag >= raw), default=10 * mag)
    first = math.ceil(lo / step - 1e-9) * step
    out, v = [], first
    while v <= hi + 1e-9 * step:
        out.append(float(f"{round(v / step) * step:.12g}") + 0.0)
        v += step
    return out


def scale_length(pixel: float, width: int, fraction: float = 0.2) -> float:
    """A round world length (1, 2 or 5 times a power of ten) near ``fraction`` of an image
    ``width`` pixels wide whose pixels are ``pixel`` world units.

    Examples
    --------
    >>> from voxray.figure import scale_length
    >>> scale_length(0.5, 512)  # 256 units across: about 51 -> 50
    50.0
    """
    target = pixel * width * fraction
    mag = 10 ** math.floor(math.log10(target))
    return float(max((m * mag for m in (1, 2, 5) if m * mag <= target), default=mag))


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # an old Pillow without sized default fonts
        return ImageFont.load_default()


def _label(value: float) -> str:
    return f"{value:.4g}"


def annotate(pixels: np.ndarray, image, *, colorbar: bool = False, window: float | None = None,
             level: float | None = None, colormap: str | None = None, scale_bar: bool = False,
             triad: bool = False, medical: bool = False, units: str = "",
             value_units: str = "") -> tuple[np.ndarray, dict]:
    """``pixels`` (the picture of ``image`` in 8 bits) with the furniture asked for, and where it
    went: ``{"ticks": [(value, row), ...], "bar": (x0, x1, y_top, y_bottom), "scale": (length,
    pixels), "triad": {axis: (dx, dy)}}``.

    Parameters
    ----------
    pixels : (H, W) or (H, W, 3|4) uint8 ndarray
        The picture, as :meth:`voxray.Image.to_uint8` gives it.
    image : Image
        The render it shows (its mode, values and camera).
    colorbar : bool
        Projections: a vertical bar of the colormap on the right from ``level - window / 2``
        (bottom) to ``level + window / 2`` (top), ticks labelled with those values (the
        picture's own range when no window is given).
    scale_bar : bool
        Orthographic cameras: a bar of a round world length at the bottom left, labelled in
        ``units`` (the world's length unit; ``value_units`` labels the colorbar's values).
    triad : bool
        The world axes as seen by the camera, at the bottom right: x, y, z in red, green, blue,
        or R, A, S for a ``medical`` volume.

    Examples
    --------
    >>> import voxray
    >>> from voxray.figure import annotate
    >>> img = voxray.render(voxray.phantoms.ball(16), "mip", size=96)
    >>> out, where = annotate(img.to_uint8(), img, colorbar=True, scale_bar=True, triad=True)
    >>> out.shape, [round(v, 2) for v, _ in where["ticks"]][:2]
    ((96, 96, 3), [0.0, 0.5])
    """
    from PIL import Image as PILImage
    from PIL import ImageDraw

    from voxray.colormaps import apply_colormap

    if (window is None) != (level is None):
        raise ParameterError("invalid parameter `window`: window and level go together; give both or neither")
    rgb = pixels if pixels.ndim == 3 else np.repeat(pixels[..., None], 3, axis=2)
    alpha = rgb[..., 3:4] if rgb.shape[-1] == 4 else None
    pic = PILImage.fromarray(np.ascontiguousarray(rgb[..., :3]))
    draw = ImageDraw.Draw(pic)
    h, w = rgb.shape[:2]
    font = _font(max(9, h // 40))
    where: dict = {}
    if colorbar:
        if image.values.ndim != 2:
            raise ParameterError("invalid parameter `colorbar`: a colorbar goes with the projection modes "
                                 "(xray, mip, minip, average)")
        if window is None:
            v = image.values[image.hit & np.isfinite(image.values)] if image.hit is not None else image.values
            lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
        else:
            lo, hi = float(level) - float(window) / 2, float(level) + float(window) / 2
        bw = max(6, w // 40)
        x1 = w - max(40, w // 8)
        x0 = x1 - bw
        top, bottom = int(0.2 * h), int(0.8 * h)
        n = max(bottom - top, 2)
        column = hi - (hi - lo) * np.arange(n) / (n - 1)  # top row: hi
        bar = apply_colormap(np.repeat(column[:, None], bw, axis=1), colormap or "gray",
                             hi - lo if hi > lo else 1.0, (hi + lo) / 2)
        pic.paste(PILImage.fromarray(bar), (x0, top))
        draw.rectangle([x0 - 1, top - 1, x1, top + n], outline=(200, 200, 200))
        ticks = []
        for t in nice_ticks(lo, hi):
            row = top + round((hi - t) / (hi - lo) * (n - 1)) if hi > lo else top
            draw.line([x1, row, x1 + 4, row], fill=(230, 230, 230))
            draw.text((x1 + 6, row), _label(t) + (f" {value_units}" if value_units else ""), fill=(230, 230, 230),
                      font=font,
                      anchor="lm")
            ticks.append((t, row))
        where["ticks"], where["bar"] = ticks, (x0, x1, top, top + n - 1)
    cam = image.camera or {}
    if scale_bar:
        if cam.get("perspective"):
            raise ParameterError("invalid parameter `scale_bar`: a perspective picture has no single scale; "
                                 "use an orthographic camera")
        length = scale_length(float(cam["pixel"]), w)
        npx = round(length / float(cam["pixel"]))
        x0, y = max(8, w // 32), h - max(12, h // 20)
        draw.rectangle([x0, y - 2, x0 + npx, y + 2], fill=(255, 255, 255))
        draw.text((x0 + npx / 2, y - 5), f"{length:g} {units or 'units'}", fill=(255, 255, 255), font=font,
                  anchor="ms")
        where["scale"] = (length, npx)
    if triad:
        right, up = np.asarray(cam["right"], float), np.asarray(cam["up"], float)
        size = max(14, min(w, h) // 10)
        cx, cy = w - size - max(8, w // 32), h - size - max(8, h // 32)
        names = ("R", "A", "S") if medical else ("x", "y", "z")
        colours = ((230, 60, 60), (60, 200, 60), (80, 120, 255))
        where["triad"] = {}
        for k in range(3):
            e = np.eye(3)[k]
            dx, dy = float(e @ right) * size, -float(e @ up) * size
            draw.line([cx, cy, cx + dx, cy + dy], fill=colours[k], width=2)
            draw.text((cx + 1.25 * dx, cy + 1.25 * dy), names[k], fill=colours[k], font=font, anchor="mm")
            where["triad"][names[k]] = (dx, dy)
    out = np.asarray(pic)
    if alpha is not None:  # what was drawn is opaque; the rest keeps its own alpha
        drawn = np.any(out != rgb[..., :3], axis=2, keepdims=True)
        out = np.concatenate([out, np.where(drawn, 255, alpha)], axis=2)
    return out.astype(np.uint8), where
