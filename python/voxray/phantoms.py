"""Built-in test volumes: analytic shapes whose projections are known.

Every phantom is also available as ``sample:NAME`` wherever a file name is accepted
(``voxray render sample:shepp-logan``); :data:`SAMPLES` lists the names.

The ball and ellipsoid are partial-volume (anti-aliased) voxelizations of the continuous solid:
a voxel within half a voxel of the surface takes the fraction of it that lies inside, judged by
the signed distance to the surface. Their line integrals approach the analytic chord length
times the density, ``2 d sqrt(r^2 - p^2)`` for a ball of radius r at distance p from the
centre, to second order in the voxel size; :func:`ellipsoid_line_integral` gives the exact
value for any ray.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.volume import Volume

__all__ = [
    "ball",
    "ellipsoid",
    "shepp_logan",
    "marschner_lobb",
    "orientation",
    "ellipsoid_line_integral",
    "sample",
    "SAMPLES",
]

#: Largest phantom side, in voxels.
MAX_PHANTOM_SIDE = 1024


def _shape(shape: int | Sequence[int]) -> tuple[int, int, int]:
    if isinstance(shape, (int, np.integer)):
        shape = (int(shape),) * 3
    try:
        out = tuple(int(n) for n in shape)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `shape`: must be N or (Z, Y, X), got {shape!r}") from None
    if len(out) != 3 or not all(1 <= n <= MAX_PHANTOM_SIDE for n in out):
        raise ParameterError(f"invalid parameter `shape`: need three sides from 1 to {MAX_PHANTOM_SIDE}, got {shape!r}")
    return out  # type: ignore[return-value]


def _world_axes(shape, spacing, center):
    """World coordinates of voxel centres relative to ``center`` (x, y, z), as open grids."""
    nz, ny, nx = shape
    sz, sy, sx = spacing
    if center is None:
        center = ((nx - 1) / 2 * sx, (ny - 1) / 2 * sy, (nz - 1) / 2 * sz)
    x = np.arange(nx) * sx - center[0]
    y = np.arange(ny) * sy - center[1]
    z = np.arange(nz) * sz - center[2]
    return x[None, None, :], y[None, :, None], z[:, None, None]


def _solid_fraction(x, y, z, semi_axes_xyz, spacing_xyz, rotation=None) -> np.ndarray:
    """Partial-volume fraction of an ellipsoid at the origin, axes along x, y, z (rotated)."""
    if rotation is not None:
        r = np.asarray(rotation)
        x, y, z = (r[0, 0] * x + r[1, 0] * y + r[2, 0] * z,
                   r[0, 1] * x + r[1, 1] * y + r[2, 1] * z,
                   r[0, 2] * x + r[1, 2] * y + r[2, 2] * z)
    a, b, c = semi_axes_xyz
    q = np.sqrt((x / a) ** 2 + (y / b) ** 2 + (z / c) ** 2)
    gx, gy, gz = x / a**2, y / b**2, z / c**2
    g = np.sqrt(gx**2 + gy**2 + gz**2)
    g = np.where(g > 0, g, 1.0)
    # Signed distance to the surface (first order) and the voxel's size along the normal.
    dist = (q - 1.0) * q / g
    sx, sy, sz = spacing_xyz
    if rotation is not None:
        # The grid axes seen in the ellipsoid's frame.
        s = np.abs(np.asarray(rotation).T) @ np.array([sx, sy, sz])
        sx, sy, sz = s
    h = np.sqrt((gx * sx) ** 2 + (gy * sy) ** 2 + (gz * sz) ** 2) / g
    return np.clip(0.5 - dist / h, 0.0, 1.0)


def ellipsoid(
    shape: int | Sequence[int] = 64,
    semi_axes: Sequence[float] | None = None,
    *,
    density: float = 1.0,
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
    center: Sequence[float] | None = None,
) -> Volume:
    """A uniform ellipsoid with axes along the grid axes.

    Parameters
    ----------
    shape : int or (Z, Y, X)
        Grid size.
    semi_axes : (3,) sequence of float, optional
        Semi-axes along ``(z, y, x)`` in world units; default 0.4 of the box along each axis.
    density : float
        Value inside.
    spacing : (3,) sequence of float
        Voxel spacing ``(z, y, x)``.
    center : (3,) sequence of float, optional
        World ``(x, y, z)`` of the centre; default the box centre.

    Returns
    -------
    Volume
        float32 values, origin at ``(0, 0, 0)``.

    Examples
    --------
    >>> from voxray import phantoms
    >>> vol = phantoms.ellipsoid((20, 40, 40), (8, 12, 16), spacing=(2, 1, 1))
    >>> vol.shape
    (20, 40, 40)
    """
    shape = _shape(shape)
    spacing = tuple(float(s) for s in spacing)
    if semi_axes is None:
        semi_axes = tuple(0.4 * n * s for n, s in zip(shape, spacing))
    az, ay, ax = (float(v) for v in semi_axes)
    if not all(np.isfinite(v) and v > 0 for v in (az, ay, ax)):
        raise ParameterError(f"invalid parameter `semi_axes`: must be positive, got {semi_axes!r}")
    x, y, z = _world_axes(shape, spacing, center)
    frac = _solid_fraction(x, y, z, (ax, ay, az), spacing[::-1])
    return Volume((frac * density).astype(np.float32), spacing=spacing, name="ellipsoid")


def ball(
    shape: int | Sequence[int] = 64,
    radius: float | None = None,
    *,
    density: float = 1.0,
    spacing: Sequence[float] = (1.0, 1.0, 1.0),
) -> Volume:
    """A uniform ball at the box centre.

    Parameters
    ----------
    shape : int or (Z, Y, X)
        Grid size.
    radius : float, optional
        World units; default 0.4 of the smallest box side.
    density : float
        Value inside.
    spacing : (3,) sequence of float
        Voxel spacing ``(z, y, x)``.

    Examples
    --------
    >>> from voxray import phantoms
    >>> phantoms.ball(32).value_range()
    (0.0, 1.0)
    """
    shape = _shape(shape)
    if radius is None:
        radius = 0.4 * min(n * float(s) for n, s in zip(shape, spacing))
    vol = ellipsoid(shape, (radius,) * 3, density=density, spacing=spacing)
    vol.name = "ball"
    return vol


def ellipsoid_line_integral(
    origin: np.ndarray,
    direction: np.ndarray,
    center: Sequence[float],
    semi_axes_xyz: Sequence[float],
    density: float = 1.0,
) -> np.ndarray:
    """Exact line integral of a uniform axis-aligned ellipsoid along rays.

    Parameters
    ----------
    origin, direction : (..., 3) ndarray
        Ray origins and unit directions, world ``(x, y, z)``.
    center : (3,) sequence of float
        Ellipsoid centre ``(x, y, z)``.
    semi_axes_xyz : (3,) sequence of float
        Semi-axes along x, y, z.
    density : float
        Value inside.

    Returns
    -------
    (...) ndarray
        ``density`` times the chord length (0 for rays that miss).

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.phantoms import ellipsoid_line_integral
    >>> round(float(ellipsoid_line_integral(np.array([0., 0, -9]), np.array([0., 0, 1]), (0, 0, 0), (2, 2, 3))), 9)
    6.0
    """
    a = np.asarray(semi_axes_xyz, dtype=np.float64)
    o = (np.asarray(origin, dtype=np.float64) - np.asarray(center, dtype=np.float64)) / a
    d = np.asarray(direction, dtype=np.float64) / a
    qa = np.sum(d * d, axis=-1)
    qb = 2 * np.sum(o * d, axis=-1)
    qc = np.sum(o * o, axis=-1) - 1
    disc = qb * qb - 4 * qa * qc
    return density * np.sqrt(np.maximum(disc, 0.0)) / qa


# Kak & Slaney, "Principles of Computerized Tomographic Imaging" (1988), the 3D head phantom:
# centre (x, y, z), semi-axes (a, b, c), rotation about z in degrees; with the higher-contrast
# densities of Toft's modified Shepp-Logan phantom.
_SHEPP_LOGAN = (
    ((0.0, 0.0, 0.0), (0.69, 0.92, 0.90), 0.0, 1.0),
    ((0.0, 0.0, 0.0), (0.6624, 0.874, 0.88), 0.0, -0.8),
    ((-0.22, 0.0, -0.25), (0.41, 0.16, 0.21), 108.0, -0.2),
    ((0.22, 0.0, -0.25), (0.31, 0.11, 0.22), 72.0, -0.2),
    ((0.0, 0.35, -0.25), (0.21, 0.25, 0.5), 0.0, 0.1),
    ((0.0, 0.1, -0.25), (0.046, 0.046, 0.046), 0.0, 0.1),
    ((-0.08, -0.65, -0.25), (0.046, 0.023, 0.02), 0.0, 0.1),
    ((0.06, -0.65, -0.25), (0.046, 0.023, 0.02), 90.0, 0.1),
    ((0.06, -0.105, 0.625), (0.056, 0.04, 0.1), 90.0, 0.1),
    ((0.0, 0.1, 0.625), (0.056, 0.056, 0.1), 0.0, 0.1),
)


def shepp_logan(shape: int | Sequence[int] = 128) -> Volume:
    """The 3D Shepp-Logan head phantom (Kak & Slaney geometry, Toft's contrast).

    The phantom's ``[-1, 1]^3`` fills the box. Its y axis is flipped onto world ``-y`` so
    that the default camera (y downward) shows it the way textbooks print it.

    Examples
    --------
    >>> from voxray import phantoms
    >>> vol = phantoms.shepp_logan(64)
    >>> vol.shape, vol.value_range()[0]
    ((64, 64, 64), 0.0)
    """
    shape = _shape(shape)
    nz, ny, nx = shape
    h = (2.0 / nx, 2.0 / ny, 2.0 / nz)
    x = ((np.arange(nx) - (nx - 1) / 2) * h[0])[None, None, :]
    y = (-(np.arange(ny) - (ny - 1) / 2) * h[1])[None, :, None]
    z = ((np.arange(nz) - (nz - 1) / 2) * h[2])[:, None, None]
    out = np.zeros(shape, dtype=np.float64)
    for (cx, cy, cz), axes, phi, rho in _SHEPP_LOGAN:
        c, s = np.cos(np.radians(phi)), np.sin(np.radians(phi))
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out += rho * _solid_fraction(x - cx, y - cy, z - cz, axes, h, rotation=rot)
    # Overlaps that cancel (1 - 0.8 - 0.2) leave float dust below zero.
    return Volume(np.maximum(out, 0.0).astype(np.float32), name="shepp-logan")


def marschner_lobb(shape: int | Sequence[int] = 41, *, fm: float = 6.0, alpha: float = 0.25) -> Volume:
    """The Marschner-Lobb test signal on ``[-1, 1]^3``.

    ``rho(x, y, z) = (1 - sin(pi z / 2) + alpha (1 + cos(2 pi fm cos(pi r / 2)))) / (2 (1 + alpha))``
    with ``r = sqrt(x^2 + y^2)``; Marschner & Lobb (1994), doi:10.1109/VISUAL.1994.346331. Its
    high frequencies near the sampling limit show how well a reconstruction filter does.

    Examples
    --------
    >>> from voxray import phantoms
    >>> lo, hi = phantoms.marschner_lobb().value_range()
    >>> 0.0 <= lo < hi <= 1.0
    True
    """
    shape = _shape(shape)
    nz, ny, nx = shape
    x = np.linspace(-1, 1, nx)[None, None, :]
    y = np.linspace(-1, 1, ny)[None, :, None]
    z = np.linspace(-1, 1, nz)[:, None, None]
    r = np.sqrt(x**2 + y**2)
    rho = (1 - np.sin(np.pi * z / 2) + alpha * (1 + np.cos(2 * np.pi * fm * np.cos(np.pi * r / 2)))) / (
        2 * (1 + alpha)
    )
    return Volume(rho.astype(np.float32), name="marschner-lobb")


#: Values of the parts of the orientation phantom.
ORIENTATION_VALUES = {"core": 0.25, "x_ball": 1.0, "y_cube": 0.75, "z_cylinder": 0.5}


def orientation(shape: int | Sequence[int] = 64) -> Volume:
    """An asymmetric phantom that shows any mirroring or axis swap.

    In box coordinates ``u = [-1, 1]`` per axis: a small sphere at the centre (0.25) with thin
    rods toward a ball at ``+x`` (``u_x = 0.6``, value 1.0), a cube at ``+y`` (0.75) and a
    cylinder along z at ``+z`` (0.5). Rendered with the default camera (x right, y down) the
    ball is to the right and the cube below the centre.

    Examples
    --------
    >>> from voxray import phantoms
    >>> vol = phantoms.orientation(32)
    >>> sorted(set(vol.data.ravel().round(2).tolist()))
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    shape = _shape(shape)
    nz, ny, nx = shape
    x = ((np.arange(nx) + 0.5) / nx * 2 - 1)[None, None, :]
    y = ((np.arange(ny) + 0.5) / ny * 2 - 1)[None, :, None]
    z = ((np.arange(nz) + 0.5) / nz * 2 - 1)[:, None, None]
    out = np.zeros(shape, dtype=np.float32)
    v = ORIENTATION_VALUES
    rod = 0.06
    out[(np.abs(y) < rod) & (np.abs(z) < rod) & (x > 0) & (x < 0.6)] = v["core"]
    out[(np.abs(x) < rod) & (np.abs(z) < rod) & (y > 0) & (y < 0.6)] = v["core"]
    out[(np.abs(x) < rod) & (np.abs(y) < rod) & (z > 0) & (z < 0.6)] = v["core"]
    out[x**2 + y**2 + z**2 < 0.15**2] = v["core"]
    out[(x - 0.6) ** 2 + y**2 + z**2 < 0.2**2] = v["x_ball"]
    out[(np.abs(x) < 0.15) & (np.abs(y - 0.6) < 0.15) & (np.abs(z) < 0.15)] = v["y_cube"]
    out[(x**2 + y**2 < 0.12**2) & (np.abs(z - 0.6) < 0.25)] = v["z_cylinder"]
    return Volume(out, name="orientation")


def _sample_ellipsoid() -> Volume:
    vol = ellipsoid((40, 96, 80), (30.0, 28.0, 32.0), spacing=(2.0, 0.8, 1.0))
    return vol


#: Built-in samples by name, as accepted by ``sample:NAME``.
SAMPLES: dict[str, Callable[[], Volume]] = {
    "ball": lambda: ball(64),
    "ellipsoid": _sample_ellipsoid,
    "shepp-logan": lambda: shepp_logan(128),
    "marschner-lobb": lambda: marschner_lobb(41),
    "orientation": lambda: orientation(64),
}


def sample(name: str) -> Volume:
    """The built-in sample ``name`` (see :data:`SAMPLES`).

    Examples
    --------
    >>> from voxray import phantoms
    >>> phantoms.sample("ball").shape
    (64, 64, 64)
    """
    try:
        make = SAMPLES[name]
    except KeyError:
        raise ParameterError(
            f"invalid parameter `sample`: unknown sample {name!r}; choose from {', '.join(SAMPLES)}"
        ) from None
    vol = make()
    vol.name = name
    return vol
