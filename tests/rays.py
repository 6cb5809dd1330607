"""Ray geometry recomputed from the documented pixel-to-ray mapping (docs/conventions.md),
independently of voxray's own camera code, for look-at cameras with an explicit view width."""

from __future__ import annotations

import numpy as np


def look_at_rays(eye, target, up, width, height, view_width=None, fov=None):
    """Origins and unit directions, shape (height, width, 3), of every pixel centre."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    cols = np.arange(width) + 0.5 - width / 2
    rows = height / 2 - (np.arange(height) + 0.5)
    if fov is None:
        pixel = view_width / width
        uu = cols[None, :, None] * pixel
        vv = rows[:, None, None] * pixel
        origins = eye + uu * r + vv * u
        dirs = np.broadcast_to(f, origins.shape)
    else:
        pixel = 2 * np.tan(np.radians(fov) / 2) / height
        d = f + cols[None, :, None] * pixel * r + rows[:, None, None] * pixel * u
        dirs = d / np.linalg.norm(d, axis=-1, keepdims=True)
        origins = np.broadcast_to(eye, dirs.shape)
    return origins, dirs


def distance_to_point(origins, dirs, point):
    """Distance from ``point`` to each ray's line."""
    w = np.asarray(point) - origins
    along = np.sum(w * dirs, axis=-1, keepdims=True)
    return np.linalg.norm(w - along * dirs, axis=-1)
