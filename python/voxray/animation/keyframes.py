"""In-between scenes: the camera by quaternion slerp, positions and scales by Catmull-Rom, transfer
functions and clip planes point by point where they match.

A keyframe scene is resolved to a camera frame for the volume (right, up, forward, the point it
looks at, its distance and its view width) by the core's own camera code, so an orbit camera,
a turned volume and a look-at camera interpolate alike. A frame that falls on a keyframe is
that keyframe's scene, unchanged: it renders exactly as the scene does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from voxray._errors import ParameterError
from voxray.scene import Scene

__all__ = ["CameraKey", "resolve", "slerp", "catmull_rom", "between"]


@dataclass(frozen=True)
class CameraKey:
    """A scene's camera resolved for one volume and image size."""

    rotation: np.ndarray  # (4,) unit quaternion (w, x, y, z) of the frame [right, up, -forward]
    target: np.ndarray  # world point looked at
    distance: float  # eye to target
    scale: float  # orthographic: world units across the image; perspective: tan(fov / 2)
    perspective: bool


def resolve(scene: Scene, volume, size: tuple[int, int]) -> CameraKey:
    """The camera of ``scene`` as it frames ``volume`` at ``size`` (width, height).

    Examples
    --------
    >>> import voxray
    >>> from voxray.scene import Scene
    >>> from voxray.animation.keyframes import resolve
    >>> key = resolve(Scene(volume="sample:ball"), voxray.phantoms.ball(8), (16, 16))
    >>> [round(float(v), 6) for v in key.rotation]  # azimuth 0: looking along +z, y down
    [0.0, 1.0, 0.0, 0.0]
    """
    from voxray import _core

    cam = scene.camera_object().framing(volume.box_corners())
    w, h = size
    d = _core.resolve_camera(volume.box_corners(), cam._core_args(w, h))
    right, up, forward = (np.asarray(d[k], dtype=np.float64) for k in ("right", "up", "forward"))
    eye = np.asarray(d["eye"], dtype=np.float64)
    target = np.asarray(cam.target if cam.target is not None else _box_centre(volume), dtype=np.float64)
    distance = float(np.linalg.norm(target - eye))
    if d["perspective"]:
        scale = d["pixel"] * h / 2  # tan of half the vertical field of view
    else:
        scale = d["pixel"] * w
    return CameraKey(_quaternion(np.stack([right, up, -forward], axis=1)), target, distance, scale,
                     bool(d["perspective"]))


def _box_centre(volume) -> np.ndarray:
    return np.mean(np.asarray(volume.box_corners()), axis=0)


