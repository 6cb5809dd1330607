"""Bricked, out-of-core and distributed rendering, on Dask.

The volume is cut into bricks; each brick (with its ghost voxels) is read on its own, rendered
by the core under the global camera into a partial image, and the partial images are reduced
in a tree: sums, maxima and minima for the projections (any order), the over operator in
visibility order for DVR and iso. Only one brick's voxels are in memory per task, so a volume
stored as zarr / OME-Zarr renders with bounded memory, on one machine (``client=None``) or on a
Dask cluster.

Examples
--------
>>> import voxray
>>> from voxray import distributed
>>> ball = voxray.phantoms.ball(40)
>>> img = distributed.render(ball, "xray", brick=16, size=32)
>>> bool(abs(img.values.max() - voxray.render(ball, "xray", size=32).values.max()) < 1e-3)
True
"""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import numpy as np

from voxray._errors import ParameterError
from voxray.image import Image
from voxray.render import COLOR_MODES, MODES, Prepared, prepare
from voxray.volume import Volume

__all__ = ["plan", "render", "render_layers", "isosurface", "DASK_MISSING"]

#: The one line shown when Dask is asked for but absent.
DASK_MISSING = "Dask is not installed: pip install 'voxray[dask]' (dask and distributed)"

#: Ghost voxels around each brick: one for the projections, two for colour (gradients).
GHOST = {"projection": 1, "colour": 2}


def plan(shape: Sequence[int], brick: int | Sequence[int]) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """The bricks of a volume of ``shape`` ``(z, y, x)``: ``(lo, hi)`` owned voxel ranges in
    ``(x, y, z)`` order, as the core takes them.

    Examples
    --------
    >>> from voxray.distributed import plan
    >>> len(plan((10, 20, 30), 16)), plan((10, 20, 30), 16)[0]
    (4, ((0, 0, 0), (16, 16, 10)))
    """
    size = (brick,) * 3 if isinstance(brick, (int, np.integer)) else tuple(brick)
    if len(size) != 3 or not all(isinstance(b, (int, np.integer)) and b >= 1 for b in size):
        raise ParameterError(f"invalid parameter `brick`: must be a positive integer or three, got {brick!r}")
    nz, ny, nx = (int(n) for n in shape)
    bz, by, bx = (int(b) for b in size)
    out = []
    for z0 in range(0, nz, bz):
        for y0 in range(0, ny, by):
            for x0 in range(0, nx, bx):
                out.append(((x0, y0, z0), (min(x0 + bx, nx), min(y0 + by, ny), min(z0 + bz, nz))))
    return out


def _geometry(volume: Volume) -> tuple:
    return volume.spacing_xyz, volume.origin, [tuple(c) for c in volume.direction.T]


def read_block(volume: Volume, lo, hi, kind: str) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The voxels of the brick owning ``[lo, hi)`` (x, y, z) with its ghost voxels, and the
    global index of the block's first voxel (x, y, z)."""
    ghost = GHOST[kind]
    nz, ny, nx = volume.shape
    dims = (nx, ny, nz)
    off = tuple(max(0, lo[a] - ghost) for a in range(3))
    end = tuple(min(dims[a], hi[a] + ghost) for a in range(3))
    return volume.read_block(off[::-1], end[::-1]), off


def render_block(block: np.ndarray, off, lo, hi, dims, geometry, prepared, kind: str) -> dict:
    """Render one brick's block under the global camera into a partial image (a dict of
    arrays, which pickles between processes)."""
    from voxray import _core

    spacing, origin, direction = geometry
    # Arrays that crossed a process boundary may arrive unaligned; the core wants C order.
    block = np.require(block, requirements=["C", "A"])
    settings = dict(prepared.settings, depth=False) if kind == "colour" else prepared.settings
    t0 = time.perf_counter()
    volume = {"data": block, "spacing": spacing, "origin": origin, "direction": direction, "prepared": None}
    out = _core.render_brick(volume, tuple(off), tuple(lo), tuple(hi), tuple(dims),
                             prepared.camera._core_args(prepared.width, prepared.height), settings,
                             prepared.look)
    # Where the time goes (seconds, summed over bricks as partial images fold).
    out["timing"] = {"read": 0.0, "render": time.perf_counter() - t0, "composite": 0.0}
    return out


