"""``voxray info``, ``mesh``, ``slice``, ``contour`` and ``convert``: what a file holds and the
geometry made from it."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._args import _UsageError, _close_dask, _floats, _label_table, _load, _mesh_level, _progress_bar, _size


def _cmd_info(args) -> int:
    if args.labels:
        return _info_labels(args)

    from voxray.io import format_of

    kind = format_of(args.input)
    frames = 1
    if args.frame is None and args.channel_axis == "c" and kind in ("nifti", "zarr"):
        from voxray.io.load import frame_count

        frames = frame_count(args.input)
        if frames > 1:
            args.frame = 0
    channels = 1
    if args.channel is None and kind in ("nifti", "nrrd", "metaimage", "tiff", "zarr"):
        from voxray.io.load import channel_count

        if args.channel_axis == "t":
            channels = channel_count(args.input, channel_axis="t")
        elif args.frame is not None:
            channels = channel_count(args.input, frame=args.frame)
        else:
            channels = channel_count(args.input)
        if channels > 1:
            args.channel = 0
    vol = _load(args)
    lo, hi, counts, edges = _value_summary(vol)
    print(f"input:       {args.input}")
    print(f"format:      {_FORMAT_NAMES.get(kind, kind)}")
    if frames > 1:
        print(f"frames:      {frames} (shown: frame 0; --frame T for another)")
    if channels > 1:
        axis = " --channel-axis t" if args.channel_axis == "t" else ""
        print(f"channels:    {channels} (shown: channel 0; --channel C{axis} for another, render --channels all{axis})")
    elif "channel" in vol.notes:
        print(f"channels:    {vol.notes['channel']}")
    if kind == "dicom":
        from voxray.io.dicom import list_series

        folder = Path(args.input) if Path(args.input).is_dir() else Path(args.input).parent
        for s in list_series(folder):
            print(f"series:      {s.uid}  {s.count} files  {s.modality}  {s.description}")
    print(f"shape:       {vol.shape} (z, y, x); dims {vol.dims} (x, y, z)")
    print(f"dtype:       {vol.dtype}")
    print("spacing:     (" + ", ".join(f"{s:g}" for s in vol.spacing) + ") (z, y, x)")
    print("origin:      (" + ", ".join(f"{s:g}" for s in vol.origin) + ") world (x, y, z)")
    print("direction:   " + "; ".join("(" + ", ".join(f"{v:.4g}" for v in col) + ")" for col in vol.direction.T) + " (columns i, j, k)")
    print(f"orientation: {vol.orientation_code()}")
    print("extent:      (" + ", ".join(f"{s:g}" for s in vol.extent) + ") world units (z, y, x)")
    print(f"values:      {lo:g} .. {hi:g}")
    print(f"memory:      {vol.nbytes / 2**20:.1f} MiB")
    for key, note in vol.notes.items():
        print(f"note:        {key}: {note}")
    if counts is not None:
        peak = counts.max() or 1
        print("histogram:")
        for c, a, b in zip(counts, edges[:-1], edges[1:]):
            print(f"  {a:>10.4g} .. {b:<10.4g} {c:>12d} {'#' * int(round(30 * c / peak))}")
    return 0


def _info_labels(args) -> int:
    from voxray.labels import label_stats

    vol = _load(args)
    table = _label_table(args, vol)
    stats = label_stats(vol, table)
    print(f"{len(stats)} labels in {args.input} (0, the background, left out)")
    print(f"{'label':>6}  {'name':<32} {'voxels':>10} {'volume':>12}  centroid (x, y, z)")
    for s in stats:
        c = ", ".join(f"{v:.2f}" for v in s["centroid"])
        print(f"{s['label']:>6}  {s['name'][:32]:<32} {s['voxels']:>10} {s['volume']:>12.6g}  ({c})")
    return 0


def _value_summary(vol, bins: int = 8, slab_bytes: int = 64 << 20):
    """The finite value range and an 8-bin histogram, read in z-slabs of about 64 MiB so that
    a large lazy volume is never held whole; a store with no chunks is its fill value alone."""
    import numpy as np

    uniform = getattr(vol._lazy, "uniform", lambda: None)() if not vol.is_loaded else None
    n = int(np.prod(vol.shape))
    if uniform is not None:
        v = float(uniform)
        edges = np.linspace(v, v + 1, bins + 1)
        return v, v, np.array([n] + [0] * (bins - 1)), edges
    nz, ny, nx = vol.shape
    step = max(1, slab_bytes // max(1, ny * nx * vol.dtype.itemsize))
    slabs = range(0, nz, step)

    def slab(z):
        block = vol.read_block((z, 0, 0), (min(nz, z + step), ny, nx))
        return block[np.isfinite(block)] if block.dtype.kind == "f" else block

    lo, hi = np.inf, -np.inf
    for z in slabs:
        b = slab(z)
        if b.size:
            lo, hi = min(lo, float(b.min())), max(hi, float(b.max()))
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return float("nan"), float("nan"), None, None
    counts = np.zeros(bins, np.int64)
    edges = np.linspace(lo, hi if hi > lo else lo + 1, bins + 1)
    # Integers of at most 16 bits: count each value once, then bin the distinct values (the
    # same counts as np.histogram, many times faster on large volumes).
    small = vol.dtype.kind in "iu" and vol.dtype.itemsize <= 2
    for z in slabs:
        b = slab(z)
        if small:
            per = np.bincount((b.ravel().astype(np.int64) - int(lo)), minlength=int(hi - lo) + 1)
            counts += np.histogram(np.arange(per.size) + lo, bins=edges, weights=per)[0].astype(np.int64)
        else:
            counts += np.histogram(b, bins=edges)[0]
    return lo, hi, counts, edges


_FORMAT_NAMES = {
    "sample": "built-in sample",
    "nifti": "NIfTI",
    "nrrd": "NRRD",
    "metaimage": "MetaImage",
    "tiff": "TIFF stack",
    "slices": "folder of 2D slices",
    "dicom": "DICOM series",
    "zarr": "zarr / OME-Zarr",
    "npy": "numpy .npy",
    "raw": "raw with JSON sidecar",
}


def _cmd_mesh(args) -> int:
    import voxray

    vol = _load(args)
    t0 = time.perf_counter()
    if args.labels:
        return _mesh_labels(args, vol, t0)
    level = _mesh_level(args)
    if args.dask or args.bricked:
        from voxray import distributed

        if level is None:
            raise _UsageError("--dask and --bricked need --iso-level (the default reads the whole volume)")
        if args.cap:
            raise _UsageError("--cap is not available with --dask or --bricked")
        client = distributed.parse_dask(args.dask) if args.dask else None
        bar = _progress_bar("bricks") if not args.quiet and sys.stderr.isatty() else None
        try:
            mesh = distributed.isosurface(vol, level, client=client, brick=args.brick, progress=bar)
        finally:
            if bar is not None:
                bar.close()
            _close_dask(client, args.dask)
    else:
        mesh = voxray.isosurface(vol, level, threads=args.threads, max_triangles=args.max_triangles, cap=args.cap)
    dt = time.perf_counter() - t0
    path = mesh.save(args.output)
    if not args.quiet:
        print(f"wrote {path} ({dt * 1000:.0f} ms)")
        stats = mesh.stats()
        print(stats)
        if not stats.watertight:
            print(mesh.openings(vol).replace("cap=True or ", ""))
    return 0


def _mesh_labels(args, vol, t0) -> int:
    from voxray.labels import label_meshes, save_label_meshes

    if args.dask or args.bricked or args.cap or args.iso_level is not None or args.level is not None:
        raise _UsageError("--labels meshes each label at its boundary; give no --iso-level, --cap, --dask or --bricked")
    wanted = [int(v) for v in _floats(args.only, len(args.only.split(",")), "--only")] if args.only else None
    meshes = label_meshes(vol, wanted, threads=args.threads)
    table = _label_table(args, vol)
    paths = save_label_meshes(meshes, args.output, table)
    if not args.quiet:
        where = paths[0] if len(paths) == 1 else f"{len(paths)} files in {args.output}"
        print(f"wrote {where} ({len(meshes)} labels, {(time.perf_counter() - t0) * 1000:.0f} ms)")
        for v, m in sorted(meshes.items()):
            st = m.stats()
            name = table[v].name if v in table else str(v)
            print(f"  {v:>5} {name[:32]:<32} {st.triangles:>8} triangles, area {st.area:.6g}, volume {st.volume:.6g}, "
                  f"{'watertight' if st.watertight else 'open'}")
    return 0


def _cmd_slice(args) -> int:
    import voxray

    vol = _load(args)
    kw = dict(interpolation=args.interpolation, thickness=args.thickness, slab=args.slab, threads=args.threads)
    if args.axis:
        if args.point or args.normal:
            raise _UsageError("give --axis with --index/--position, or --point with --normal")
        s = voxray.slice(vol, axis=args.axis, index=args.index, position=args.position, **kw)
    else:
        if not (args.point and args.normal):
            raise _UsageError("give --axis with --index/--position, or --point with --normal")
        s = voxray.slice(vol, point=_floats(args.point, 3, "--point"), normal=_floats(args.normal, 3, "--normal"),
                         up=_floats(args.up, 3, "--up") if args.up else None, pixel_size=args.pixel_size,
                         size=_size(args.size) if args.size else None, **kw)
    path = s.save(args.output, window=args.window, level=args.level, colormap=args.colormap)
    if not args.quiet:
        h, w = s.values.shape
        print(f"wrote {path} ({w}x{h}, pixel {s.pixel_size[0]:g} x {s.pixel_size[1]:g})")
    return 0


def _cmd_contour(args) -> int:
    import voxray
    from voxray.contours import save_contours

    vol = _load(args)
    if args.axis:
        s = voxray.slice(vol, axis=args.axis, index=args.index, position=args.position)
    elif args.point and args.normal:
        s = voxray.slice(vol, point=_floats(args.point, 3, "--point"), normal=_floats(args.normal, 3, "--normal"))
    else:
        raise _UsageError("give --axis with --index/--position, or --point with --normal")
    levels = _floats(args.levels, len(args.levels.split(",")), "--levels")
    lines = voxray.contours(s, levels)
    path = save_contours(args.output, lines, s)
    if not args.quiet:
        closed = sum(c.closed for c in lines)
        print(f"wrote {path} ({len(lines)} lines, {closed} closed, levels {', '.join(f'{v:g}' for v in levels)})")
    return 0


def _cmd_convert(args) -> int:
    from voxray.io import save

    vol = _load(args)
    path = save(vol, args.output)
    if not args.quiet:
        print(f"wrote {path} ({'x'.join(str(n) for n in vol.shape)} {vol.dtype}, spacing "
              + ", ".join(f"{s:g}" for s in vol.spacing) + ")")
    return 0
