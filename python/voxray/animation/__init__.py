"""Movies: turntables, sweeps and keyframe animations, rendered headless and streamed to a file.

:func:`movie` turns a volume or scenes into frame jobs (:mod:`voxray.animation.paths`), renders
each frame once (in order, or fanned out over threads or Dask workers, with a bounded number
in flight), and streams the frames to the encoder (:mod:`voxray.animation.encode`): memory
stays flat whatever the frame count. Projection movies keep one window for every frame (the
first frame's range unless ``window`` and ``level`` are given), so brightness does not flicker.
"""

from __future__ import annotations

import collections
import dataclasses
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.animation.paths import Job

__all__ = ["movie", "frame_jobs", "render_frame", "frames"]

#: Frames of a turntable when no path is asked for.
DEFAULT_TURNTABLE = 72
#: Frames of an elevation or clip sweep when ``frames`` is not given.
DEFAULT_SWEEP = 60


def _scene_of(volume, mode: str, camera, options: dict):
    """A scene holding a volume given as an array, a camera and render keywords."""
    from voxray.camera import Camera
    from voxray.scene import Scene
    from voxray.transfer import TransferFunction, TransferFunction2D

    names = {f.name for f in dataclasses.fields(Scene)} - {"volume", "mode", "camera", "size"}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ParameterError(f"invalid parameter `{unknown[0]}`: not a render option of movies "
                             f"(allowed: {', '.join(sorted(names))})")
    kw = dict(options)
    tf = kw.get("transfer_function")
    if isinstance(tf, str):
        kw["transfer_function"] = {"preset": tf}
    elif isinstance(tf, (TransferFunction, TransferFunction2D)):
        kw["transfer_function"] = tf.to_dict()
    elif tf is None:
        kw.pop("transfer_function", None)
    if camera is None:
        camera = Camera()
    if not isinstance(camera, Camera):
        raise ParameterError(f"invalid parameter `camera`: must be a voxray.Camera, got {type(camera).__name__}")
    cam = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(camera).items()
           if v is not None}
    name = getattr(volume, "path", None) or "(in memory)"
    return Scene(volume=str(name), mode=mode, camera=cam, **kw)


def _scenes(source) -> list:
    """Scenes from a scene, a scene file, or a list of them (keyframes)."""
    from voxray.scene import Scene, load_scene

    items = list(source) if isinstance(source, (list, tuple)) else [source]
    out = []
    for s in items:
        if isinstance(s, Scene):
            out.append(s)
        elif isinstance(s, (str, os.PathLike)):
            out.append(load_scene(s))
        else:
            raise ParameterError(f"invalid parameter `source`: a keyframe must be a Scene or a scene file, got "
                                 f"{type(s).__name__}")
    return out


def frame_jobs(source, *, turntable: int | None = None, degrees: float = 360.0, axis: str = "up",
               sweep: str | None = None, sweep_range: Sequence[float] | None = None, clip: str | None = None,
               frames: int | None = None, size=None, mode: str = "mip", camera=None, **options):
    """The volume, the frame size and the frame jobs of a movie (see :func:`movie`).

    Examples
    --------
    >>> import voxray
    >>> from voxray.animation import frame_jobs
    >>> vol, size, jobs = frame_jobs(voxray.phantoms.ball(8), turntable=4, size=16)
    >>> size, len(jobs)
    ((16, 16), 4)
    """
    import voxray
    from voxray.animation import paths
    from voxray.render import _size
    from voxray.volume import Volume

    if sweep == "time":
        return _time_jobs(source, frames, size, mode, camera, options)
    if isinstance(source, Volume):
        volume = source
        scenes = [_scene_of(source, mode, camera, options)]
    else:
        if options or camera is not None or mode != "mip":
            raise ParameterError("invalid parameter `source`: scenes carry their own mode, camera and options; "
                                 "give a volume to set them")
        scenes = _scenes(source)
        if not scenes:
            raise ParameterError("invalid parameter `source`: no scenes given")
        if len({s.volume for s in scenes}) > 1:
            raise ParameterError("invalid parameter `source`: keyframe scenes show different volumes: "
                                 + ", ".join(sorted({s.volume for s in scenes})))
        volume = voxray.load(scenes[0].volume)
    size = _size(size) if size is not None else tuple(scenes[0].size)
    # Every job's scene at the movie's size: a job renders as its frame.
    scenes = [s if tuple(s.size) == size else s.with_(size=size) for s in scenes]
    chosen = [n for n, v in (("turntable", turntable), ("sweep", sweep), ("clip", clip)) if v is not None]
    if len(chosen) > 1:
        raise ParameterError(f"invalid parameter `{chosen[1]}`: give one of turntable, sweep and clip")
    if len(scenes) > 1:
        if chosen:
            raise ParameterError(f"invalid parameter `{chosen[0]}`: keyframe scenes make their own path")
        n = frames if frames is not None else 24 * (len(scenes) - 1) + 1
        return volume, size, paths.keyframes(scenes, volume, n, size)
    base = scenes[0]
    if sweep == "elevation":
        lo, hi = (-90.0, 90.0) if sweep_range is None else tuple(sweep_range)
        return volume, size, paths.elevation_sweep(base, frames or DEFAULT_SWEEP, lo, hi)
    if sweep is not None:
        jobs = paths.slice_sweep(base, volume, sweep, frames)
        if sweep_range is not None:
            lo, hi = (float(v) for v in sweep_range)
            jobs = [j for j in jobs if lo <= j.slice_index <= hi]
            if not jobs:
                raise ParameterError(f"invalid parameter `sweep_range`: no slice of axis {sweep} in {lo:g}..{hi:g}")
        return volume, size, jobs
    if clip is not None:
        return volume, size, paths.clip_sweep(base, volume, frames or DEFAULT_SWEEP, clip)
    if frames is not None and turntable is None:
        turntable = frames
    return volume, size, paths.turntable(base, DEFAULT_TURNTABLE if turntable is None else turntable, degrees,
                                         axis)


