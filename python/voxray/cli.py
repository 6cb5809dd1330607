"""The ``voxray`` command: render, info, demo.

Every failure prints one line ``voxray: error: ...`` and exits with status 2 (bad usage or
input) or 1 (anything else); ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are the one-line ``voxray: error: ...``, and which takes values
    that start with a minus sign (``--color -1,0,0``, ``--point -5,2,0``) as values."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        import re

        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+.\deE]+)*$")

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"voxray: error: {message}\n")
        raise SystemExit(2)


class _UsageError(Exception):
    pass


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise _UsageError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise _UsageError(f"{name} must be {n} comma-separated numbers, got {text!r}")
    return vals


def _number(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise _UsageError(f"{name} must be a number, got {text!r}") from None


def _size(text: str) -> tuple[int, int]:
    try:
        if "x" in text.lower():
            w, h = text.lower().split("x")
            return int(w), int(h)
        return int(text), int(text)
    except ValueError:
        raise _UsageError(f"--size must be N or WxH, got {text!r}") from None


def _add_input_args(p: argparse.ArgumentParser) -> None:
    from voxray.io import DEFAULT_MAX_VOXELS

    g = p.add_argument_group("input")
    g.add_argument("--max-voxels", type=int, default=DEFAULT_MAX_VOXELS, help="refuse larger inputs (default 2^31)")
    g.add_argument("--series", metavar="UID", help="DICOM: the SeriesInstanceUID to read (default: the largest)")
    g.add_argument("--scale-level", type=int, default=0, help="OME-Zarr: multiscale level, 0 the finest (default 0)")
    g.add_argument("--frame", type=int, help="4D NIfTI series: the 3D frame to read (0-based)")
    g.add_argument("--shape", metavar="Z,Y,X", help="raw input: voxels per axis (Y,X per file for a glob)")
    g.add_argument("--dtype", help="raw input: numpy type, e.g. uint8, int16, uint16, float32")
    g.add_argument("--endian", default="little", choices=("little", "big"), help="raw input byte order")
    g.add_argument("--spacing", metavar="Z,Y,X", help="voxel spacing (raw input, or to override a file's)")
    g.add_argument("--offset", type=int, default=0, help="raw input: bytes to skip at the start of each file")


def _load(args):
    import voxray

    shape = tuple(int(v) for v in _floats(args.shape, len(args.shape.split(",")), "--shape")) if args.shape else None
    return voxray.load(
        args.input,
        max_voxels=args.max_voxels,
        series=args.series,
        level=args.scale_level,
        frame=args.frame,
        shape=shape,
        dtype=args.dtype,
        endian=args.endian,
        spacing=_floats(args.spacing, 3, "--spacing") if args.spacing else None,
        offset=args.offset,
    )


def _add_camera_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera")
    g.add_argument("--azimuth", type=float, default=0.0, help="degrees about the view's up axis; 90 looks from +x (default 0)")
    g.add_argument("--elevation", type=float, default=0.0, help="degrees; positive moves the eye up, -90 looks from +y (default 0)")
    g.add_argument("--roll", type=float, default=0.0, help="degrees; positive turns the picture counterclockwise (default 0)")
    g.add_argument("--view", choices=("anterior", "posterior", "left", "right", "superior", "inferior"),
                   help="a named view of a medical volume (RAS+ world): anterior shows the face, superior up, the "
                        "patient's right on the screen's left; inferior is the axial view from the feet")
    g.add_argument("--rotate", metavar="X,Y,Z", help="turn the volume about world x, then y, then z (degrees) instead of orbiting")
    g.add_argument("--eye", metavar="X,Y,Z", help="look-at camera: eye position in world coordinates (looking at --target)")
    g.add_argument("--target", metavar="X,Y,Z", help="point looked at (default: the volume's centre)")
    g.add_argument("--up", metavar="X,Y,Z", default="0,-1,0", help="look-at camera: world direction shown upward (default 0,-1,0)")
    g.add_argument("--perspective", action="store_true", help="perspective projection (default orthographic)")
    g.add_argument("--fov", type=float, default=30.0, help="perspective vertical field of view, degrees (default 30)")
    g.add_argument("--zoom", type=float, default=1.0, help="magnification (default 1: the volume fills the view)")
    g.add_argument("--view-width", type=float, help="world units across the image (fixes the pixel size)")


def _camera(args):
    from voxray import Camera

    kw = dict(
        projection="perspective" if args.perspective else "orthographic",
        fov=args.fov,
        zoom=args.zoom,
        view_width=args.view_width,
        target=_floats(args.target, 3, "--target") if args.target else None,
    )
    if args.view:
        if args.eye or args.rotate or args.azimuth or args.elevation or args.roll:
            raise _UsageError("--view sets the direction: give no --eye, --rotate or orbit angles with it")
        return Camera(view=args.view, **kw)
    if args.eye:
        return Camera(eye=_floats(args.eye, 3, "--eye"), up=_floats(args.up, 3, "--up"), **kw)
    if args.rotate:
        return Camera(rotations=_floats(args.rotate, 3, "--rotate"), **kw)
    return Camera(azimuth=args.azimuth, elevation=args.elevation, roll=args.roll, **kw)


def _add_render_options(p: argparse.ArgumentParser) -> None:
    """The flags of every render option (:data:`voxray.options.RENDER_OPTIONS`)."""
    from voxray.options import RENDER_OPTIONS

    g = p.add_argument_group("render options")
    for o in RENDER_OPTIONS:
        if o.cli != "auto":
            continue
        if o.default is False:
            g.add_argument(o.flag, action="store_true", help=o.help)
        elif o.repeat:
            g.add_argument(o.flag, action="append", default=[], metavar=o.metavar, help=o.help + " (repeatable)")
        else:
            default = "" if o.default is None else f" (default {_shown(o.default)})"
            g.add_argument(o.flag, metavar=o.metavar, help=o.help + default)


def _shown(value) -> str:
    return ",".join(f"{v:g}" for v in value) if isinstance(value, tuple) else str(value)


def _render_options(args, colour: bool) -> dict:
    """The render keywords the option flags give (parsed; defaults where a flag is absent)."""
    from voxray.options import RENDER_OPTIONS

    kw = {}
    for o in RENDER_OPTIONS:
        if o.cli != "auto":
            continue
        given = getattr(args, o.name if not o.repeat else o.flag[2:].replace("-", "_"))
        if o.colour_only and not colour and given not in (None, False, []):
            raise _UsageError(f"{o.flag} applies to --mode dvr or iso")
        if o.colour_only and not colour:
            continue
        if given is None or given is False:
            kw[o.name] = o.default
        elif given is True:
            kw[o.name] = True
        else:
            parse = o.parse or str
            try:
                kw[o.name] = [parse(v) for v in given] if o.repeat else parse(given)
            except ValueError as e:
                raise _UsageError(f"{o.flag} {e}" if "must" in str(e) else f"{o.flag} must be a number, "
                                  f"got {given!r}") from None
    kw["clip_planes"] = [(p[:3], p[3:]) for p in kw.get("clip_planes", [])]
    if kw.get("interpolation") not in (None, "nearest", "trilinear"):
        raise _UsageError(f"--interpolation must be nearest or trilinear, got {kw['interpolation']!r}")
    return kw


def _threads(args) -> int | None:
    t = getattr(args, "threads", None)
    if t is None or isinstance(t, int):
        return t
    try:
        return int(t)
    except ValueError:
        raise _UsageError(f"--threads must be an integer, got {t!r}") from None


def _mesh_level(args) -> float | None:
    """``voxray mesh``'s iso level, from ``--iso-level`` or its old name ``--level``."""
    if args.level is not None:
        from voxray.options import deprecated

        deprecated("--level", "--iso-level", "flag")
        return args.level if args.iso_level is None else args.iso_level
    return args.iso_level


