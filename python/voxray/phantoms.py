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
    "ct_body",
    "specimen",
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


def ct_body(shape: int | Sequence[int] = (400, 512, 512), *,
            spacing: Sequence[float] = (0.8, 0.7, 0.7)) -> Volume:
    """A CT-like trunk in Hounsfield units (int16), for benchmarks and tests at clinical sizes.

    Air (-1000) around an elliptical body with a fat layer (-100), soft tissue (40 with a gentle
    texture), lungs (-850), heart, liver and kidneys, a contrast-filled aorta (250), a spine of
    vertebrae (cortical 900 around cancellous 300, discs between), ribs, a pelvis and the
    scanner table under the back. Index axes are world RAS+ (the default geometry): +y
    anterior, +z superior, slice 0 at the feet. Structure, not noise: smooth everywhere but at
    tissue boundaries.

    Examples
    --------
    >>> from voxray import phantoms
    >>> vol = phantoms.ct_body((40, 64, 64))
    >>> str(vol.dtype), vol.value_range()
    ('int16', (-1000.0, 900.0))
    """
    nz, ny, nx = _shape(shape)
    sz, sy, sx = (float(v) for v in spacing)
    x = (np.arange(nx, dtype=np.float32) - (nx - 1) / 2) * sx
    y = (np.arange(ny, dtype=np.float32) - (ny - 1) / 2) * sy
    X, Y = np.meshgrid(x, y)
    half_w, half_h = nx * sx / 2, ny * sy / 2
    out = np.empty((nz, ny, nx), np.int16)

    def ellipse(cx, cy, ax, ay):
        return ((X - cx) / ax) ** 2 + ((Y - cy) / ay) ** 2 < 1

    def bulge(t, t0, t1):
        """How far along an organ spanning ``t0..t1`` slice ``t`` cuts it (0 outside, 1 mid)."""
        u = (t - (t0 + t1) / 2) / ((t1 - t0) / 2)
        return float(np.sqrt(max(0.0, 1 - u * u)))

    for k in range(nz):
        t = k / max(1, nz - 1)
        z = k * sz
        a = 0.86 * half_w * (0.93 + 0.07 * np.cos(np.pi * (t - 0.6)))
        b = 0.58 * half_h * (0.93 + 0.07 * np.cos(np.pi * (t - 0.6)))
        rho = np.sqrt((X / a) ** 2 + (Y / b) ** 2)
        sl = np.full((ny, nx), -1000.0, np.float32)
        # The table: a curved plate under the back, outside the body.
        table = (np.abs(X) < 0.9 * half_w) & (Y > -b * 1.12) & (Y < -b * 1.06)
        sl[table] = 150.0
        sl[rho < 1] = -100.0
        texture = 12 * np.sin(X / 9.0 + z / 23.0) * np.cos(Y / 7.0 - z / 31.0)
        inner = rho < 0.9
        sl[inner] = (40 + texture)[inner]
        if 0.55 < t < 0.95:
            f = bulge(t, 0.55, 0.95)
            for side in (-1, 1):
                lung = ellipse(side * 0.45 * a, 0.05 * b, 0.3 * a * f + 1e-3, 0.55 * b * f + 1e-3)
                sl[lung] = (-850 + 2 * texture)[lung]
        if 0.55 < t < 0.78:
            f = bulge(t, 0.55, 0.78)
            sl[ellipse(0.1 * a, 0.25 * b, 0.25 * a * f + 1e-3, 0.3 * b * f + 1e-3)] = 45
        if 0.33 < t < 0.56:
            f = bulge(t, 0.33, 0.56)
            sl[ellipse(-0.35 * a, 0.1 * b, 0.45 * a * f + 1e-3, 0.5 * b * f + 1e-3)] = 60
        if 0.28 < t < 0.42:
            f = bulge(t, 0.28, 0.42)
            for side in (-1, 1):
                sl[ellipse(side * 0.38 * a, -0.42 * b, 0.1 * a * f + 1e-3, 0.17 * b * f + 1e-3)] = 35
        if 0.2 < t < 0.85:
            sl[ellipse(0.06 * a, -0.36 * b, 0.06 * b, 0.06 * b)] = 250
        if 0.5 < t < 0.95 and (z % 25.0) < 8.0:
            rib = (rho > 0.78) & (rho < 0.83) & (Y < 0.55 * b)
            sl[rib] = 800
        if t < 0.25:
            for side in (-1, 1):
                ring = ellipse(side * 0.5 * a, -0.1 * b, 0.3 * a, 0.45 * b) & ~ellipse(
                    side * 0.5 * a, -0.1 * b, 0.26 * a, 0.41 * b)
                sl[ring] = 600
        # The spine, whole length: vertebral bodies with discs every 30 mm, the canal behind.
        vy, vr = -0.62 * b, 0.13 * b
        if (z % 30.0) < 24.0:
            sl[ellipse(0, vy, vr, vr)] = 900
            sl[ellipse(0, vy, 0.85 * vr, 0.85 * vr)] = 300
        else:
            sl[ellipse(0, vy, vr, vr)] = 80
        sl[ellipse(0, vy - 1.5 * vr, 0.75 * vr, 0.65 * vr)] = 700
        sl[ellipse(0, vy - 1.5 * vr, 0.45 * vr, 0.4 * vr)] = 20
        out[k] = np.clip(np.round(sl), -1024, 3071).astype(np.int16)
    return Volume(out, spacing=(sz, sy, sx), name="ct-body")