def _time_jobs(source, frames, size, mode, camera, options):
    """The jobs of a movie through the frames of a 4D NIfTI series (a path, or a scene naming
    one): each frame read when its turn comes."""
    import voxray
    from voxray.animation import paths
    from voxray.io.nifti import nifti_frames
    from voxray.render import _size
    from voxray.scene import Scene

    if isinstance(source, Scene):
        scene = source
    elif isinstance(source, (str, os.PathLike)) and not os.fspath(source).lower().endswith(".json"):
        scene = None
    else:
        scenes = _scenes(source)
        if len(scenes) != 1:
            raise ParameterError("invalid parameter `sweep`: a time sweep takes one series (a path or a scene)")
        scene = scenes[0]
    path = os.fspath(source) if scene is None else scene.volume
    if not path.lower().endswith((".nii", ".nii.gz")):
        raise ParameterError("invalid parameter `sweep`: time sweeps read 4D NIfTI series; give the file's path")
    n = nifti_frames(Path(path))
    first = voxray.load(path, frame=0 if n > 1 else None)
    if scene is None:
        scene = _scene_of(first, mode, camera, options).with_(volume=path)
    size = _size(size) if size is not None else tuple(scene.size)
    scene = scene if tuple(scene.size) == size else scene.with_(size=size)
    jobs = paths.time_sweep(scene, n, frames)
    if n == 1:
        jobs = [Job(j.scene, frame=None) for j in jobs]
    return first, size, jobs


def _rgb(pixels: np.ndarray) -> np.ndarray:
    if pixels.ndim == 2:
        return np.repeat(pixels[..., None], 3, axis=2)
    if pixels.shape[2] == 4:  # straight alpha over black
        a = pixels[..., 3:4].astype(np.float32) / 255
        return np.round(pixels[..., :3] * a).astype(np.uint8)
    return pixels


def render_frame(volume, job: Job, size: tuple[int, int], threads: int | None = None,
                 slice_window: tuple[float, float] | None = None) -> np.ndarray:
    """One frame as (H, W, 3) uint8: the job's scene rendered at ``size`` and mapped to 8 bits
    as ``voxray render`` writes it, or its slice under ``slice_window`` (window, level).

    Examples
    --------
    >>> import voxray
    >>> from voxray.animation import render_frame
    >>> from voxray.animation.paths import Job
    >>> from voxray.scene import Scene
    >>> render_frame(voxray.phantoms.ball(8), Job(Scene(volume="sample:ball")), (12, 10)).shape
    (10, 12, 3)
    """
    scene = job.scene
    if job.frame is not None:
        import voxray

        volume = voxray.load(scene.volume, frame=job.frame)
    if job.slice_axis is None:
        img = scene.render(volume=volume, size=size, threads=threads)
        return _rgb(img.to_uint8(**scene.png_args()))
    import voxray
    from voxray.colormaps import apply_colormap

    sl = voxray.slice(volume, axis=job.slice_axis, index=job.slice_index, threads=threads)
    window, level = (scene.window, scene.level) if scene.window is not None else (slice_window or (None, None))
    rgb = apply_colormap(sl.values, scene.colormap or "gray", window, level, mask=np.isfinite(sl.values))
    px, py = sl.pixel_size
    if abs(py / px - 1) > 1e-6:  # square pixels on screen
        from PIL import Image

        h, w = rgb.shape[:2]
        rgb = np.asarray(Image.fromarray(rgb).resize((w, max(1, round(h * py / px))), Image.Resampling.BILINEAR))
    return rgb