def _cmd_render(args) -> int:
    import voxray

    out = Path(args.output)
    if args.scene:
        return _render_scene(args, out)
    if not args.input:
        raise _UsageError("give an input volume or --scene")
    if args.size is None:
        args.size = "512"
    cam = _camera(args)
    vol = _load(args)
    colour = args.mode in ("dvr", "iso")
    if args.mode == "iso" and args.level is not None and args.window is None:
        from voxray.options import deprecated

        deprecated("--level", "--iso-level", "flag (as the iso level)")
        if args.iso_level is None:
            args.iso_level = str(args.level)
        args.level = None
    if (args.window is None) != (args.level is None):
        raise _UsageError("--window and --level go together")
    if args.mesh_level is not None:
        t0 = time.perf_counter()
        mesh = voxray.isosurface(vol, args.mesh_level, threads=_threads(args))
        pic = voxray.render_mesh(mesh, camera=cam, size=_size(args.size), volume=vol, threads=_threads(args))
        pic.save(out)
        if not args.quiet:
            h, w = pic.depth.shape
            print(f"wrote {out} ({w}x{h}, mesh at level {args.mesh_level:g}, {len(mesh.faces)} triangles, "
                  f"{(time.perf_counter() - t0) * 1000:.0f} ms)")
        return 0
    t0 = time.perf_counter()
    kw = _mode_options(args, colour)
    if args.label_table or (args.mode == "dvr" and getattr(vol, "intent", None) == "label"
                            and not (args.tf or args.preset)):
        _label_look(args, vol, kw)
    common = dict(camera=cam, size=_size(args.size), depth=args.depth is not None)
    if args.dask or args.bricked:
        img = _render_bricked(args, vol, {**kw, **common})
    else:
        img = voxray.render(vol, args.mode, **kw, **common)
    dt = time.perf_counter() - t0
    from voxray.image import all_or_nothing, save_array

    with all_or_nothing():  # the image and the depth map, or neither
        if args.colorbar or args.scale_bar or args.triad:
            _save_figure(args, img, out)
        else:
            img.save(out, window=args.window, level=args.level, colormap=args.colormap)
        if args.depth is not None and img.depth is not None:
            save_array(args.depth, img.depth)
    h, w = img.shape
    if not args.quiet:
        print(f"wrote {out} ({w}x{h}, {args.mode}, {dt * 1000:.0f} ms)")
        if args.depth is not None:
            print(f"wrote {args.depth} (depth)")
    return 0