def render_one(volume: Volume, lo, hi, prepared, kind: str) -> dict:
    """Read and render the brick owning voxels ``[lo, hi)`` (x, y, z); only its block is read."""
    t0 = time.perf_counter()
    block, off = read_block(volume, lo, hi, kind)
    t_read = time.perf_counter() - t0
    nz, ny, nx = volume.shape
    out = render_block(block, off, lo, hi, (nx, ny, nz), _geometry(volume), prepared, kind)
    out["timing"]["read"] = t_read
    return out


def combine(front: dict, back: dict) -> dict:
    """Reduce two partial images: projections fold in any order; colour lays ``back`` (the
    bricks further along every ray) under ``front``."""
    from voxray import _core

    t0 = time.perf_counter()
    if front["kind"] == "projection":
        out = _core.combine_partials(front, back)
    else:
        a = front["rgba"][..., 3:4]
        rgba = front["rgba"] + (1.0 - a) * back["rgba"]
        depth = np.where(np.isnan(front["depth"]), back["depth"], front["depth"])
        out = dict(front, rgba=rgba.astype(np.float32), depth=depth.astype(np.float32))
    ta, tb = front.get("timing", {}), back.get("timing", {})
    timing = {k: ta.get(k, 0.0) + tb.get(k, 0.0) for k in ("read", "render", "composite")}
    timing["composite"] += time.perf_counter() - t0
    out["timing"] = timing
    return out


def _tree(items: list, merge: Callable) -> object:
    """Pairwise reduction of neighbours, level by level (keeps the order of ``items``)."""
    while len(items) > 1:
        nxt = [merge(items[i], items[i + 1]) for i in range(0, len(items) - 1, 2)]
        if len(items) % 2:
            nxt.append(items[-1])
        items = nxt
    return items[0]


def _order(volume: Volume, bricks, camera: dict) -> list[int]:
    from voxray import _core

    nz, ny, nx = volume.shape
    return list(_core.brick_order(bricks, (nx, ny, nz), _geometry(volume), camera))


def _finish(volume: Volume, mode: str, total: dict, prepared) -> Image:
    from voxray import _core

    cam = {k: v for k, v in total["camera"].items() if k not in ("width", "height")}
    if total["kind"] == "projection":
        values, depth, hit = _core.finish_partial(total, float(prepared.settings["background"]))
        img = Image(values=values, depth=depth, hit=hit, mode=mode, step=total["step"], camera=cam)
        img.timing = total.get("timing")  # seconds spent reading, rendering, compositing
        return img
    rgba = total["rgba"]
    img = Image(values=rgba, depth=total["depth"], hit=rgba[..., 3] > 0, mode=mode, step=None, camera=cam,
                background=prepared.background)
    img.timing = total.get("timing")
    return img


def _client_of(client):
    if client is None:
        return None
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ParameterError(f"invalid parameter `client`: {DASK_MISSING}") from None
    return client


