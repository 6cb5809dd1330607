"""Transfer functions: value -> colour and opacity, in data units."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from voxray._errors import ParameterError, ReadError

__all__ = ["TransferFunction"]


class TransferFunction:
    """A piecewise-linear RGBA transfer function with control points in data units.

    Parameters
    ----------
    points : sequence of (value, r, g, b, a)
        Control points in increasing value order; colours and opacities in ``[0, 1]``. The
        opacity is per ``reference_step`` of world length (default: the volume's smallest
        spacing), so the same function gives the same look at any sample step.

    Examples
    --------
    >>> from voxray import TransferFunction
    >>> tf = TransferFunction([(0, 0, 0, 0, 0), (255, 1, 1, 1, 0.2)])
    >>> tf.points[1]
    (255.0, 1.0, 1.0, 1.0, 0.2)
    """

    def __init__(self, points: Sequence[Sequence[float]]) -> None:
        try:
            pts = [tuple(float(x) for x in p) for p in points]
        except (TypeError, ValueError):
            raise ParameterError("invalid parameter `transfer_function`: points must be (value, r, g, b, a)") from None
        if not pts or any(len(p) != 5 for p in pts):
            raise ParameterError("invalid parameter `transfer_function`: give points of (value, r, g, b, a)")
        if any(b[0] < a[0] for a, b in zip(pts, pts[1:])):
            raise ParameterError("invalid parameter `transfer_function`: values must increase")
        if any(not (0 <= c <= 1) for p in pts for c in p[1:]):
            raise ParameterError("invalid parameter `transfer_function`: colours and opacities must be in [0, 1]")
        self.points = pts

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

    def save(self, path: str | os.PathLike) -> Path:
        """Write the function as JSON (``{"points": [[value, r, g, b, a], ...]}``)."""
        from voxray.image import atomic_write

        text = json.dumps({"points": [list(p) for p in self.points]}, indent=1)
        return atomic_write(path, lambda f: f.write(text.encode()))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "TransferFunction":
        """Read a function saved by :meth:`save`.

        Examples
        --------
        >>> import os, tempfile
        >>> from voxray import TransferFunction
        >>> p = TransferFunction.ramp(0, 1).save(os.path.join(tempfile.mkdtemp(), "tf.json"))
        >>> TransferFunction.load(p).points == TransferFunction.ramp(0, 1).points
        True
        """
        try:
            return cls(json.loads(Path(path).read_text())["points"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ReadError(f"cannot read {str(path)!r}: not a transfer function file ({e})") from None

    def _core_points(self):
        return [(p[0], (p[1], p[2], p[3], p[4])) for p in self.points]
