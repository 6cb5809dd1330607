"""Cameras: how a volume is seen.

Conventions
-----------
The image has rows top to bottom and columns left to right; pixel ``(row, col)`` is sampled at
its centre. At azimuth, elevation and roll zero the camera looks along world ``+z`` with ``+x``
to the right and ``+y`` downward, so an orthographic MIP of an isotropic ``[z, y, x]`` array
looks like ``array.max(axis=0)``. Azimuth turns the camera about its up axis (positive moves
the eye toward the right; 90 looks from ``+x``), elevation then tilts it (positive moves the
eye up; -90 looks from ``+y``), roll last turns the picture counterclockwise. ``rotations``
instead turn the volume about the world x, then y, then z axis. ``look_at`` gives the eye,
target and up vector in world coordinates. The full pixel-to-ray mapping is in
``docs/conventions.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

from voxray._errors import ParameterError

__all__ = ["Camera", "PROJECTIONS", "ANATOMICAL_VIEWS"]

#: Allowed values of ``Camera.projection``.
PROJECTIONS = ("orthographic", "perspective")

#: The named views of a medical volume in its RAS+ world (+x the patient's right... left to
#: right, +y posterior to anterior, +z inferior to superior): (viewing direction, screen up).
#: As radiologists read them: superior up in anterior, posterior and side views; the patient's
#: right on the screen's left when seen from the front (anterior) and from the feet (inferior).
ANATOMICAL_VIEWS = {
    "anterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "superior": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "inferior": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
}


@dataclass(frozen=True)
class Camera:
    """A camera for :func:`voxray.render`.

    Parameters
    ----------
    azimuth, elevation, roll : float
        Orbit angles in degrees (used when ``rotations`` and ``eye`` are None).
    rotations : (3,) sequence of float, optional
        Turn the volume about world x, then y, then z, in degrees, instead of orbiting.
    eye, target, up : (3,) sequence of float, optional
        Look-at camera in world ``(x, y, z)``; ``eye`` switches it on. ``target`` is the point
        looked at (default, for look-at and orbit cameras alike: the centre of the volume's
        box); alone it moves the point an orbit camera looks at.
    projection : {"orthographic", "perspective"}
        Parallel rays (as in classic X-ray and MIP renderers) or rays through one eye.
    fov : float
        Vertical field of view of a perspective camera, in degrees.
    zoom : float
        Magnification; 2 shows half as much.
    view_width : float, optional
        World units across the image (at the target for perspective). By default the
        volume's box fills the view.
    view : str, optional
        A named anatomical view instead of the orbit angles: ``anterior``, ``posterior``,
        ``left``, ``right``, ``superior``, ``inferior`` (see :data:`ANATOMICAL_VIEWS`).

    Examples
    --------
    >>> from voxray import Camera
    >>> Camera(azimuth=30, elevation=20).azimuth
    30.0
    >>> Camera.look_at(eye=(0, 0, 500), target=(0, 0, 0), up=(0, 1, 0)).projection
    'orthographic'
    """

    azimuth: float = 0.0
    elevation: float = 0.0
    roll: float = 0.0
    rotations: tuple[float, float, float] | None = None
    eye: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    up: tuple[float, float, float] = (0.0, -1.0, 0.0)
    projection: str = "orthographic"
    fov: float = 30.0
    zoom: float = 1.0
    view_width: float | None = field(default=None)
    view: str | None = None

    def __post_init__(self) -> None:
        if self.view is not None:
            if self.view not in ANATOMICAL_VIEWS:
                raise ParameterError(f"invalid parameter `view`: must be one of {', '.join(ANATOMICAL_VIEWS)}, "
                                     f"got {self.view!r}")
            if self.eye is not None or self.rotations is not None:
                raise ParameterError("invalid parameter `view`: a named view sets the direction; give no eye or "
                                     "rotations with it")
        for name in ("azimuth", "elevation", "roll", "fov", "zoom"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.projection not in PROJECTIONS:
            raise ParameterError(
                f"invalid parameter `projection`: must be one of {', '.join(PROJECTIONS)}, "
                f"got {self.projection!r}"
            )
        if self.zoom <= 0:
            raise ParameterError(f"invalid parameter `zoom`: must be positive, got {self.zoom}")
        if not 0 < self.fov < 180:
            raise ParameterError(f"invalid parameter `fov`: must be in (0, 180) degrees, got {self.fov}")
        if self.view_width is not None:
            vw = _finite("view_width", self.view_width)
            if vw <= 0:
                raise ParameterError(f"invalid parameter `view_width`: must be positive, got {vw}")
            object.__setattr__(self, "view_width", vw)
        for name in ("rotations", "eye", "target", "up"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _vec3(name, value))

    @classmethod
    def orbit(cls, azimuth: float = 0.0, elevation: float = 0.0, roll: float = 0.0, **kw) -> "Camera":
        """An orbit camera; see :class:`Camera` for the angle conventions.

        Examples
        --------
        >>> from voxray import Camera
        >>> Camera.orbit(90).azimuth  # looks from +x
        90.0
        """
        return cls(azimuth=azimuth, elevation=elevation, roll=roll, **kw)

    @classmethod
    def rotated(cls, x: float = 0.0, y: float = 0.0, z: float = 0.0, **kw) -> "Camera":
        """The volume turned about world x, then y, then z (degrees), seen from orbit zero.

        Examples
        --------
        >>> from voxray import Camera
        >>> Camera.rotated(x=90).rotations
        (90.0, 0.0, 0.0)
        """
        return cls(rotations=(x, y, z), **kw)

    @classmethod
    def look_at(
        cls,
        eye: Sequence[float],
        target: Sequence[float],
        up: Sequence[float] = (0.0, -1.0, 0.0),
        **kw,
    ) -> "Camera":
        """A camera at ``eye`` looking at ``target`` with ``up`` showing upward (world x, y, z).

        Examples
        --------
        >>> from voxray import Camera
        >>> Camera.look_at((100, 0, 0), (0, 0, 0), (0, 0, 1)).eye
        (100.0, 0.0, 0.0)
        """
        return cls(eye=tuple(eye), target=tuple(target), up=tuple(up), **kw)  # type: ignore[arg-type]

    def replace(self, **changes) -> "Camera":
        """A copy with some fields changed.

        Examples
        --------
        >>> from voxray import Camera
        >>> Camera().replace(zoom=2).zoom
        2.0
        """
        return replace(self, **changes)

    @classmethod
    def anatomical(cls, view: str, **kw) -> "Camera":
        """A named view of a medical volume (see :data:`ANATOMICAL_VIEWS`): ``"anterior"``
        looks at the patient's face with superior up and the patient's right on the screen's
        left; ``"inferior"`` is the axial view from the feet. It looks at the volume's centre
        (or ``target``), from far enough for a perspective camera to see the whole box.

        Examples
        --------
        >>> from voxray import Camera
        >>> Camera.anatomical("anterior").view
        'anterior'
        """
        return cls(view=view, **kw)

    def framing(self, corners) -> "Camera":
        """This camera for a box with ``corners`` (8 world points): a look-at camera without a
        target looks at the box's centre.

        Examples
        --------
        >>> from voxray import Camera
        >>> box = [(x, y, z) for z in (0, 2) for y in (0, 2) for x in (0, 2)]
        >>> Camera(eye=(1, 1, -10)).framing(box).target
        (1.0, 1.0, 1.0)
        """
        centre = tuple(float(sum(c[k] for c in corners) / len(corners)) for k in range(3))
        if self.view is not None:
            import numpy as np

            forward, up = ANATOMICAL_VIEWS[self.view]
            target = np.asarray(self.target if self.target is not None else centre)
            radius = max(float(np.linalg.norm(np.asarray(c) - target)) for c in corners)
            distance = radius / math.sin(math.radians(self.fov) / 2) if self.projection == "perspective" else 2 * radius
            eye = target - np.asarray(forward) * max(distance, 1e-9)
            return self.replace(view=None, eye=tuple(float(v) for v in eye), target=tuple(float(v) for v in target),
                                up=up)
        if self.eye is None or self.target is not None:
            return self
        return self.replace(target=centre)

    def _core_args(self, width: int, height: int) -> dict:
        if self.view is not None:
            raise ParameterError("invalid parameter `view`: a named view needs the volume (Camera.framing)")
        if self.eye is not None:
            orientation, angles = "look_at", (0.0, 0.0, 0.0)
            if self.target is None:
                raise ParameterError("invalid parameter `target`: a look-at camera needs a target")
        elif self.rotations is not None:
            orientation, angles = "rotations", self.rotations
        else:
            orientation, angles = "orbit", (self.azimuth, self.elevation, self.roll)
        return {
            "projection": self.projection,
            "fov": self.fov,
            "orientation": orientation,
            "angles": tuple(angles),
            "eye": self.eye or (0.0, 0.0, 0.0),
            "target": self.target,
            "up": self.up,
            "width": width,
            "height": height,
            "zoom": self.zoom,
            "view_width": self.view_width,
        }


def _finite(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"invalid parameter `{name}`: must be finite, got {v}")
    return v


def _vec3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be three numbers, got {value!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ParameterError(f"invalid parameter `{name}`: must be three finite numbers, got {value!r}")
    return vals  # type: ignore[return-value]
