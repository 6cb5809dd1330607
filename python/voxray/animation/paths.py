"""Camera paths: what each frame of a movie shows, as a list of frame jobs.

A job is a :class:`voxray.scene.Scene` (the 3D view of that frame) or, for slice sweeps, a
slice of the volume. Jobs are plain data, so frames can be rendered in any order, on threads
or on Dask workers, and give the same bits as in one process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from voxray._errors import ParameterError
from voxray.scene import Scene

__all__ = ["Job", "time_sweep", "turntable", "elevation_sweep", "clip_sweep", "slice_sweep", "keyframes", "AXES"]

#: Turntable axes: the camera's up axis (an orbit), or a world axis the volume turns about.
AXES = ("up", "x", "y", "z")


@dataclass(frozen=True)
class Job:
    """One frame: a scene, or (``slice_axis`` given) slice ``slice_index`` of the volume along an
    array axis, shown with the scene's window, level and colormap."""

    scene: Scene
    slice_axis: str | None = None
    slice_index: int | None = None
    #: The frame of a 4D series this job shows (read from ``scene.volume`` when rendered).
    frame: int | None = None


def _count(name: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"invalid parameter `{name}`: must be a whole number of frames >= 1, got {n!r}")
    if n > 100_000:
        raise ParameterError(f"invalid parameter `{name}`: {n} frames is more than the limit of 100000")
    return n