def render(
    volume: Volume,
    mode: str = "mip",
    *,
    client=None,
    brick: int | Sequence[int] = 128,
    progress: Callable[[int, int], None] | None = None,
    **kwargs,
) -> Image:
    """Render ``volume`` brick by brick, on a Dask cluster when ``client`` is given.

    Parameters
    ----------
    volume : Volume
        The volume; opened lazily (zarr, OME-Zarr) it is read brick by brick, never whole.
    mode : str
        As in :func:`voxray.render`.
    client : distributed.Client, optional
        Where the bricks run; without one they run here, one after another, with one brick's
        voxels in memory at a time.
    brick : int or (bz, by, bx)
        Voxels per brick side (owned; ghost voxels are added).
    progress : callable, optional
        Called as ``progress(done, total)`` as bricks finish.
    **kwargs
        The other arguments of :func:`voxray.render` (not ``mesh`` or ``box``). Inside a brick,
        DVR rays cannot stop early (what lies in front is another brick's), so the picture
        equals ``voxray.render(..., early_stop=1.0)``; colour renders need a step of at most
        one voxel. Give ``transfer_function`` and ``level`` explicitly for volumes larger than
        memory: their defaults read the whole volume.

    Returns
    -------
    Image

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray import distributed
    >>> ball = voxray.phantoms.ball(24)
    >>> a = distributed.render(ball, "mip", brick=(5, 24, 7), size=16)
    >>> bool(np.array_equal(a.values, voxray.render(ball, "mip", size=16).values))
    True
    """
    if not isinstance(volume, Volume):
        raise ParameterError(f"invalid parameter `volume`: must be a voxray.Volume, got {type(volume).__name__}")
    if mode not in MODES + COLOR_MODES:
        raise ParameterError(f"invalid parameter `mode`: must be one of {', '.join(MODES + COLOR_MODES)}, got {mode!r}")
    for bad in ("mesh", "box"):
        if kwargs.get(bad):
            raise ParameterError(f"invalid parameter `{bad}`: not available in bricked renders")
        kwargs.pop(bad, None)
    if progress is not None and not callable(progress):
        raise ParameterError("invalid parameter `progress`: must be a callable progress(done, total)")
    client = _client_of(client)
    prepared = prepare(volume, mode, **kwargs)
    kind = "colour" if mode in COLOR_MODES else "projection"
    bricks = plan(volume.shape, brick)
    total = len(bricks)
    if client is None:
        return _render_here(volume, mode, bricks, prepared, kind, progress)
    if prepared.settings["exec"]["threads"] is None:
        # Dask runs one task per worker thread: a task renders on one thread, not on all cores.
        exec_one = dict(prepared.settings["exec"], threads=1)
        prepared = Prepared(**{**prepared.__dict__, "settings": dict(prepared.settings, exec=exec_one)})
    from distributed import as_completed

    # A lazy volume travels as its store's address and each task reads its own block; an
    # in-memory one sends each task its block only. Either way every task can be rerun from
    # what the scheduler holds, should a worker die.
    if volume.is_loaded:
        nz, ny, nx = volume.shape
        geometry = _geometry(volume)
        futures = []
        for lo, hi in bricks:
            block, off = read_block(volume, lo, hi, kind)
            futures.append(client.submit(render_block, block, off, lo, hi, (nx, ny, nz), geometry, prepared, kind,
                                         pure=False))
    else:
        futures = [client.submit(render_one, volume, lo, hi, prepared, kind, pure=False) for lo, hi in bricks]
    if kind == "colour":
        first = futures[0].result()
        order = _order(volume, bricks, first["camera"])
        futures = [futures[i] for i in order]
    if progress is not None:
        done = 0
        for _ in as_completed(list(futures)):
            done += 1
            progress(done, total)
    # Every future stays referenced until the end: if a worker dies, the scheduler can then
    # recompute what it held from the bricks up, instead of cancelling the reduction.
    keep = list(futures)

    def merge(a, b):
        f = client.submit(combine, a, b, pure=False)
        keep.append(f)
        return f

    out = _tree(futures, merge).result()
    del keep
    return _finish(volume, mode, out, prepared)


def _prefetched(volume: Volume, bricks: list, read):
    """Yield ``(brick, read(brick), seconds)`` in order, reading the next brick on a
    background thread while the caller works on this one (zarr decompression and the core
    both release the GIL): reading and rendering overlap, and two blocks are in memory."""
    from concurrent.futures import ThreadPoolExecutor

    def timed(b):
        t = time.perf_counter()
        return b, read(b), time.perf_counter() - t

    if not bricks:
        return
    with ThreadPoolExecutor(1, thread_name_prefix="voxray-read") as ex:
        nxt = ex.submit(timed, bricks[0])
        for i in range(len(bricks)):
            item = nxt.result()
            if i + 1 < len(bricks):
                nxt = ex.submit(timed, bricks[i + 1])
            yield item


