"""Argument types and what several commands share: the input, camera and render options, label
tables, progress, closing a Dask cluster."""

from __future__ import annotations

import argparse
import sys
import time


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
    g.add_argument("--frame", type=int, help="4D NIfTI or OME-Zarr series: the 3D frame to read (0-based)")
    g.add_argument("--channel", type=int, help="an image with channels (OME-Zarr c, OME-TIFF, multi-component NRRD "
                   "or MetaImage, RGB(A) NIfTI; a 4D NIfTI's fourth axis): the channel to read (0-based)")
    g.add_argument("--channel-axis", choices=("c", "t"), default="c",
                   help="the axis that holds channels: c, the image's own (default), or t, the fourth axis of a "
                        "4D NIfTI or the t axis of an OME-Zarr image, whose volumes are then channels, not frames")
    g.add_argument("--shape", metavar="Z,Y,X", help="raw input: voxels per axis (Y,X per file for a glob)")
    g.add_argument("--dtype", help="raw input: numpy type, e.g. uint8, int16, uint16, float32")
    g.add_argument("--endian", default="little", choices=("little", "big"), help="raw input byte order")
    g.add_argument("--spacing", metavar="Z,Y,X", help="voxel spacing (raw input, or to override a file's)")
    g.add_argument("--offset", type=int, default=0, help="raw input: bytes to skip at the start of each file")


def _channel_and_frame(args) -> tuple:
    """``(channel, frame)`` for :func:`voxray.load`: with ``--channel-axis t`` a channel is an
    entry of the series' fourth axis (NIfTI reads it as ``channel``, OME-Zarr as ``frame``)."""
    channel, frame = getattr(args, "channel", None), args.frame
    if getattr(args, "channel_axis", "c") != "t":
        return channel, frame
    from voxray.io import format_of

    kind = format_of(args.input)
    if kind not in ("nifti", "zarr"):
        raise _UsageError(f"--channel-axis t: {args.input} is {kind}; only 4D NIfTI and OME-Zarr series have a "
                          "fourth axis")
    if frame is not None:
        raise _UsageError("--channel-axis t reads the fourth axis as channels: give --channel, not --frame")
    return (channel, None) if kind == "nifti" else (None, channel)


def _load(args):
    import voxray

    shape = tuple(int(v) for v in _floats(args.shape, len(args.shape.split(",")), "--shape")) if args.shape else None
    channel, frame = _channel_and_frame(args)
    return voxray.load(
        args.input,
        max_voxels=args.max_voxels,
        series=args.series,
        level=args.scale_level,
        frame=frame,
        channel=channel,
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