def _save_figure(args, img, out: Path) -> None:
    """The PNG with the colorbar, scale bar and triad asked for."""
    import io

    from PIL import Image as PILImage

    from voxray.figure import annotate
    from voxray.image import atomic_write
    from voxray.io import format_of

    if out.suffix.lower() != ".png":
        raise _UsageError("--colorbar, --scale-bar and --triad draw on a PNG; write -o FILE.png")
    try:
        medical = format_of(args.input) in ("nifti", "dicom", "nrrd", "metaimage")
    except Exception:  # a source without a format (sample:NAME)
        medical = False
    pixels = img.to_uint8(window=args.window, level=args.level, colormap=args.colormap)
    pic, _ = annotate(pixels, img, colorbar=args.colorbar, window=args.window, level=args.level,
                      colormap=args.colormap, scale_bar=args.scale_bar, triad=args.triad, medical=medical,
                      units="mm" if medical else "")
    buf = io.BytesIO()
    PILImage.fromarray(pic).save(buf, format="PNG")
    atomic_write(out, lambda f: f.write(buf.getvalue()))


def _mode_options(args, colour: bool) -> dict:
    """The render keywords of the option flags, the transfer function and the background."""
    kw = _render_options(args, colour)
    if colour:
        if args.tf and args.preset:
            raise _UsageError("--tf and --preset are alternatives; give one")
        from voxray.transfer import load_transfer_function

        if args.window is not None or args.colormap:
            raise _UsageError("--window, --level and --colormap apply to the projection modes")
        background = args.background.strip().lower()
        kw.update(
            transfer_function=load_transfer_function(args.tf) if args.tf else args.preset,
            background=None if background == "none" else _floats(background, 3, "--background")
            if "," in background else _number(background, "--background"),
        )
    else:
        for flag, given in (("--tf", args.tf), ("--preset", args.preset)):
            if given:
                raise _UsageError(f"{flag} applies to --mode dvr or iso")
        kw["background"] = _number(args.background, "--background")
    return kw


def _render_bricked(args, vol, kw):
    from voxray import distributed

    if args.box:
        raise _UsageError("--box is not available with --dask or --bricked")
    kw.pop("box", None)
    client = distributed.parse_dask(args.dask) if args.dask else None
    bar = _progress_bar("bricks") if not args.quiet and sys.stderr.isatty() else None
    try:
        return distributed.render(vol, args.mode, client=client, brick=args.brick, progress=bar, **kw)
    finally:
        if bar is not None:
            bar.close()
        _close_dask(client, args.dask)