def _fixed_window(volume, jobs: list[Job], size, threads) -> tuple[list[Job], tuple | None, dict]:
    """Projection movies keep one window: the given one, else the first frame's range. Returns
    the jobs, the window of slice sweeps, and the frames already rendered (by index)."""
    first = jobs[0]
    if first.slice_axis is not None:
        if first.scene.window is not None:
            return jobs, None, {}
        from voxray.transfer import robust_range

        lo, hi = robust_range(volume.data)
        return jobs, (max(hi - lo, 1e-12), (hi + lo) / 2), {}
    if first.scene.mode in ("dvr", "iso") or first.scene.window is not None:
        return jobs, None, {}
    img = first.scene.render(volume=volume, size=size, threads=threads)
    v = img.values[img.hit & np.isfinite(img.values)] if img.hit is not None else img.values[np.isfinite(img.values)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    window, level = max(hi - lo, 1e-12), (hi + lo) / 2
    jobs = [Job(j.scene.with_(window=window, level=level), j.slice_axis, j.slice_index, j.frame) for j in jobs]
    return jobs, None, {0: _rgb(img.to_uint8(**jobs[0].scene.png_args()))}


def frames(volume, jobs: list[Job], size, *, threads: int | None = None, client=None,
           slice_window=None, cached: dict | None = None):
    """Yield every frame of ``jobs`` in order, each rendered once: one after another with all
    cores (``threads`` None or 1 worker), ``threads`` frames at a time on one core each, or on
    the Dask ``client``'s workers; never more than a few frames per worker in flight.
    ``cached`` holds frames already rendered, by index (they are yielded, not rendered).

    Examples
    --------
    >>> import voxray
    >>> from voxray.animation import frame_jobs, frames
    >>> vol, size, jobs = frame_jobs(voxray.phantoms.ball(8), turntable=3, size=8)
    >>> [f.shape for f in frames(vol, jobs, size, threads=2)]
    [(8, 8, 3), (8, 8, 3), (8, 8, 3)]
    """
    cached = dict(cached or {})
    if client is not None:
        remote = client.scatter(volume, broadcast=True)
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        submit = lambda j: client.submit(render_frame, remote, j, size, 1, slice_window, pure=False)  # noqa: E731
        result = lambda f: f.result()  # noqa: E731
        pool = None
    elif threads is not None and threads > 1:
        from concurrent.futures import ThreadPoolExecutor

        workers = int(threads)
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="voxray-movie")
        submit = lambda j: pool.submit(render_frame, volume, j, size, 1, slice_window)  # noqa: E731
        result = lambda f: f.result()  # noqa: E731
    else:
        for k, j in enumerate(jobs):
            yield cached.pop(k) if k in cached else render_frame(volume, j, size, threads, slice_window)
        return
    # Futures (or frames already at hand) in frame order, a bounded window of them.
    pending: collections.deque = collections.deque()
    it = enumerate(jobs)

    def push() -> bool:
        nxt = next(it, None)
        if nxt is None:
            return False
        k, j = nxt
        pending.append((True, cached.pop(k)) if k in cached else (False, submit(j)))
        return True

    try:
        while len(pending) < 2 * workers and push():
            pass
        while pending:
            ready, item = pending.popleft()
            push()
            yield item if ready else result(item)
    finally:
        for ready, item in pending:
            if not ready:
                item.cancel()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def movie(
    source,
    path: str | os.PathLike,
    *,
    turntable: int | None = None,
    degrees: float = 360.0,
    axis: str = "up",
    sweep: str | None = None,
    sweep_range: Sequence[float] | None = None,
    clip: str | None = None,
    frames: int | None = None,
    fps: float = 24.0,
    size: int | Sequence[int] | None = None,
    quality: int = 8,
    threads: int | None = None,
    client=None,
    progress: Callable[[int, int], None] | None = None,
    mode: str = "mip",
    camera=None,
    **options,
) -> Path:
    """Render a movie of a volume or of scenes and write it to ``path``.

    Parameters
    ----------
    source : Volume, Scene, scene file, or a list of scenes / scene files
        A volume (shown with ``mode``, ``camera`` and the render ``options`` of
        :func:`voxray.render`), one scene to move the camera of, or two or more keyframe
        scenes to animate between.
    path : str or path
        ``.mp4`` (H.264), ``.webm`` (VP9), ``.gif`` (looping, one palette) or a folder for PNG
        frames (a path without a suffix). Written under a temporary name and renamed when
        complete: an interrupted movie leaves nothing under ``path``.
    turntable : int, optional
        Frames of a turn by ``degrees`` about ``axis`` (``"up"``: the camera orbits; ``"x"``,
        ``"y"``, ``"z"``: the volume turns about that world axis). Frame ``i`` is at
        ``i * degrees / turntable``, so a full turn loops. The default path (72 frames).
    sweep : {"elevation", "z", "y", "x", "time"}, optional
        The camera's elevation from ``sweep_range[0]`` to ``sweep_range[1]`` (default -90
        to 90 degrees), slices through the volume along an array axis (every slice, or
        ``frames`` of them, within ``sweep_range`` slice indices), or the frames of a 4D
        NIfTI series (``source`` its path or a scene naming it; each frame read in turn).
    clip : {"x", "y", "z"}, optional
        A clip plane moving through the volume along a world axis.
    frames : int, optional
        Frames of a sweep, clip or keyframe movie (keyframes: the first and last frames are
        the first and last scenes; ``m * (keys - 1) + 1`` frames land on every key).
    fps : float
        Frames per second.
    size : int or (width, height), optional
        Frame size (default: the scene's, 512 x 512 for a volume).
    quality : int
        0 to 10 (10 best): the video codec's constant-quality factor.
    threads : int, optional
        Frames rendered at once, each on one core (default: one frame at a time on all
        cores). The frames are the same bits either way.
    client : dask.distributed.Client, optional
        Render the frames on this cluster's workers instead.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame is written.

    Returns
    -------
    Path
        The file (or folder) written.

    Examples
    --------
    >>> import os, tempfile
    >>> import voxray
    >>> out = voxray.movie(voxray.phantoms.ball(16), os.path.join(tempfile.mkdtemp(), "spin.gif"),
    ...                    turntable=8, size=32, fps=8)
    >>> from PIL import Image
    >>> Image.open(out).n_frames
    8
    """
    from voxray.animation.encode import BackgroundWriter, GifWriter, open_writer

    volume, size, jobs = frame_jobs(source, turntable=turntable, degrees=degrees, axis=axis, sweep=sweep,
                                    sweep_range=sweep_range, clip=clip, frames=frames, size=size, mode=mode,
                                    camera=camera, **options)
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ParameterError(f"invalid parameter `threads`: must be a whole number >= 1, got {threads!r}")
    writer = open_writer(path, fps=fps, quality=quality)
    gif = isinstance(writer, GifWriter)
    writer = BackgroundWriter(writer)
    try:
        jobs, slice_window, cached = _fixed_window(volume, jobs, size, None if threads and threads > 1 else threads)
        if gif:
            if _grey(jobs[0]):
                writer.set_palette([np.zeros((1, 1, 3), np.uint8)])
            else:
                # One palette for the movie, from frames across it (kept for their turn).
                for k in sorted({0, len(jobs) // 3, 2 * len(jobs) // 3, len(jobs) - 1}):
                    if k not in cached:
                        cached[k] = render_frame(volume, jobs[k], size, None, slice_window)
                writer.set_palette(list(cached.values()))
        total = len(jobs)
        for done, rgb in enumerate(frames_of(volume, jobs, size, threads, client, slice_window, cached), start=1):
            writer.write(rgb)
            if progress is not None:
                progress(done, total)
        return writer.close()
    except BaseException:
        writer.abort()
        raise


def frames_of(volume, jobs, size, threads, client, slice_window, cached):
    """:func:`frames`, under a name that ``movie``'s ``frames`` keyword does not hide."""
    return frames(volume, jobs, size, threads=threads, client=client, slice_window=slice_window, cached=cached)


def _grey(job: Job) -> bool:
    """Whether every frame of a movie starting with ``job`` is grey (a grey GIF palette)."""
    scene = job.scene
    return (job.slice_axis is not None or scene.mode not in ("dvr", "iso")) and scene.colormap in (None, "gray", "grey")