def specimen(shape: int | Sequence[int] = (256, 1024, 1024), *, dtype="uint16", seed: int = 0) -> Volume:
    """A micro-CT-like scan of a porous cylinder (uint16 by default), for benchmarks at the
    sizes such scanners write.

    A cylinder along z (matrix about 20000, varying smoothly) in air (500), with pores (4000),
    dense inclusions (52000) and fibres (36000) placed by ``seed``; their number grows with the
    volume so that the density of structure is the same at every size.

    Examples
    --------
    >>> from voxray import phantoms
    >>> vol = phantoms.specimen((32, 64, 64))
    >>> str(vol.dtype), vol.value_range()
    ('uint16', (500.0, 52000.0))
    """
    nz, ny, nx = _shape(shape)
    dt = np.dtype(dtype)
    if dt not in (np.dtype("uint8"), np.dtype("uint16"), np.dtype("int16"), np.dtype("float32")):
        raise ParameterError(f"invalid parameter `dtype`: must be uint8, uint16, int16 or float32, got {dtype!r}")
    rng = np.random.default_rng(seed)
    scale = nz * ny * nx / (256 * 1024 * 1024)
    cx, cy, radius = (nx - 1) / 2, (ny - 1) / 2, 0.46 * min(nx, ny)
    side = min(nx, ny) / 1024

    def balls(count, r_lo, r_hi):
        n = max(4, int(round(count * scale ** (1 / 3) * scale ** (2 / 3))))
        ang, rad = rng.uniform(0, 2 * np.pi, n), radius * np.sqrt(rng.uniform(0, 0.85, n))
        return np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang), rng.uniform(0, nz - 1, n),
                         rng.uniform(r_lo, r_hi, n) * max(side, 2 / r_hi)], 1)

    pores, inclusions = balls(500, 3, 30), balls(120, 2, 10)
    n_fibres = max(2, int(round(40 * scale)))
    fibres = []
    for _ in range(n_fibres):
        p = np.array([cx, cy, nz / 2]) + rng.uniform(-0.6, 0.6, 3) * np.array([radius, radius, nz / 2])
        d = rng.normal(size=3)
        d[2] = np.sign(d[2] or 1) * max(abs(d[2]), 0.5)
        fibres.append((p, d / np.linalg.norm(d), max(1.5, 4 * side)))
    X, Y = np.meshgrid(np.arange(nx, dtype=np.float32), np.arange(ny, dtype=np.float32))
    cyl = (X - cx) ** 2 + (Y - cy) ** 2 < radius ** 2
    hi_value = 255 if dt == np.dtype("uint8") else 52000
    k = hi_value / 52000
    out = np.empty((nz, ny, nx), dt)

    def disks(sl, found, z, value):
        for bx, by, bz, r in found:
            h = r * r - (z - bz) ** 2
            if h <= 0:
                continue
            rr = np.sqrt(h)
            x0, x1 = max(0, int(bx - rr)), min(nx, int(bx + rr) + 2)
            y0, y1 = max(0, int(by - rr)), min(ny, int(by + rr) + 2)
            if x0 >= x1 or y0 >= y1:
                continue
            sub = (X[y0:y1, x0:x1] - bx) ** 2 + (Y[y0:y1, x0:x1] - by) ** 2 < h
            sl[y0:y1, x0:x1][sub & cyl[y0:y1, x0:x1]] = value

    for z in range(nz):
        sl = np.full((ny, nx), 500.0 * k, np.float32)
        matrix = (20000 + 2500 * np.sin(X / (37 * side + 1)) * np.cos(Y / (53 * side + 1) + z / (41 * side + 1))) * k
        sl[cyl] = matrix[cyl]
        disks(sl, pores, z, 4000 * k)
        for p, d, r in fibres:
            c = p + d * (z - p[2]) / d[2]
            reach = r / abs(d[2]) + 1
            x0, x1 = max(0, int(c[0] - reach)), min(nx, int(c[0] + reach) + 2)
            y0, y1 = max(0, int(c[1] - reach)), min(ny, int(c[1] + reach) + 2)
            if x0 >= x1 or y0 >= y1:
                continue
            q = np.stack([X[y0:y1, x0:x1] - p[0], Y[y0:y1, x0:x1] - p[1],
                          np.full((y1 - y0, x1 - x0), z - p[2], np.float32)])
            along = np.tensordot(d, q, 1)
            dist2 = (q ** 2).sum(0) - along ** 2
            sl[y0:y1, x0:x1][(dist2 < r * r) & cyl[y0:y1, x0:x1]] = 36000 * k
        disks(sl, inclusions, z, 52000 * k)
        out[z] = sl.astype(dt) if dt.kind == "f" else np.round(sl).astype(dt)
    return Volume(out, name="specimen")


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