def _close_dask(client, spec: str | None) -> None:
    """Close the client (and the local cluster it started) quietly: a worker's comm closing
    while the cluster shuts down is logged by distributed as an error with a traceback, after
    the work has succeeded."""
    if client is None:
        return
    import logging

    loggers = [logging.getLogger(n) for n in ("distributed", "distributed.nanny", "distributed.worker",
                                               "distributed.scheduler", "distributed.core", "tornado")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        cluster = client.cluster if spec and spec.startswith("local") else None
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception:  # nothing is left to lose at this point; the result is written
        pass
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


class _progress_bar:
    """``[#####     ] 12/40 bricks`` on stderr, redrawn in place (with ``eta``: the rate and
    the time left)."""

    def __init__(self, what: str, eta: bool = False, draw: bool = True) -> None:
        self.what, self.shown, self.eta, self.total, self.draw = what, False, eta, 0, draw
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        self.total = total
        if not self.draw or done != total and done % max(1, total // 100):
            return  # at most about a hundred redraws
        n = int(30 * done / max(total, 1))
        tail = ""
        if self.eta and done:
            dt = time.perf_counter() - self.t0
            left = dt / done * (total - done)
            tail = f", {done / max(dt, 1e-9):.1f}/s, {int(left // 60)}:{int(left % 60):02d} left"
        sys.stderr.write(f"\r[{'#' * n}{' ' * (30 - n)}] {done}/{total} {self.what}{tail}  ")
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


def _render_scene(args, out: Path) -> int:
    from voxray.scene import load_scene

    if args.input:
        raise _UsageError("--scene names its own volume; give no input")
    scene = load_scene(args.scene)
    t0 = time.perf_counter()
    img = scene.render(size=_size(args.size) if args.size else None, threads=_threads(args))
    dt = time.perf_counter() - t0
    img.save(out, **scene.png_args())
    if not args.quiet:
        h, w = img.shape
        print(f"wrote {out} ({w}x{h}, {scene.mode} from {args.scene}, {dt * 1000:.0f} ms)")
    return 0


def _cmd_movie(args) -> int:
    import voxray

    out = Path(args.output)
    scenes = [i for i in args.inputs if i.lower().endswith(".json")]
    if scenes and len(scenes) != len(args.inputs):
        raise _UsageError("give one volume, or scene files (.json) only")
    if not scenes and len(args.inputs) != 1:
        raise _UsageError("give one volume (or two or more keyframe scenes, .json)")
    if (args.window is None) != (args.level is None):
        raise _UsageError("--window and --level go together")
    path_kw = dict(turntable=args.turntable, degrees=args.degrees, axis=args.axis, sweep=args.sweep,
                   clip=args.clip, frames=args.frames, fps=args.fps, quality=args.quality,
                   size=_size(args.size) if args.size else None, threads=_threads(args))
    if args.sweep_range:
        path_kw["sweep_range"] = _floats(args.sweep_range, 2, "--range")
    if scenes:
        source, kw = scenes, {}
    else:
        args.input = args.inputs[0]
        colour = args.mode in ("dvr", "iso")
        kw = _mode_options(args, colour)
        kw.pop("threads", None)  # frames at once (path_kw), not threads per frame
        if args.max_samples is not None:
            raise _UsageError("--max-samples does not apply to movies")
        kw.pop("max_samples", None)
        kw.update(mode=args.mode, camera=_camera(args))
        if not colour:
            kw.update(window=args.window, level=args.level, colormap=args.colormap)
        # A 4D series is read frame by frame, as the movie reaches each.
        source = args.inputs[0] if args.sweep == "time" else _load(args)
    client = None
    if args.dask:
        from voxray import distributed

        client = distributed.parse_dask(args.dask)
    bar = _progress_bar("frames", eta=True, draw=not args.quiet and sys.stderr.isatty())
    t0 = time.perf_counter()
    try:
        written = voxray.movie(source, out, client=client, progress=bar, **path_kw, **kw)
    finally:
        bar.close()
        _close_dask(client, args.dask)
    if not args.quiet:
        dt = time.perf_counter() - t0
        print(f"wrote {written} ({bar.total} frames, {dt:.1f} s, {bar.total / max(dt, 1e-9):.1f} frames/s)")
    return 0


def _cmd_info(args) -> int:
    import numpy as np

    if args.labels:
        return _info_labels(args)

    from voxray.io import format_of

    kind = format_of(args.input)
    vol = _load(args)
    lo, hi, counts, edges = _value_summary(vol)
    print(f"input:       {args.input}")
    print(f"format:      {_FORMAT_NAMES.get(kind, kind)}")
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


def _label_look(args, vol, kw: dict) -> None:
    """``--label-table``: the volume is a label map, shown in its table's colours (DVR, nearest)."""
    import numpy as np

    from voxray.labels import default_label_table, label_transfer_function, read_label_table

    if args.mode != "dvr":
        raise _UsageError("--label-table goes with --mode dvr")
    if args.tf or args.preset:
        raise _UsageError("--label-table makes the transfer function; give no --tf or --preset")
    if args.interpolation not in (None, "nearest"):
        raise _UsageError("--label-table samples label numbers as they are: give no --interpolation trilinear")
    values = np.unique(vol.data)
    given = args.label_table or "default"  # a NIfTI of intent LABEL without a table: distinct colours
    table = default_label_table(values) if given == "default" else read_label_table(given)
    kw.update(transfer_function=label_transfer_function(table, values), interpolation="nearest")


def _label_table(args, vol):
    from voxray.labels import default_label_table, read_label_table

    if getattr(args, "lut", None):
        return read_label_table(args.lut)
    import numpy as np

    return default_label_table(np.unique(vol.data))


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


def _cmd_demo(args) -> int:
    import voxray
    from voxray.contours import save_contours
    from voxray.phantoms import SAMPLES

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    size = _size(args.size)
    views = {"front": voxray.Camera(), "oblique": voxray.Camera(azimuth=30, elevation=20)}
    written = []
    t0 = time.perf_counter()

    def wrote(path):
        written.append(path)
        if not args.quiet:
            print(f"wrote {path}")

    for name in SAMPLES:
        vol = voxray.load(f"sample:{name}")
        for mode in voxray.MODES:
            for view, cam in views.items():
                # MinIP as it is read clinically: through a slab (the phantoms' air around the
                # object is the minimum of every whole ray).
                crop = _central_slab(vol) if mode == "minip" else None
                img = voxray.render(vol, mode, camera=cam, size=size, threads=args.threads, crop=crop)
                wrote(img.save(out / f"{name}-{mode}-{view}.png"))
        # Geometry: the isosurface half way up the value range, a slice and its contours.
        lo, hi = vol.value_range()
        level = lo + 0.5 * (hi - lo) if name != "shepp-logan" else 0.15
        # Colour: shaded DVR, the ray-cast isosurface with the box, and DVR cut open.
        cam = views["oblique"]
        img = voxray.render(vol, "dvr", camera=cam, size=size, shade=True, threads=args.threads)
        wrote(img.save(out / f"{name}-dvr-oblique.png"))
        img = voxray.render(vol, "iso", camera=cam, size=size, iso_level=level, box=True, threads=args.threads)
        wrote(img.save(out / f"{name}-iso-oblique.png"))
        centre = tuple(float(c) for c in vol.center)
        img = voxray.render(vol, "dvr", camera=cam, size=size, shade=True, preintegrate=True,
                            clip_planes=[(centre, (-1.0, 0.0, 0.0))], threads=args.threads)
        wrote(img.save(out / f"{name}-dvr-clipped.png"))
        mesh = voxray.isosurface(vol, level, threads=args.threads)
        wrote(mesh.save(out / f"{name}-mesh.ply"))
        pic = voxray.render_mesh(mesh, camera=views["oblique"], volume=vol, size=size, threads=args.threads)
        wrote(pic.save(out / f"{name}-mesh-oblique.png"))
        sl = voxray.slice(vol, axis="z", index=vol.shape[0] // 2)
        wrote(sl.save(out / f"{name}-slice-z.png"))
        wrote(save_contours(out / f"{name}-contours-z.svg", voxray.contours(sl, [level]), sl))
    real = _demo_volume(args.input)
    if real is not None:
        vol = voxray.load(real)
        stem = Path(str(real).replace("sample:", "")).name.split(".")[0] or "volume"
        cam = views["oblique"]
        wrote(voxray.render(vol, "mip", camera=cam, size=size, threads=args.threads).save(out / f"{stem}-mip.png"))
        wrote(voxray.render(vol, "dvr", camera=cam, size=size, shade=True, threads=args.threads).save(
            out / f"{stem}-dvr.png"))
        from voxray.transfer import _subsample, otsu_threshold

        level = otsu_threshold(_subsample(vol.data))
        wrote(voxray.render(vol, "iso", camera=cam, size=size, iso_level=level, threads=args.threads).save(
            out / f"{stem}-iso.png"))
        wrote(voxray.slice(vol, axis="z", index=vol.shape[0] // 2).save(out / f"{stem}-slice-z.png"))
    if not args.quiet:
        extra = f" and {real}" if real is not None else ""
        print(f"{len(written)} files from {len(SAMPLES)} samples{extra} ({len(voxray.MODES)} projections, dvr, iso, "
              f"meshes, slices, contours) in {time.perf_counter() - t0:.1f} s, in {out}/")
    return 0


def _central_slab(vol) -> tuple[float, ...]:
    """The world box of the volume cut to its middle tenth along z (and whole along x, y)."""
    corners = vol.box_corners()
    lo = [min(c[a] for c in corners) for a in range(3)]
    hi = [max(c[a] for c in corners) for a in range(3)]
    mid, half = (lo[2] + hi[2]) / 2, (hi[2] - lo[2]) / 20
    return (lo[0], hi[0], lo[1], hi[1], mid - half, mid + half)


def _demo_volume(given: str | None):
    """The real volume the demo renders: the one given, else engine.nii.gz from ../shared/data
    (beside the working folder or the source tree) when it is there."""
    if given:
        return given
    here = Path(__file__).resolve()
    for base in (Path.cwd().parent / "shared" / "data", *(p.parent / "shared" / "data" for p in here.parents[1:4])):
        if (base / "engine.nii.gz").is_file():
            return base / "engine.nii.gz"
    return None


def _cmd_view(args) -> int:
    from voxray.render import resolve_threads

    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise _UsageError("the viewer needs aiohttp: pip install 'voxray[viewer]'") from None
    from voxray.viewer.server import serve

    source = args.input or "sample:shepp-logan"
    if args.root:
        root = Path(args.root)
    elif source.startswith("sample:"):
        root = Path.cwd()
    else:
        root = Path(source).resolve().parent
    if not root.is_dir():
        raise _UsageError(f"--root {str(root)!r} is not a folder")
    if not (0 <= args.port <= 65535):
        raise _UsageError(f"--port must be 0 to 65535, got {args.port}")
    serve(source, root, host=args.host, port=args.port, open_browser=not args.no_browser,
          threads=resolve_threads(args.threads), idle_timeout=args.idle_timeout)
    return 0


def _parser() -> argparse.ArgumentParser:
    from voxray.colormaps import COLORMAPS
    from voxray.render import COLOR_MODES, INTERPOLATIONS, MODES
    from voxray.transfer import PRESETS

    p = _Parser(
        prog="voxray",
        description="Volume visualization on CPU cores. Inputs: NIfTI, NRRD, MetaImage, TIFF stacks, DICOM "
        "series, zarr / OME-Zarr, folders of slices, raw, .npy, or sample:NAME "
        "(ball, ellipsoid, shepp-logan, marschner-lobb, orientation).",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    r = sub.add_parser("render", help="render a projection to an image file",
                       description="Ray-cast a projection. PNG gets 8 bits (window/level or the image's range); "
                       ".npy and .tif keep the raw float32 values.")
    r.add_argument("input", nargs="?", help="volume file or sample:NAME (or give --scene)")
    r.add_argument("-o", "--output", required=True, help="output image: .png, .npy, .tif")
    r.add_argument("--scene", metavar="FILE.json", help="render a scene file (as the viewer saves it); --size overrides its size")
    r.add_argument("--mode", default="mip", choices=MODES + COLOR_MODES,
                   help="what each ray computes (default mip); dvr and iso give colour images")
    r.add_argument("--tf", metavar="FILE.json", help="dvr: transfer function file, 1D or 2D (default: --preset grey)")
    r.add_argument("--preset", choices=PRESETS, help="dvr: a built-in transfer function (CT ones in HU)")
    r.add_argument("--label-table", metavar="FILE",
                   help="dvr of a label map: each label in its colour from FILE (ITK-SNAP, FreeSurfer LUT, NiiVue "
                        "JSON) or 'default' (distinct colours); nearest sampling")
    _add_render_options(r)
    r.add_argument("--colormap", choices=COLORMAPS, help="PNG of a projection: colormap (default grey)")
    r.add_argument("--dask", metavar="SPEC",
                   help="render brick by brick on Dask: local, local:N (N worker processes) or tcp://HOST:PORT")
    r.add_argument("--bricked", action="store_true",
                   help="render brick by brick in this process (bounded memory for zarr inputs)")
    r.add_argument("--brick", type=int, default=128, help="with --dask or --bricked: voxels per brick side (default 128)")
    r.add_argument("--mesh-level", type=float, metavar="LEVEL",
                   help="instead: extract the isosurface at LEVEL and draw it shaded (PNG)")
    r.add_argument("--size", help="image size N or WxH in pixels (default 512)")
    r.add_argument("--window", type=float, help="PNG window width (with --level)")
    r.add_argument("--level", type=float, help="PNG window centre (with --window)")
    r.add_argument("--depth", metavar="FILE", help="also write the depth of the extreme (mip, minip) to FILE (.npy, .tif)")
    fig = r.add_argument_group("figure (drawn on the PNG)")
    fig.add_argument("--colorbar", action="store_true", help="projections: the colormap with the window's values")
    fig.add_argument("--scale-bar", action="store_true", help="orthographic: a bar of a round length in world units")
    fig.add_argument("--triad", action="store_true", help="the world axes (x, y, z; R, A, S for medical files)")
    r.add_argument("--background", default="0",
                   help="projections: value where rays miss; dvr, iso: grey, R,G,B in 0..1, or 'none' for "
                        "a transparent PNG (default 0)")
    r.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(r)
    _add_camera_args(r)
    r.set_defaults(func=_cmd_render)

    mv = sub.add_parser("movie", help="a turntable, sweep or keyframe animation as MP4, WebM, GIF or PNGs",
                        description="Render a movie headless: a turntable (default, 72 frames), an elevation or "
                        "slice sweep, a moving clip plane, or keyframes between scene files "
                        "(voxray movie a.json b.json --frames 49 -o anim.mp4). Each frame is rendered once and "
                        "streamed to the encoder; the file takes its name only when complete.")
    mv.add_argument("inputs", nargs="+", metavar="INPUT", help="a volume (or sample:NAME), or scene files (.json)")
    mv.add_argument("-o", "--output", required=True,
                    help="output: .mp4 (H.264), .webm (VP9), .gif (looping), or a folder of PNG frames")
    mv.add_argument("--turntable", type=int, metavar="N", help="N frames turning by --degrees (default 72)")
    mv.add_argument("--degrees", type=float, default=360.0, help="turntable: degrees in all (default 360)")
    mv.add_argument("--axis", default="up", choices=("up", "x", "y", "z"),
                    help="turntable: the camera's up axis (an orbit), or a world axis the volume turns about")
    mv.add_argument("--sweep", choices=("elevation", "z", "y", "x", "time"),
                    help="the camera's elevation, slices along an array axis, or the frames of a 4D series")
    mv.add_argument("--range", dest="sweep_range", metavar="FROM,TO",
                    help="sweep: elevations in degrees (default -90,90) or slice indices (default all)")
    mv.add_argument("--clip", choices=("x", "y", "z"), help="a clip plane moving through the volume along a world axis")
    mv.add_argument("--frames", type=int, help="frames of a sweep, clip or keyframe movie")
    mv.add_argument("--fps", type=float, default=24.0, help="frames per second (default 24)")
    mv.add_argument("--quality", type=int, default=8, help="video quality 0-10, 10 best (default 8)")
    mv.add_argument("--size", help="frame size N or WxH in pixels (default: the scene's, or 512)")
    mv.add_argument("--dask", metavar="SPEC", help="render the frames on Dask: local, local:N or tcp://HOST:PORT")
    mv.add_argument("--mode", default="mip", choices=MODES + COLOR_MODES, help="what each ray computes (default mip)")
    mv.add_argument("--tf", metavar="FILE.json", help="dvr: transfer function file")
    mv.add_argument("--preset", choices=PRESETS, help="dvr: a built-in transfer function")
    _add_render_options(mv)
    mv.add_argument("--colormap", choices=COLORMAPS, help="projections and slices: colormap (default grey)")
    mv.add_argument("--window", type=float, help="window width (with --level; default: the first frame's range)")
    mv.add_argument("--level", type=float, help="window centre (with --window)")
    mv.add_argument("--background", default="0", help="as for render (default 0)")
    mv.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(mv)
    _add_camera_args(mv)
    mv.set_defaults(func=_cmd_movie)

    i = sub.add_parser("info", help="describe a volume", description="Print shape, type, geometry and values of a volume.")
    i.add_argument("input", help="volume file or sample:NAME")
    i.add_argument("--labels", action="store_true", help="a label map: per-label voxels, volume and centroid")
    i.add_argument("--lut", metavar="FILE", help="with --labels: colour table for the names")
    _add_input_args(i)
    i.set_defaults(func=_cmd_info)

    m = sub.add_parser("mesh", help="extract an isosurface mesh (marching cubes)",
                       description="Extract the surface where the volume crosses LEVEL, in world coordinates, "
                       "write it as binary STL, binary PLY with normals, or OBJ, and print its statistics.")
    m.add_argument("input", help="volume file, folder or sample:NAME")
    m.add_argument("-o", "--output", required=True, help="output mesh: .stl, .ply, .obj")
    m.add_argument("--iso-level", type=float, help="iso level (default: the middle of the value range)")
    m.add_argument("--level", type=float, help=argparse.SUPPRESS)  # the old name of --iso-level
    m.add_argument("--threads", type=int, help="worker threads (default $VOXRAY_THREADS or all cores)")
    m.add_argument("--labels", action="store_true",
                   help="a label map: one watertight surface per label (neighbours share their boundary vertices); "
                        "-o FILE.ply holds them all with a label per face, -o FOLDER one file each")
    m.add_argument("--only", metavar="A,B,...", help="with --labels: these labels only")
    m.add_argument("--lut", metavar="FILE", help="with --labels: colour table (ITK-SNAP, FreeSurfer LUT, NiiVue JSON) "
                                                "for the names")
    m.add_argument("--cap", action="store_true",
                   help="close the surface where the object meets the volume's box (flat caps on its faces)")
    m.add_argument("--max-triangles", type=int, default=1 << 28,
                   help="refuse a mesh with more triangles (default 2^28)")
    m.add_argument("--dask", metavar="SPEC", help="mesh brick by brick on Dask: local, local:N or tcp://HOST:PORT")
    m.add_argument("--bricked", action="store_true", help="mesh brick by brick in this process")
    m.add_argument("--brick", type=int, default=128, help="with --dask or --bricked: voxels per brick side")
    m.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(m)
    m.set_defaults(func=_cmd_mesh)

    sl = sub.add_parser("slice", help="cut a slice (axis-aligned or oblique, thin or a thick slab)",
                        description="Sample the volume on a plane: --axis z|y|x with --index or --position "
                        "(array layout), or --point and --normal (world x,y,z). PNG gets 8 bits; .npy and .tif "
                        "keep float32 values.")
    sl.add_argument("input", help="volume file, folder or sample:NAME")
    sl.add_argument("-o", "--output", required=True, help="output image: .png, .npy, .tif")
    sl.add_argument("--axis", help="z, y or x (array axes)")
    sl.add_argument("--index", type=int, help="voxel index along --axis")
    sl.add_argument("--position", type=float, help="world distance from the origin along --axis")
    sl.add_argument("--point", metavar="X,Y,Z", help="oblique: a world point on the plane (the image centre)")
    sl.add_argument("--normal", metavar="A,B,C", help="oblique: the plane's normal (viewing direction)")
    sl.add_argument("--up", metavar="A,B,C", help="oblique: world direction shown upward")
    sl.add_argument("--pixel-size", type=float, help="oblique: world size of a pixel (default: smallest spacing)")
    sl.add_argument("--size", help="oblique: N or WxH pixels (default: covers the volume)")
    sl.add_argument("--interpolation", default="trilinear", choices=("nearest", "trilinear"))
    sl.add_argument("--thickness", type=float, help="thick slab of this world thickness")
    sl.add_argument("--slab", default="max", choices=("max", "min", "mean"), help="slab reduction (default max)")
    sl.add_argument("--window", type=float, help="PNG window width (with --level)")
    sl.add_argument("--level", type=float, help="PNG window centre (with --window)")
    sl.add_argument("--colormap", choices=COLORMAPS, help="PNG colormap (default grey)")
    sl.add_argument("--threads", type=int, help="worker threads (default $VOXRAY_THREADS or all cores)")
    sl.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(sl)
    sl.set_defaults(func=_cmd_slice)

    ct = sub.add_parser("contour", help="contour lines on a slice, as SVG or GeoJSON",
                        description="Trace contour lines (marching squares, asymptotic decider) on a slice and "
                        "write them as SVG over the slice image, or GeoJSON in world coordinates.")
    ct.add_argument("input", help="volume file, folder or sample:NAME")
    ct.add_argument("-o", "--output", required=True, help="output: .svg, .geojson")
    ct.add_argument("--levels", required=True, help="comma-separated levels")
    ct.add_argument("--axis", help="z, y or x (array axes)")
    ct.add_argument("--index", type=int, help="voxel index along --axis")
    ct.add_argument("--position", type=float, help="world distance from the origin along --axis")
    ct.add_argument("--point", metavar="X,Y,Z", help="oblique: a world point on the plane")
    ct.add_argument("--normal", metavar="A,B,C", help="oblique: the plane's normal")
    ct.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(ct)
    ct.set_defaults(func=_cmd_contour)

    c = sub.add_parser("convert", help="convert a volume to another format",
                       description="Read any supported input and write .nii, .nii.gz, .nrrd, .zarr (OME-Zarr), "
                       ".raw (with a .raw.json sidecar) or .npy, keeping values and geometry.")
    c.add_argument("input", help="volume file, folder or sample:NAME")
    c.add_argument("output", help="output file; the type follows the suffix")
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_args(c)
    c.set_defaults(func=_cmd_convert)

    v = sub.add_parser("view", help="interactive viewer in the browser",
                       description="Serve an interactive viewer on this machine; rendering runs in voxray's core. "
                       "The printed URL holds a per-run token; requests without it are refused.")
    v.add_argument("input", nargs="?", help="volume file or sample:NAME (default sample:shepp-logan)")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; still token-protected)")
    v.add_argument("--port", type=int, default=0, help="port (default: any free one)")
    v.add_argument("--root", help="folder the page may open files from (default: the input's folder)")
    v.add_argument("--no-browser", action="store_true", help="do not open a browser")
    v.add_argument("--threads", type=int, help="worker threads per frame")
    v.add_argument("--idle-timeout", type=float, default=20.0,
                   help="seconds before a connection that sends nothing is closed (default 20)")
    v.set_defaults(func=_cmd_view)

    d = sub.add_parser("demo", help="render every built-in sample in every mode, with meshes, slices, contours",
                       description="Render the built-in phantoms in every mode from two views, extract and draw "
                       "an isosurface, cut a slice and trace its contours, into a folder.")
    d.add_argument("input", nargs="?", help="a real volume to render too (default: ../shared/data/engine.nii.gz "
                                           "when it is there)")
    d.add_argument("-o", "--output", default="voxray-demo", help="folder to write into (default ./voxray-demo)")
    d.add_argument("--size", default="256", help="image size (default 256)")
    d.add_argument("--threads", type=int, help="worker threads")
    d.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    d.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``voxray`` command line; returns the exit status.

    Examples
    --------
    >>> from voxray.cli import main
    >>> main(["info", "sample:ball"])  # doctest: +ELLIPSIS
    input:       sample:ball
    ...
    0
    """
    import warnings

    parser = _parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        # One line per warning of voxray's own (old names), nothing of the libraries' (their
        # notes about a damaged file would come before the one error line that says it).
        formatted = warnings.formatwarning
        if not args.debug:
            import logging

            # nibabel and pydicom report what they fix in a file through their loggers.
            for name in ("nibabel", "pydicom", "tifffile", "zarr", "numcodecs"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
            warnings.simplefilter("ignore")
            warnings.filterwarnings("default", category=DeprecationWarning, module=r"(voxray(\.|$)|__main__)")
            warnings.formatwarning = lambda message, *_a, **_k: f"voxray: warning: {message}\n"
        try:
            return _run(args)
        finally:
            warnings.formatwarning = formatted


def _run(args) -> int:
    try:
        return args.func(args)
    except BrokenPipeError:  # `voxray info ... | head`
        return 0
    except KeyboardInterrupt:
        sys.stderr.write("voxray: error: interrupted\n")
        return 130
    except Exception as e:  # one line for the user; the traceback only with --debug
        if args.debug:
            raise
        from voxray._errors import VoxrayError

        code = 2 if isinstance(e, (VoxrayError, ValueError, _UsageError, OSError)) else 1
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        sys.stderr.write(f"voxray: error: {msg}\n")
        return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