def _render_here(volume, mode, bricks, prepared, kind, progress) -> Image:
    """One brick at a time, folding as we go: memory for two bricks and one partial image."""
    total = len(bricks)
    nz, ny, nx = volume.shape
    dims, geometry = (nx, ny, nz), _geometry(volume)
    acc, done = None, 0
    if kind == "colour":
        # Visibility order needs the resolved camera, which the first partial carries.
        acc = render_one(volume, *bricks[0], prepared, kind)
        order = _order(volume, bricks, acc["camera"])
        first_at = order.index(0)
        todo = [bricks[i] for i in order]
        done = 1
    else:
        todo, first_at = bricks, None
    parts_in_front = []
    for n, ((lo, hi), (block, off), t_read) in enumerate(
            _prefetched(volume, [b for k, b in enumerate(todo) if k != first_at],
                        lambda b: read_block(volume, b[0], b[1], kind))):
        part = render_block(block, off, lo, hi, dims, geometry, prepared, kind)
        part["timing"]["read"] = t_read
        if kind == "colour" and n < first_at:
            parts_in_front.append(part)  # in front of the first brick: folded below
        else:
            acc = part if acc is None else combine(acc, part)
        done += 1
        if progress is not None:
            progress(done, total)
    if parts_in_front:
        front = parts_in_front[0]
        for part in parts_in_front[1:]:
            front = combine(front, part)
        acc = combine(front, acc)
    return _finish(volume, mode, acc, prepared)


#: Ghost voxels of a layer's block around a brick's world box (a label surface's smoothed
#: gradient reads two below a sample's cell and three above; one more for rounding).
LAYER_GHOST = 3