def _quaternion(m: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of rotation matrix ``m`` (Shepperd's method)."""
    t = np.trace(m)
    if t > 0:
        s = 2 * math.sqrt(1 + t)
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(max(1 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def _matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions, the short way round.

    Examples
    --------
    >>> import numpy as np
    >>> from voxray.animation.keyframes import slerp
    >>> half = slerp(np.array([1.0, 0, 0, 0]), np.array([0.0, 0, 1, 0]), 0.5)  # 0 -> 180 deg about y
    >>> np.round(half, 6).tolist()
    [0.707107, 0.0, 0.707107, 0.0]
    """
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + t * (b - a)
    else:
        theta = math.acos(min(d, 1.0))
        q = (math.sin((1 - t) * theta) * a + math.sin(t * theta) * b) / math.sin(theta)
    return q / np.linalg.norm(q)


def catmull_rom(points, i: int, t: float):
    """The uniform Catmull-Rom spline through ``points`` on segment ``i`` (``points[i]`` at
    ``t = 0``, ``points[i + 1]`` at ``t = 1``), ends clamped; it passes through every key.

    Examples
    --------
    >>> from voxray.animation.keyframes import catmull_rom
    >>> catmull_rom([0.0, 1.0, 2.0, 3.0], 1, 0.5)
    1.5
    """
    n = len(points)
    p0, p1, p2, p3 = (np.asarray(points[min(max(k, 0), n - 1)], dtype=np.float64) for k in (i - 1, i, i + 1, i + 2))
    t2, t3 = t * t, t * t * t
    v = 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t2 + (3 * p1 - p0 - 3 * p2 + p3) * t3)
    return float(v) if v.ndim == 0 else v


def _smooth(t: float) -> float:
    return t * t * (3 - 2 * t)


def _tf_between(a: dict, b: dict, t: float) -> dict:
    """Transfer functions point by point where both are point lists of one length, else the
    nearer one."""
    pa, pb = a.get("points"), b.get("points")
    if pa is not None and pb is not None and len(pa) == len(pb) and set(a) == set(b):
        s = _smooth(t)
        pts = [[float(x + s * (y - x)) for x, y in zip(p, q)] for p, q in zip(pa, pb)]
        return {**a, "points": pts}
    return a if t < 0.5 else b


def _planes_between(a: list, b: list, t: float) -> list:
    if len(a) != len(b):
        return a if t < 0.5 else b
    s = _smooth(t)
    out = []
    for (pa, na), (pb, nb) in zip(a, b):
        p = np.asarray(pa, float) + s * (np.asarray(pb, float) - np.asarray(pa, float))
        n = np.asarray(na, float) / np.linalg.norm(na)
        m = np.asarray(nb, float) / np.linalg.norm(nb)
        v = n + s * (m - n)
        v = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-9 else (n if t < 0.5 else m)
        out.append((tuple(float(c) for c in p), tuple(float(c) for c in v)))
    return out


def _scalar_between(values: list, i: int, t: float):
    """Catmull-Rom over keys that all have the value; the nearer key's where any lacks it."""
    if any(v is None for v in values):
        return values[i] if t < 0.5 else values[i + 1]
    return catmull_rom(values, i, t)


def between(scenes: list[Scene], keys: list[CameraKey], u: float) -> Scene:
    """The scene at parameter ``u`` in ``[0, len(scenes) - 1]`` (keyframe ``k`` at ``u = k``).

    Examples
    --------
    >>> import voxray
    >>> from voxray.scene import Scene
    >>> from voxray.animation.keyframes import between, resolve
    >>> vol = voxray.phantoms.ball(8)
    >>> a, b = Scene(volume="sample:ball"), Scene(volume="sample:ball", camera={"azimuth": 90})
    >>> keys = [resolve(s, vol, (16, 16)) for s in (a, b)]
    >>> between([a, b], keys, 1.0) is b
    True
    """
    n = len(scenes)
    if not 0 <= u <= n - 1:
        raise ParameterError(f"invalid parameter `u`: must be in [0, {n - 1}], got {u}")
    i = min(int(math.floor(u)), n - 2) if n > 1 else 0
    t = u - i
    if n == 1 or t == 0:
        return scenes[i]
    if t == 1:
        return scenes[i + 1]
    a, b = scenes[i], scenes[i + 1]
    ka, kb = keys[i], keys[i + 1]
    if ka.perspective != kb.perspective:
        raise ParameterError("invalid parameter `scenes`: keyframes mix orthographic and perspective cameras")
    m = _matrix(slerp(ka.rotation, kb.rotation, t))
    up, forward = m[:, 1], -m[:, 2]
    target = catmull_rom([k.target for k in keys], i, t)
    distance = math.exp(catmull_rom([math.log(max(k.distance, 1e-12)) for k in keys], i, t))
    scale = math.exp(catmull_rom([math.log(max(k.scale, 1e-12)) for k in keys], i, t))
    eye = target - forward * distance
    camera = {"eye": [float(v) for v in eye], "target": [float(v) for v in target],
              "up": [float(v) for v in up], "projection": "perspective" if ka.perspective else "orthographic"}
    if ka.perspective:
        camera["fov"] = math.degrees(2 * math.atan(scale))
    else:
        camera["view_width"] = scale
    base = a if t < 0.5 else b
    windows = [s.window for s in scenes]
    levels = [s.level for s in scenes]
    window = _scalar_between(windows, i, t)
    return base.with_(
        camera=camera,
        window=None if window is None else max(float(window), 1e-12),
        level=_scalar_between(levels, i, t),
        transfer_function=_tf_between(a.transfer_function, b.transfer_function, t),
        clip_planes=_planes_between(a.clip_planes, b.clip_planes, t),
    )
