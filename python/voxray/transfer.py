"""Transfer functions: value (and gradient magnitude) -> colour and opacity, in data units.

Two kinds, both saved as JSON:

- :class:`TransferFunction`: piecewise-linear RGBA over the value, optionally with opacity
  modulated by the gradient magnitude (``gradient_opacity``)::

      {"points": [[value, r, g, b, a], ...], "gradient_opacity": [[gradient, factor], ...]}

- :class:`TransferFunction2D`: rectangles over (value, gradient magnitude), as in ParaView's
  2D transfer function editor, to pick out the boundaries between materials::

      {"regions": [{"value": [lo, hi], "gradient": [lo, hi], "color": [r, g, b], "opacity": a}]}

Opacities are per ``reference_step`` of world length (the volume's smallest spacing), so the
same function gives the same look at any sample step. Gradient magnitudes are in value units
per world unit.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Sequence, Union

import numpy as np

from voxray._errors import ParameterError, ReadError

__all__ = ["TransferFunction", "TransferFunction2D", "PRESETS", "preset", "auto_transfer_function", "otsu_threshold",
           "load_transfer_function"]

#: Built-in transfer functions: CT ones in Hounsfield units, the others over the data's range.
PRESETS = ("auto", "ct-bone", "ct-soft", "ct-angio", "mr", "grey")

_CT = {
    # Bone: clear below 150 HU, ivory and nearly opaque above 700 HU.
    "ct-bone": [(-1024, 0, 0, 0, 0), (150, 0.85, 0.75, 0.6, 0), (300, 0.95, 0.85, 0.7, 0.25),
                (700, 1, 0.95, 0.85, 0.8), (3071, 1, 1, 1, 0.95)],
    # Soft tissue faint and reddish, fat clear, bone white.
    "ct-soft": [(-1024, 0, 0, 0, 0), (-200, 0.7, 0.45, 0.35, 0), (20, 0.8, 0.45, 0.38, 0.04),
                (80, 0.9, 0.55, 0.45, 0.08), (200, 0.95, 0.9, 0.85, 0.2), (1000, 1, 1, 1, 0.6),
                (3071, 1, 1, 1, 0.7)],
    # Contrast-filled vessels (150-500 HU) red, bone pale.
    "ct-angio": [(-1024, 0, 0, 0, 0), (120, 0.7, 0.05, 0.05, 0), (200, 0.85, 0.15, 0.1, 0.3),
                 (400, 1, 0.5, 0.4, 0.6), (700, 1, 0.95, 0.9, 0.8), (3071, 1, 1, 1, 0.9)],
}
# Relative presets: (fraction of the robust range, r, g, b, a).
_RELATIVE = {
    "mr": [(0.0, 0, 0, 0, 0), (0.15, 0.45, 0.25, 0.2, 0), (0.4, 0.85, 0.6, 0.45, 0.08),
           (0.7, 1, 0.85, 0.7, 0.3), (1.0, 1, 1, 0.95, 0.6)],
    # The lowest tenth stays clear: background noise costs nothing and is skipped.
    "grey": [(0.0, 0, 0, 0, 0), (0.1, 0, 0, 0, 0), (1.0, 1, 1, 1, 0.05)],
}


def _problem(message: str) -> ParameterError:
    return ParameterError(f"invalid parameter `transfer_function`: {message}")


def _unit(x: float, what: str) -> float:
    if not (math.isfinite(x) and 0 <= x <= 1):
        raise _problem(f"{what} {x:g} is outside 0..1")
    return x


class TransferFunction:
    """A piecewise-linear RGBA transfer function with control points in data units.

    Parameters
    ----------
    points : sequence of (value, r, g, b, a)
        Control points in increasing value order; colours and opacities in ``[0, 1]``. The
        opacity is per ``reference_step`` of world length (default: the volume's smallest
        spacing), so the same function gives the same look at any sample step. Below the
        first and above the last point the end colours hold.
    gradient_opacity : sequence of (gradient, factor), optional
        Multiply each sample's opacity by this piecewise-linear factor of the gradient
        magnitude (value units per world unit): a ramp from 0 to 1 brings out boundaries and
        hides uniform regions.

    Examples
    --------
    >>> from voxray import TransferFunction
    >>> tf = TransferFunction([(0, 0, 0, 0, 0), (255, 1, 1, 1, 0.2)])
    >>> tf.points[1]
    (255.0, 1.0, 1.0, 1.0, 0.2)
    >>> TransferFunction([(1, 0, 0, 0, 0), (0, 1, 1, 1, 1)])
    Traceback (most recent call last):
    ...
    voxray._errors.ParameterError: invalid parameter `transfer_function`: values must increase (point 1 at 0 after 1)
    """

    def __init__(
        self,
        points: Sequence[Sequence[float]],
        gradient_opacity: Sequence[Sequence[float]] | None = None,
    ) -> None:
        try:
            pts = [tuple(float(x) for x in p) for p in points]
        except (TypeError, ValueError):
            raise _problem("points must be (value, r, g, b, a)") from None
        if not pts:
            raise _problem("needs at least one point")
        for i, p in enumerate(pts):
            if len(p) != 5:
                raise _problem(f"point {i} has {len(p)} numbers, not 5 (value, r, g, b, a)")
            if not math.isfinite(p[0]):
                raise _problem(f"point {i} has value {p[0]}")
            for name, c in zip(("red", "green", "blue", "opacity"), p[1:]):
                _unit(c, f"{name} of point {i}:")
        for i in range(1, len(pts)):
            if pts[i][0] < pts[i - 1][0]:
                raise _problem(f"values must increase (point {i} at {pts[i][0]:g} after {pts[i - 1][0]:g})")
        self.points = pts
        self.gradient_opacity = None
        if gradient_opacity is not None:
            try:
                g = [tuple(float(x) for x in p) for p in gradient_opacity]
            except (TypeError, ValueError):
                raise _problem("gradient_opacity must be (gradient, factor) pairs") from None
            if not g or any(len(p) != 2 for p in g):
                raise _problem("gradient_opacity must be (gradient, factor) pairs")
            for i, (x, f) in enumerate(g):
                if not (math.isfinite(x) and x >= 0):
                    raise _problem(f"gradient_opacity point {i} has gradient {x:g}; must be >= 0")
                _unit(f, f"gradient_opacity factor of point {i}:")
            if any(b[0] < a[0] for a, b in zip(g, g[1:])):
                raise _problem("gradient_opacity gradients must increase")
            self.gradient_opacity = g

    @classmethod
    def ramp(cls, lo: float, hi: float, opacity: float = 0.05) -> "TransferFunction":
        """A grey ramp from transparent black at ``lo`` to white of ``opacity`` at ``hi``.

        Examples
        --------
        >>> from voxray import TransferFunction
        >>> len(TransferFunction.ramp(0, 100).points)
        2
        """
        return cls([(lo, 0, 0, 0, 0), (hi, 1, 1, 1, opacity)])

    def to_dict(self) -> dict:
        """The JSON form."""
        d: dict = {"points": [list(p) for p in self.points]}
        if self.gradient_opacity is not None:
            d["gradient_opacity"] = [list(p) for p in self.gradient_opacity]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TransferFunction":
        """From the JSON form (see :meth:`to_dict`)."""
        if not isinstance(d, dict) or "points" not in d:
            raise _problem("missing key 'points'")
        return cls(d["points"], d.get("gradient_opacity"))

    def save(self, path: str | os.PathLike) -> Path:
        """Write the function as JSON, atomically.

        Examples
        --------
        >>> import os, tempfile
        >>> from voxray import TransferFunction
        >>> p = TransferFunction.ramp(0, 1).save(os.path.join(tempfile.mkdtemp(), "tf.json"))
        >>> TransferFunction.load(p).points == TransferFunction.ramp(0, 1).points
        True
        """
        return _save(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "TransferFunction":
        """Read a function saved by :meth:`save`; a bad file raises ``ReadError`` naming it."""
        tf = load_transfer_function(path)
        if not isinstance(tf, cls):
            raise ReadError(f"cannot read {str(path)!r}: a 2D transfer function, not a 1D one")
        return tf

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TransferFunction) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return f"TransferFunction({len(self.points)} points)"

    def _core_look(self) -> dict:
        return {
            "points": [(p[0], (p[1], p[2], p[3], p[4])) for p in self.points],
            "regions": None,
            "gradient_opacity": self.gradient_opacity,
        }


class TransferFunction2D:
    """Colour and opacity over (value, gradient magnitude), from rectangles.

    Parameters
    ----------
    regions : sequence of dict
        Each ``{"value": [lo, hi], "gradient": [lo, hi], "color": [r, g, b], "opacity": a}``:
        samples whose value and gradient magnitude (value units per world unit) fall inside get
        that colour and opacity. ``hi`` of the gradient may be ``inf`` (JSON: ``null``). Where
        regions overlap, opacities combine as layers, ``1 - prod(1 - a)``.

    Examples
    --------
    >>> from voxray import TransferFunction2D
    >>> tf = TransferFunction2D([{"value": [100, 300], "gradient": [20, None],
    ...                           "color": [1, 0.9, 0.8], "opacity": 0.5}])
    >>> tf.regions[0]["gradient"]
    [20.0, inf]
    """

    def __init__(self, regions: Sequence[dict]) -> None:
        if not isinstance(regions, (list, tuple)) or not regions:
            raise _problem("a 2D transfer function needs a list of regions")
        out = []
        for i, r in enumerate(regions):
            if not isinstance(r, dict):
                raise _problem(f"region {i} must be an object")
            for key in ("value", "gradient", "color", "opacity"):
                if key not in r:
                    raise _problem(f"region {i} is missing key {key!r}")
            try:
                v = [float(x) for x in r["value"]]
                g = [float(x) if x is not None else math.inf for x in r["gradient"]]
                c = [float(x) for x in r["color"]]
                a = float(r["opacity"])
            except (TypeError, ValueError):
                raise _problem(f"region {i} must hold numbers") from None
            if len(v) != 2 or len(g) != 2 or len(c) != 3:
                raise _problem(f"region {i}: value and gradient are [lo, hi], color is [r, g, b]")
            if not (all(map(math.isfinite, v)) and v[0] <= v[1]):
                raise _problem(f"region {i}: value range {v} must be finite and increasing")
            if not (math.isfinite(g[0]) and 0 <= g[0] <= g[1]):
                raise _problem(f"region {i}: gradient range {g} must start at >= 0 and increase")
            for name, x in zip(("red", "green", "blue"), c):
                _unit(x, f"{name} of region {i}:")
            _unit(a, f"opacity of region {i}:")
            out.append({"value": v, "gradient": g, "color": c, "opacity": a})
        self.regions = out

    def to_dict(self) -> dict:
        """The JSON form (an infinite gradient bound is written as null)."""
        regions = [dict(r, gradient=[x if math.isfinite(x) else None for x in r["gradient"]]) for r in self.regions]
        return {"regions": regions}

    @classmethod
    def from_dict(cls, d: dict) -> "TransferFunction2D":
        """From the JSON form (see :meth:`to_dict`)."""
        if not isinstance(d, dict) or "regions" not in d:
            raise _problem("missing key 'regions'")
        return cls(d["regions"])

    def save(self, path: str | os.PathLike) -> Path:
        """Write the function as JSON, atomically.

        Examples
        --------
        >>> import os, tempfile
        >>> from voxray import TransferFunction2D, load_transfer_function
        >>> tf = TransferFunction2D([{"value": [0, 1], "gradient": [0, None], "color": [1, 1, 1], "opacity": 1}])
        >>> p = tf.save(os.path.join(tempfile.mkdtemp(), "tf2d.json"))
        >>> load_transfer_function(p) == tf
        True
        """
        return _save(path, self.to_dict())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TransferFunction2D) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return f"TransferFunction2D({len(self.regions)} regions)"

    def _core_look(self) -> dict:
        regions = [
            (tuple(r["value"]), tuple(r["gradient"]), (*r["color"], r["opacity"])) for r in self.regions
        ]
        return {"points": [(0.0, (0.0, 0.0, 0.0, 0.0))], "regions": regions, "gradient_opacity": None}


AnyTransferFunction = Union[TransferFunction, TransferFunction2D]


def _save(path, d: dict) -> Path:
    from voxray.image import atomic_write

    text = json.dumps(d, indent=1)
    return atomic_write(path, lambda f: f.write(text.encode()))


def load_transfer_function(path: str | os.PathLike) -> AnyTransferFunction:
    """Read a 1D (``points``) or 2D (``regions``) transfer function from JSON.

    A file that is not valid JSON, misses keys, or holds a bad function raises ``ReadError``
    with the file name and the problem on one line.

    Examples
    --------
    >>> import os, tempfile
    >>> from voxray import load_transfer_function
    >>> p = os.path.join(tempfile.mkdtemp(), "bad.json")
    >>> _ = open(p, "w").write('{"points": [[0, 0, 0, 0, 0], [10, 1, 1, 1, 1.5]]}')
    >>> load_transfer_function(p)
    Traceback (most recent call last):
    ...
    voxray._errors.ReadError: cannot read '...bad.json': opacity of point 1: 1.5 is outside 0..1
    """
    try:
        d = json.loads(Path(path).read_text())
    except OSError as e:
        raise ReadError(f"cannot read {str(path)!r}: {e.strerror or e}") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise ReadError(f"cannot read {str(path)!r}: not JSON ({e})") from None
    try:
        if isinstance(d, dict) and "regions" in d:
            return TransferFunction2D.from_dict(d)
        if isinstance(d, dict) and "points" in d:
            return TransferFunction.from_dict(d)
        raise _problem("missing key 'points' (1D) or 'regions' (2D)")
    except ParameterError as e:
        message = str(e).split(": ", 1)[-1]
        raise ReadError(f"cannot read {str(path)!r}: {message}") from None


def _subsample(data: np.ndarray, n: float = 2e6) -> np.ndarray:
    """About ``n`` finite values of ``data``, every k-th along each axis."""
    a = np.asarray(data)
    stride = max(1, round((a.size / n) ** (1 / max(a.ndim, 1))))
    sub = a[(slice(None, None, stride),) * a.ndim].ravel()
    if not np.issubdtype(sub.dtype, np.integer):
        sub = sub.astype(np.float64, copy=False)
        sub = sub[np.isfinite(sub)]
    return sub


def otsu_threshold(values: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold: the split of the values' histogram with the largest variance between
    the two classes (background and object).

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.transfer import otsu_threshold
    >>> v = np.r_[np.zeros(1000), np.full(200, 10.0)]
    >>> 0 < otsu_threshold(v) < 10
    True
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0 or v.min() == v.max():
        return float(v.min()) if v.size else 0.0
    counts, edges = np.histogram(v, bins=bins)
    mids = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(counts).astype(np.float64)
    w1 = w0[-1] - w0
    m0 = np.cumsum(counts * mids)
    mean0 = m0 / np.maximum(w0, 1)
    mean1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mean0 - mean1) ** 2
    return float(edges[1:][np.argmax(between[:-1])])


def auto_transfer_function(volume) -> "TransferFunction":
    """A first transfer function chosen from the data, so that the first render shows the
    object: ``ct-bone`` for CT (the file says so, or the values are Hounsfield units: air near
    -1000 and bone above 300), ``mr`` over the robust range for MR, and otherwise the values
    below Otsu's threshold (the background) clear, a warm ramp to opacity 0.3 at the object's
    median and 0.6 at its 90th percentile, white and 0.9 at the top.

    Examples
    --------
    >>> import voxray
    >>> from voxray.transfer import auto_transfer_function
    >>> tf = auto_transfer_function(voxray.phantoms.ct_body((24, 32, 32)))  # Hounsfield units
    >>> tf.points == voxray.transfer.preset("ct-bone").points
    True
    """
    modality = (getattr(volume, "modality", None) or "").upper()
    sub = _subsample(volume.data)
    if sub.size == 0:
        return preset("grey", (0.0, 1.0))
    lo, hi = float(sub.min()), float(sub.max())
    if modality == "CT" or (modality in ("", "OT") and lo <= -500 and 300 <= hi <= 5000):
        return preset("ct-bone")
    if modality == "MR":
        return preset("mr", robust_range(volume.data))
    t0 = otsu_threshold(sub)
    obj = sub[sub > t0]
    if obj.size == 0 or hi <= lo:
        return preset("grey", robust_range(volume.data))
    t1, t2 = (float(q) for q in np.quantile(obj, [0.5, 0.9]))
    eps = 1e-3 * (hi - lo)
    t1 = max(t1, t0 + eps)
    t2 = max(t2, t1 + eps)
    top = max(hi, t2 + eps)
    return TransferFunction([(lo, 0, 0, 0, 0), (t0, 0, 0, 0, 0), (t1, 0.8, 0.5, 0.3, 0.3),
                             (t2, 0.9, 0.8, 0.7, 0.6), (top, 1, 1, 1, 0.9)])


def robust_range(data: np.ndarray) -> tuple[float, float]:
    """The 1st and 99.5th percentile of the finite values (on a subsample of large arrays).

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.transfer import robust_range
    >>> lo, hi = robust_range(np.arange(1000.0))
    >>> round(lo), round(hi)
    (10, 994)
    """
    sub = _subsample(data)
    if sub.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(sub, [1.0, 99.5])
    if hi <= lo:
        lo, hi = float(sub.min()), float(sub.max())
    if hi <= lo:
        hi = lo + 1.0
    return float(lo), float(hi)


def preset(name: str, value_range: tuple[float, float] | None = None) -> TransferFunction:
    """A built-in transfer function.

    Parameters
    ----------
    name : {"ct-bone", "ct-soft", "ct-angio", "mr", "grey"}
        CT presets are in Hounsfield units; ``mr`` and ``grey`` are laid over ``value_range``.
        (``"auto"`` needs the volume: see :func:`auto_transfer_function`.)
    value_range : (lo, hi), optional
        Needed by ``mr`` and ``grey``: the values to spread the function over (for a volume,
        :func:`robust_range` of its data).

    Examples
    --------
    >>> from voxray.transfer import preset
    >>> preset("ct-bone").points[0][0]
    -1024.0
    >>> preset("grey", (0, 200)).points[-1]
    (200.0, 1.0, 1.0, 1.0, 0.05)
    >>> preset("grey", (0, 200)).points[1]
    (20.0, 0.0, 0.0, 0.0, 0.0)
    """
    if name in _CT:
        return TransferFunction(_CT[name])
    if name in _RELATIVE:
        if value_range is None:
            raise ParameterError(f"invalid parameter `value_range`: preset {name!r} needs the volume's value range")
        lo, hi = (float(v) for v in value_range)
        return TransferFunction([(lo + f * (hi - lo), *rest) for f, *rest in _RELATIVE[name]])
    if name == "auto":
        raise ParameterError("invalid parameter `preset`: 'auto' is chosen from a volume: "
                             "use auto_transfer_function(volume)")
    raise ParameterError(f"invalid parameter `preset`: must be one of {', '.join(PRESETS)}, got {name!r}")