def layer_block(base: Volume, lo, hi, layer: Volume) -> tuple | None:
    """The voxels ``[start, end)`` (x, y, z) of ``layer`` that a layered render reads for the
    samples inside the base voxels ``[lo, hi)``, ghost voxels included, or None when the layer
    has no voxel there."""
    box = [(lo[a] - 0.5, hi[a] - 0.5) for a in range(3)]
    corners = np.array([[box[0][i], box[1][j], box[2][k], 1.0] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    q = (np.linalg.inv(layer.affine) @ base.affine @ corners.T)[:3].T
    qmin, qmax = q.min(axis=0), q.max(axis=0)
    nz, ny, nx = layer.shape
    n = (nx, ny, nz)
    if any(qmax[a] < -0.5 or qmin[a] > n[a] - 0.5 for a in range(3)):
        return None
    start = tuple(int(max(0, math.floor(qmin[a]) - LAYER_GHOST)) for a in range(3))
    end = tuple(int(min(n[a], math.floor(qmax[a]) + 2 + LAYER_GHOST)) for a in range(3))
    if any(end[a] <= start[a] for a in range(3)):
        return None
    return start, end


def render_layer_block(parts: list, brick: dict, how: dict) -> dict:
    """Render one brick of a layered render from its layers' blocks: ``parts`` holds per layer
    ``(layer argument, volume argument with the block's voxels, offset, whole dims)``."""
    from voxray import _core

    t0 = time.perf_counter()
    args = []
    for arg, volume, _, _ in parts:
        volume = dict(volume, data=np.require(volume["data"], requirements=["C", "A"]))
        args.append(dict(arg, volume=volume))
    brick = dict(brick, blocks=[(tuple(off), tuple(dims)) for _, _, off, dims in parts])
    rgba, depth, cam = _core.render_layers(args, how["camera"], how["settings"], how["blend"], how["reference_step"],
                                           how["early_stop"], how["lighting"], None, brick)
    cam = dict(cam, width=rgba.shape[1], height=rgba.shape[0])
    timing = {"read": 0.0, "render": time.perf_counter() - t0, "composite": 0.0}
    if how["blend"] == "max":
        return {"kind": "max", "value": rgba[..., 0].copy(), "depth": depth, "camera": cam, "timing": timing}
    return {"kind": "colour", "rgba": rgba, "depth": depth, "camera": cam, "timing": timing}


def read_layer_blocks(volumes, job: dict) -> list:
    """The parts of one job of a layered render, each layer's block read from its volume
    (``volumes[i]`` for layer ``i``; only that block of a lazily opened one)."""
    parts = []
    for i, start, end in job["blocks"]:
        v = volumes[i]
        block = v.read_block(start[::-1], end[::-1])
        nz, ny, nx = v.shape
        parts.append((job["args"][i], v._core(block), start, (nx, ny, nz)))
    return parts


def render_layer_job(volumes, job: dict, how: dict) -> dict:
    """Read and render one job of a layered render (a brick, or a brick of one layer)."""
    t0 = time.perf_counter()
    parts = read_layer_blocks(volumes, job)
    t_read = time.perf_counter() - t0
    out = render_layer_block(parts, job["brick"], how)
    out["timing"]["read"] = t_read
    return out


def combine_max(front: dict, back: dict) -> dict:
    """Fold two bricks' maxima of one layer; on a tie the front one (the earlier sample along
    the ray, as a single render keeps) stays."""
    t0 = time.perf_counter()
    take = back["value"] > front["value"]
    out = dict(front, value=np.where(take, back["value"], front["value"]),
               depth=np.where(take, back["depth"], front["depth"]))
    ta, tb = front.get("timing", {}), back.get("timing", {})
    out["timing"] = {k: ta.get(k, 0.0) + tb.get(k, 0.0) for k in ("read", "render", "composite")}
    out["timing"]["composite"] += time.perf_counter() - t0
    return out


def _fold(a: dict, b: dict) -> dict:
    return combine_max(a, b) if a["kind"] == "max" else combine(a, b)


def _layer_jobs(lp, bricks: list) -> tuple[list, int]:
    """The jobs of a bricked layered render and the number of groups: per brick one job of
    every layer there (over, color; one group), or one job per brick and layer (additive,
    max; a group per layer, summed or coloured at the end)."""
    shown = lp.shown
    base = shown[0].volume
    nz, ny, nx = base.shape
    carrier = {"dims": (nx, ny, nz), "spacing": base.spacing_xyz, "origin": base.origin,
               "direction": [tuple(c) for c in base.direction.T]}
    per_layer = lp.blend in ("additive", "max")
    seen = [False] * len(shown)
    jobs = []
    for k, (lo, hi) in enumerate(bricks):
        blocks = []
        for i, ly in enumerate(shown):
            b = layer_block(base, lo, hi, ly.volume)
            if b is not None:
                blocks.append((i, b[0], b[1]))
                seen[i] = True
        brick = dict(carrier, lo=tuple(lo), hi=tuple(hi))
        if per_layer:
            jobs += [{"brick_index": k, "group": blk[0], "brick": brick, "blocks": [blk]} for blk in blocks]
        elif blocks and (lp.blend != "color" or len(blocks) == len(shown)):
            # A colour volume's sample needs every component: a brick missing one adds nothing.
            jobs.append({"brick_index": k, "group": 0, "brick": brick, "blocks": blocks})
    for i, s in enumerate(seen):
        if not s:
            raise ParameterError(f"invalid parameter `layers`: layer {i} does not overlap the base layer's box "
                                 f"(no world point lies in both)")
    for job in jobs:
        job["args"] = {i: lp.args[i] for i, _, _ in job["blocks"]}
    return jobs, (len(shown) if per_layer else 1)


def _finish_layers(lp, groups: list) -> Image:
    """The image from each group's folded partial (None where a group had no job)."""
    from voxray import _core

    p = lp.prepared
    h, w = p.height, p.width
    cam = next(g["camera"] for g in groups if g is not None)
    cam = {k: v for k, v in cam.items() if k not in ("width", "height")}
    if lp.blend == "max":
        value = np.stack([np.full((h, w), -np.inf, np.float32) if g is None else g["value"] for g in groups])
        depth = np.stack([np.full((h, w), np.nan, np.float32) if g is None else g["depth"] for g in groups])
        points = [a["points"] for a in lp.args]
        rgba, depth = _core.colour_layer_maxima(points, np.ascontiguousarray(value, np.float32),
                                                np.ascontiguousarray(depth, np.float32))
    elif lp.blend == "additive":
        # Each layer's own composite, the colours summed and the opacities combined as
        # independent layers (as the single render's end does).
        done = [g for g in groups if g is not None]
        rgba = np.zeros((h, w, 4), np.float32)
        keep = np.ones((h, w), np.float32)
        for g in done:
            rgba[..., :3] += g["rgba"][..., :3]
            keep *= 1.0 - g["rgba"][..., 3]
        rgba[..., 3] = 1.0 - keep
        depths = np.stack([g["depth"] for g in done])
        depth = np.where(np.isnan(depths).all(axis=0), np.nan,
                         np.nanmin(np.where(np.isnan(depths), np.inf, depths), axis=0)).astype(np.float32)
    else:
        rgba, depth = groups[0]["rgba"], groups[0]["depth"]
    img = Image(values=rgba, depth=depth, hit=rgba[..., 3] > 0, mode="dvr", step=None, camera=cam,
                background=p.background)
    img.timing = {k: sum(g["timing"][k] for g in groups if g is not None) for k in ("read", "render", "composite")}
    return img


def render_layers(
    layers: Sequence,
    camera=None,
    *,
    blend: str = "over",
    client=None,
    brick: int | Sequence[int] = 128,
    progress: Callable[[int, int], None] | None = None,
    **kwargs,
) -> Image:
    """Render layers brick by brick, on a Dask cluster when ``client`` is given.

    The base layer's grid is cut into bricks; for each brick every layer's block of voxels
    around the brick's world box (on its own grid) is read, and the brick's part of every ray is
    rendered as :func:`voxray.layers.render_layers` renders the whole. The bricks' images fold
    in visibility order: ``over`` and ``color`` by the over operator; ``additive`` per layer
    by the over operator, then summed; ``max`` per layer by the maximum, then coloured.

    Parameters
    ----------
    layers : sequence of Layer (or Volume)
        As for :func:`voxray.layers.render_layers`; volumes opened lazily (zarr, OME-Zarr) are
        read block by block, never whole.
    camera : Camera, optional
        As for :func:`voxray.render`.
    blend : {"over", "additive", "max", "color"}
        As for :func:`voxray.layers.render_layers`.
    client : distributed.Client, optional
        Where the bricks run; without one they run here, one after another.
    brick : int or (bz, by, bx)
        Base voxels per brick side.
    progress : callable, optional
        Called as ``progress(done, total)`` as bricks finish.
    **kwargs
        The other arguments of :func:`voxray.layers.render_layers` (not ``cancel``). Rays do not
        stop early inside a brick, so the picture equals the single render with
        ``early_stop=1.0``; the max blend's equals it exactly. Give each colormap layer its
        ``window`` for volumes larger than memory (the default reads the whole volume).

    Returns
    -------
    Image

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray import distributed
    >>> from voxray.layers import Layer, render_layers
    >>> ball = voxray.phantoms.ball(24)
    >>> layers = [Layer(ball, colormap="green"), Layer(ball, colormap="magenta")]
    >>> a = distributed.render_layers(layers, blend="max", brick=10, size=16)
    >>> bool(np.array_equal(a.values, render_layers(layers, blend="max", size=16).values))
    True
    """
    from voxray import _core
    from voxray.layers import _plan

    if "cancel" in kwargs:
        raise ParameterError("invalid parameter `cancel`: not available in bricked renders")
    if progress is not None and not callable(progress):
        raise ParameterError("invalid parameter `progress`: must be a callable progress(done, total)")
    client = _client_of(client)
    lp = _plan(layers, camera, blend=blend, **kwargs)
    p = lp.prepared
    settings = dict(p.settings, depth=False, step=lp.step)
    if client is not None and settings["exec"]["threads"] is None:
        # Dask runs one task per worker thread: a task renders on one thread, not on all cores.
        settings["exec"] = dict(settings["exec"], threads=1)
    how = {"camera": p.camera._core_args(p.width, p.height), "settings": settings, "blend": lp.blend,
           "reference_step": lp.reference_step, "early_stop": lp.early_stop, "lighting": lp.lighting}
    base = lp.shown[0].volume
    bricks = plan(base.shape, brick)
    jobs, n_groups = _layer_jobs(lp, bricks)
    volumes = [ly.volume for ly in lp.shown]
    if not jobs:
        raise ParameterError("invalid parameter `layers`: no brick holds every layer of the colour volume")
    total = len(jobs)
    # Visibility order from the resolved camera, before any brick renders.
    cam = dict(_core.resolve_camera(base.box_corners(), how["camera"]), width=p.width, height=p.height)
    rank = {b: r for r, b in enumerate(_order(base, bricks, cam))}
    jobs.sort(key=lambda job: (rank[job["brick_index"]], job["group"]))
    if client is None:
        groups = _layer_jobs_here(volumes, jobs, n_groups, how, progress)
        return _finish_layers(lp, groups)
    from distributed import as_completed

    futures = []
    for job in jobs:
        if all(volumes[i].is_loaded for i, _, _ in job["blocks"]):
            parts = read_layer_blocks(volumes, job)
            futures.append(client.submit(render_layer_block, parts, job["brick"], how, pure=False))
        else:
            # Only the volumes this job reads travel (a lazy one as its store's address).
            mine = {i: volumes[i] for i, _, _ in job["blocks"]}
            futures.append(client.submit(render_layer_job, mine, job, how, pure=False))
    if progress is not None:
        for done, _ in enumerate(as_completed(list(futures)), 1):
            progress(done, total)
    # Every future stays referenced until the end, so that a lost worker's part is recomputed.
    keep = list(futures)

    def merge(a, b):
        f = client.submit(_fold, a, b, pure=False)
        keep.append(f)
        return f

    trees = []
    for g in range(n_groups):
        mine = [f for f, job in zip(futures, jobs) if job["group"] == g]
        trees.append(_tree(mine, merge) if mine else None)
    groups = [None if t is None else t.result() for t in trees]
    del keep
    return _finish_layers(lp, groups)


def _layer_jobs_here(volumes: list, jobs: list, n_groups: int, how: dict, progress) -> list:
    """The jobs (in visibility order) run here one after another, each group folded as its
    parts come and the next job's blocks read meanwhile: memory for one partial per group."""
    groups: list = [None] * n_groups
    for n, (job, parts, t_read) in enumerate(_prefetched(None, jobs, lambda j: read_layer_blocks(volumes, j)), 1):
        part = render_layer_block(parts, job["brick"], how)
        part["timing"]["read"] = t_read
        g = job["group"]
        groups[g] = part if groups[g] is None else _fold(groups[g], part)
        if progress is not None:
            progress(n, len(jobs))
    return groups


def mesh_block(volume: Volume, lo, hi, level: float, threads: int | None = 1):
    """Marching cubes over the cells of the brick owning ``[lo, hi)`` (x, y, z), from its block
    (one voxel below, two beyond, for gradients): vertices, normals, faces, global vertex ids."""
    from voxray import _core

    nz, ny, nx = volume.shape
    dims = (nx, ny, nz)
    off = tuple(max(0, lo[a] - 1) for a in range(3))
    end = tuple(min(dims[a], hi[a] + 2) for a in range(3))
    block = np.require(volume.read_block(off[::-1], end[::-1]), requirements=["C", "A"])
    from voxray._execution import execution_args

    return _core.isosurface_brick(volume._core(block), off, tuple(lo), tuple(hi), dims, float(level),
                                  execution_args(threads))


def weld(parts: list) -> "Mesh":
    """Join brick meshes: vertices with the same global id (on shared brick faces) become one,
    numbered in id order."""
    from voxray.mesh import Mesh

    parts = [p for p in parts if len(p[0])]
    if not parts:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    starts = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    ids = np.concatenate([p[3] for p in parts])
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    vertices = np.concatenate([p[0] for p in parts])[first]
    normals = np.concatenate([p[1] for p in parts])[first]
    faces = np.concatenate([inverse[p[2].astype(np.int64) + s] for p, s in zip(parts, starts)]).astype(np.uint32)
    return Mesh(vertices, normals, faces).merged()


def isosurface(
    volume: Volume,
    level: float,
    *,
    client=None,
    brick: int | Sequence[int] = 128,
    progress: Callable[[int, int], None] | None = None,
):
    """Marching cubes brick by brick, on a Dask cluster when ``client`` is given; the brick
    meshes weld along their shared faces into exactly the mesh :func:`voxray.isosurface` makes
    (the same vertices, normals and triangles; vertices numbered in another order).

    Examples
    --------
    >>> import numpy as np, voxray
    >>> from voxray import distributed
    >>> ball = voxray.phantoms.ball(24)
    >>> a = distributed.isosurface(ball, 0.5, brick=7)
    >>> b = voxray.isosurface(ball, 0.5)
    >>> len(a.vertices) == len(b.vertices) and bool(abs(a.stats().area - b.stats().area) < 1e-9)
    True
    """
    if not isinstance(volume, Volume):
        raise ParameterError(f"invalid parameter `volume`: must be a voxray.Volume, got {type(volume).__name__}")
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise ParameterError(f"invalid parameter `level`: must be a number, got {level!r}") from None
    if not math.isfinite(level):
        raise ParameterError(f"invalid parameter `level`: must be finite, got {level}")
    client = _client_of(client)
    bricks = plan(volume.shape, brick)
    total = len(bricks)
    if client is None:
        parts = []
        for n, (_, part, _) in enumerate(
                _prefetched(volume, bricks, lambda b: mesh_block(volume, b[0], b[1], level, threads=None)), 1):
            parts.append(part)
            if progress is not None:
                progress(n, total)
        return weld(parts)
    from distributed import as_completed

    futures = [client.submit(mesh_block, volume, lo, hi, level, pure=False) for lo, hi in bricks]
    if progress is not None:
        for done, _ in enumerate(as_completed(list(futures)), 1):
            progress(done, total)
    return weld(client.gather(futures))


def parse_dask(spec: str):
    """A Dask client for ``local``, ``local:N`` (a LocalCluster of N worker processes) or
    ``tcp://HOST:PORT`` (an existing scheduler).

    Examples
    --------
    >>> from voxray.distributed import parse_dask
    >>> parse_dask("ftp://x")
    Traceback (most recent call last):
    ...
    voxray._errors.ParameterError: invalid parameter `dask`: must be local, local:N or tcp://HOST:PORT, got 'ftp://x'
    """
    ok = spec == "local" or spec.startswith("local:") or spec.startswith("tcp://")
    if not ok:
        raise ParameterError(f"invalid parameter `dask`: must be local, local:N or tcp://HOST:PORT, got {spec!r}")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ParameterError(f"invalid parameter `dask`: {DASK_MISSING}") from None
    if spec.startswith("tcp://"):
        return Client(spec, timeout="10s")
    n = 2
    if spec.startswith("local:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            n = 0
        if not 1 <= n <= 256:
            raise ParameterError(f"invalid parameter `dask`: local:N needs N from 1 to 256, got {spec!r}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=max(1, math.floor((__import__('os').cpu_count() or 1) / n)),
                           processes=True, dashboard_address=None)
    return Client(cluster)