def _finite(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `{name}`: must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ParameterError(f"invalid parameter `{name}`: must be finite, got {v!r}")
    return f


def turntable(scene: Scene, frames: int, degrees: float = 360.0, axis: str = "up") -> list[Job]:
    """``frames`` views turning by ``degrees`` in all, in equal steps: frame ``i`` at
    ``i * degrees / frames`` from the scene's view, so a full turn joins up (frame ``frames``
    would be frame 0). ``axis="up"`` orbits the camera about its up axis (its azimuth);
    ``"x"``, ``"y"``, ``"z"`` turn the volume about that world axis.

    Examples
    --------
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import turntable
    >>> [j.scene.camera["azimuth"] for j in turntable(Scene(volume="sample:ball"), 4)]
    [0.0, 90.0, 180.0, 270.0]
    """
    frames = _count("turntable", frames)
    degrees = _finite("degrees", degrees)
    if axis not in AXES:
        raise ParameterError(f"invalid parameter `axis`: must be one of {', '.join(AXES)}, got {axis!r}")
    cam = dict(scene.camera)
    jobs = []
    for i in range(frames):
        angle = i * degrees / frames
        if axis == "up":
            if cam.get("eye") is not None or cam.get("rotations") is not None:
                raise ParameterError("invalid parameter `axis`: a turntable about the up axis needs an orbit camera "
                                     "(azimuth, elevation); give axis x, y or z for a look-at or turned camera")
            c = {**cam, "azimuth": float(cam.get("azimuth", 0.0)) + angle}
        else:
            if cam.get("eye") is not None:
                raise ParameterError("invalid parameter `axis`: a look-at camera cannot turn the volume; "
                                     "give the scene an orbit camera")
            rot = [float(v) for v in (cam.get("rotations") or (0.0, 0.0, 0.0))]
            rot["xyz".index(axis)] += angle
            c = {k: v for k, v in cam.items() if k not in ("azimuth", "elevation", "roll")}
            c["rotations"] = rot
        jobs.append(Job(scene.with_(camera=c)))
    return jobs


def elevation_sweep(scene: Scene, frames: int, start: float = -90.0, stop: float = 90.0) -> list[Job]:
    """The camera's elevation from ``start`` to ``stop`` degrees (both included), at the scene's
    azimuth.

    Examples
    --------
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import elevation_sweep
    >>> [j.scene.camera["elevation"] for j in elevation_sweep(Scene(volume="sample:ball"), 3)]
    [-90.0, 0.0, 90.0]
    """
    frames = _count("frames", frames)
    start, stop = _finite("start", start), _finite("stop", stop)
    cam = dict(scene.camera)
    if cam.get("eye") is not None or cam.get("rotations") is not None:
        raise ParameterError("invalid parameter `sweep`: an elevation sweep needs an orbit camera")
    span = stop - start
    return [Job(scene.with_(camera={**cam, "elevation": start + span * (i / max(frames - 1, 1))}))
            for i in range(frames)]


def clip_sweep(scene: Scene, volume, frames: int, axis: str = "z") -> list[Job]:
    """A clip plane moving through the volume along world ``axis``: at frame ``i`` it keeps the
    part of the volume beyond ``(i + 0.5) / frames`` of the box (the scene's own clip planes
    stay).

    Examples
    --------
    >>> import voxray
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import clip_sweep
    >>> jobs = clip_sweep(Scene(volume="sample:ball"), voxray.phantoms.ball(8), 2, "x")
    >>> [j.scene.clip_planes[-1][0][0] for j in jobs]
    [1.5, 5.5]
    """
    frames = _count("frames", frames)
    if axis not in ("x", "y", "z"):
        raise ParameterError(f"invalid parameter `clip`: must be a world axis x, y or z, got {axis!r}")
    a = "xyz".index(axis)
    corners = volume.box_corners()
    lo, hi = min(c[a] for c in corners), max(c[a] for c in corners)
    normal = tuple(1.0 if k == a else 0.0 for k in range(3))
    centre = [sum(c[k] for c in corners) / 8 for k in range(3)]
    jobs = []
    for i in range(frames):
        point = list(centre)
        point[a] = lo + (hi - lo) * (i + 0.5) / frames
        jobs.append(Job(scene.with_(clip_planes=[*scene.clip_planes, (tuple(point), normal)])))
    return jobs


def slice_sweep(scene: Scene, volume, axis: str = "z", frames: int | None = None) -> list[Job]:
    """Slices through the volume along array ``axis`` (``"z"``, ``"y"`` or ``"x"``): every slice,
    or ``frames`` of them evenly spaced from the first to the last.

    Examples
    --------
    >>> import voxray
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import slice_sweep
    >>> [j.slice_index for j in slice_sweep(Scene(volume="sample:ball"), voxray.phantoms.ball(8), "z", 3)]
    [0, 4, 7]
    """
    if axis not in ("z", "y", "x"):
        raise ParameterError(f"invalid parameter `sweep`: must be elevation or an array axis z, y or x, got {axis!r}")
    n = volume.shape["zyx".index(axis)]
    if frames is None:
        indices = list(range(n))
    else:
        frames = _count("frames", frames)
        indices = [round(i * (n - 1) / max(frames - 1, 1)) for i in range(frames)]
    return [Job(scene, axis, k) for k in indices]


def keyframes(scenes: list[Scene], volume, frames: int, size: tuple[int, int]) -> list[Job]:
    """``frames`` views through the keyframe ``scenes`` (the first and last frames are the
    first and last scenes; ``frames = m * (len(scenes) - 1) + 1`` lands on every one), camera
    by slerp and Catmull-Rom, transfer functions and clip planes point by point where they
    match (see :mod:`voxray.animation.keyframes`).

    Examples
    --------
    >>> import voxray
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import keyframes
    >>> a, b = Scene(volume="sample:ball"), Scene(volume="sample:ball", camera={"azimuth": 90})
    >>> jobs = keyframes([a, b], voxray.phantoms.ball(8), 3, (16, 16))
    >>> jobs[0].scene is a, jobs[2].scene is b
    (True, True)
    """
    from voxray.animation.keyframes import between, resolve

    frames = _count("frames", frames)
    if len(scenes) < 2:
        raise ParameterError("invalid parameter `scenes`: keyframes need at least two scenes")
    if frames < 2:
        raise ParameterError("invalid parameter `frames`: keyframes need at least two frames")
    keys = [resolve(s, volume, size) for s in scenes]
    last = len(scenes) - 1
    return [Job(between(scenes, keys, last * i / (frames - 1) if i < frames - 1 else float(last)))
            for i in range(frames)]


def time_sweep(scene: Scene, frames: int, count: int | None = None) -> list[Job]:
    """The frames of the 4D series ``scene.volume`` holds (``frames`` of them), every one or
    ``count`` evenly spaced.

    Examples
    --------
    >>> from voxray.scene import Scene
    >>> from voxray.animation.paths import time_sweep
    >>> [j.frame for j in time_sweep(Scene(volume="series.nii.gz"), 10, 4)]
    [0, 3, 6, 9]
    """
    if count is None:
        indices = list(range(frames))
    else:
        count = _count("frames", count)
        indices = [round(i * (frames - 1) / max(count - 1, 1)) for i in range(count)]
    return [Job(scene, frame=k) for k in indices]
