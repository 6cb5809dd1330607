"""``voxray render`` and ``voxray movie``: one image, a scene, a bricked or Dask render, a movie."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._args import _UsageError, _camera, _close_dask, _floats, _label_look, _load, _number, _progress_bar, _render_options, _size, _threads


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
    if args.channels:
        return _render_channels(args, cam, out)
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
    if args.labels or args.overlay:
        return _render_layered(args, vol, cam, out, t0)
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


def _render_channels(args, cam, out: Path) -> int:
    """``--channels``: every asked channel of the input as a layer in its channel colour."""
    from voxray.io.load import channel_count
    from voxray.layers import CHANNEL_COLORS, Layer

    if args.mode != "dvr":
        raise _UsageError("--channels draws the channels as layers in dvr: add --mode dvr")
    if args.channel is not None or args.labels or args.overlay:
        raise _UsageError("--channels goes alone: drop --channel, --labels and --overlay")
    t0 = time.perf_counter()
    n = channel_count(args.input, channel_axis=args.channel_axis)
    if args.channels == "all":
        picked = list(range(n))
    else:
        try:
            picked = [int(c) for c in args.channels.split(",")]
        except ValueError:
            raise _UsageError(f"--channels takes C,C,... or all, got {args.channels!r}") from None
    bad = [c for c in picked if not 0 <= c < n]
    if bad or not picked:
        raise _UsageError(f"--channels: {args.input} has channels 0 to {n - 1}, got {args.channels}")
    colours = list(CHANNEL_COLORS)
    layers = []
    for i, c in enumerate(picked):
        args.channel = c if n > 1 else None
        layers.append(Layer(_load(args), colormap=colours[i % len(colours)]))
    blend = "additive" if args.blend == "over" else args.blend
    if blend == "color":
        from voxray.layers import color_layers

        if len(layers) not in (3, 4):
            raise _UsageError(f"--blend color: a colour volume has 3 channels (red, green, blue) or 4 (and "
                              f"opacity); {len(layers)} given")
        layers = color_layers([ly.volume for ly in layers])
    kw = _mode_options(args, True)
    keep = {k: kw[k] for k in ("step", "jitter", "threads", "clip_planes", "crop", "early_stop", "background")
            if k in kw}
    img = _layers_image(args, layers, cam, blend, keep)
    dt = time.perf_counter() - t0
    img.save(out)
    if not args.quiet:
        h, w = img.shape
        print(f"wrote {out} ({w}x{h}, {len(layers)} channels, {blend}, {dt * 1000:.0f} ms)")
    return 0


def _render_layered(args, vol, cam, out: Path, t0: float) -> int:
    """The input with ``--labels`` and ``--overlay`` layers, in one ray pass."""
    import voxray
    from voxray.layers import Layer

    if args.mode != "dvr":
        raise _UsageError("--labels and --overlay draw layers in dvr: add --mode dvr")
    kw = _mode_options(args, True)
    tf = kw.get("transfer_function")
    if tf is None or tf == "auto":
        from voxray.transfer import auto_transfer_function

        tf = auto_transfer_function(vol)
    layers = [Layer(vol, transfer_function=tf)]
    if args.labels:
        from voxray.labels import read_label_table

        labels = voxray.load(args.labels)
        layers.append(Layer(labels, labels=read_label_table(args.label_table) if args.label_table not in (None, "default")
                            else "default"))
    if args.overlay:
        threshold = None
        if args.overlay_threshold:
            n = args.overlay_threshold.count(",") + 1
            if n > 2:
                raise _UsageError(f"--overlay-threshold takes T or LO,HI, got {args.overlay_threshold!r}")
            t = _floats(args.overlay_threshold, n, "--overlay-threshold")
            threshold = t[0] if n == 1 else t
        window = _floats(args.overlay_window, 2, "--overlay-window") if args.overlay_window else None
        layers.append(Layer(voxray.load(args.overlay), colormap=args.overlay_colormap, threshold=threshold,
                            window=window, opacity=args.overlay_opacity))
    keep = {k: kw[k] for k in ("step", "jitter", "threads", "clip_planes", "crop", "early_stop", "background")
            if k in kw}
    img = _layers_image(args, layers, cam, args.blend, keep)
    dt = time.perf_counter() - t0
    img.save(out)
    if not args.quiet:
        h, w = img.shape
        print(f"wrote {out} ({w}x{h}, {len(layers)} layers, {args.blend}, {dt * 1000:.0f} ms)")
    return 0


def _layers_image(args, layers, cam, blend: str, keep: dict):
    """The layered render, brick by brick with ``--bricked`` or ``--dask``."""
    from voxray.layers import render_layers

    if not (args.dask or args.bricked):
        return render_layers(layers, cam, blend=blend, size=_size(args.size), **keep)
    from voxray import distributed

    if args.box:
        raise _UsageError("--box is not available with --dask or --bricked")
    client = distributed.parse_dask(args.dask) if args.dask else None
    bar = _progress_bar("bricks") if not args.quiet and sys.stderr.isatty() else None
    try:
        return distributed.render_layers(layers, cam, blend=blend, size=_size(args.size), client=client,
                                         brick=args.brick, progress=bar, **keep)
    finally:
        if bar is not None:
            bar.close()
        _close_dask(client, args.dask)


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
