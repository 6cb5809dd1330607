"""``voxray demo`` and ``voxray view``."""

from __future__ import annotations

import time
from pathlib import Path

from ._args import _UsageError, _size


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
