"""voxray against VTK's CPU ray caster on the engine CT: MIP and X-ray at 512 x 512.

Both renderers get the same volume (engine.nii.gz, 256 x 256 x 128 uint8), the same
orthographic view (azimuth 30, elevation 20, voxray's framing copied onto VTK's camera), the
same image size, trilinear interpolation and the same sample distance (0.5 voxel). Times are
medians of repeated renders in this one process. Quality is PSNR against a float64 reference
computed here with scipy.ndimage.map_coordinates at a ten times finer step on a 128 x 128 subset
of the pixels (every fourth row and column).

Run: python benchmarks/bench_projection.py [--data ../shared/data] [--out BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from common import write_section  # noqa: E402
from voxray import Camera

SIZE = 512
STEP = 0.5
REPEAT = 9
SUB = 4  # reference on every SUB-th pixel


def median_time(fn, repeat=REPEAT):
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


# -- reference ---------------------------------------------------------------------------------

def reference(vol, img, mode, step):
    """float64 projection along the rays of ``img`` on a subset of pixels (scipy sampling)."""
    from scipy.ndimage import map_coordinates

    data = vol.data.astype(np.float64)
    rows = np.arange(SUB // 2, SIZE, SUB)
    cols = np.arange(SUB // 2, SIZE, SUB)
    o = np.empty((rows.size, cols.size, 3))
    for a, r in enumerate(rows):
        for b, c in enumerate(cols):
            o[a, b], d = img.ray(r, c)
    o = o.reshape(-1, 3)
    # Into index space (x, y, z), then the slab test against [-0.5, n - 0.5].
    inv = np.linalg.inv(vol.affine[:3, :3])
    oi = (o - vol.origin) @ inv.T
    di = inv @ d
    hi = np.array(vol.dims, dtype=np.float64) - 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-0.5 - oi) / di
        t2 = (hi - oi) / di
    tin = np.max(np.minimum(t1, t2), axis=1).clip(min=0)
    tout = np.min(np.maximum(t1, t2), axis=1)
    hit = tout > tin
    acc = np.zeros(len(o))
    if mode == "mip":
        acc[:] = -np.inf
    k = 0
    while True:
        t = (k + 0.5) * step
        live = hit & (t < tout)
        if not live.any():
            break
        live &= t >= tin
        p = oi[live] + t * di
        v = map_coordinates(data, [p[:, 2], p[:, 1], p[:, 0]], order=1, mode="nearest")
        if mode == "mip":
            acc[live] = np.maximum(acc[live], v)
        else:
            acc[live] += v * step
        k += 1
    # Misses, and grazing rays too short for one fine sample, count as background.
    acc[~hit | ~np.isfinite(acc)] = 0
    return acc.reshape(rows.size, cols.size), (rows, cols)


def psnr(img, ref, peak):
    mse = float(np.mean((np.asarray(img, np.float64) - ref) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(peak * peak / mse)


# -- VTK -----------------------------------------------------------------------------------------

def vtk_setup(vol, cam_info, threads):
    import vtk
    from vtk.util import numpy_support

    vtk.vtkObject.GlobalWarningDisplayOff()
    image = vtk.vtkImageData()
    nx, ny, nz = vol.dims
    image.SetDimensions(nx, ny, nz)
    image.SetSpacing(*vol.spacing_xyz)
    image.SetOrigin(*vol.origin)
    image.GetPointData().SetScalars(
        numpy_support.numpy_to_vtk(vol.data.ravel(), deep=True, array_type=vtk.VTK_UNSIGNED_CHAR)
    )
    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(image)
    mapper.SetBlendModeToMaximumIntensity()
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetLockSampleDistanceToInputSpacing(0)
    mapper.SetSampleDistance(STEP)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetNumberOfThreads(threads)
    prop = vtk.vtkVolumeProperty()
    prop.SetInterpolationTypeToLinear()
    ctf = vtk.vtkColorTransferFunction()
    ctf.AddRGBPoint(0, 0, 0, 0)
    ctf.AddRGBPoint(255, 1, 1, 1)
    otf = vtk.vtkPiecewiseFunction()
    otf.AddPoint(0, 1)
    otf.AddPoint(255, 1)
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    actor = vtk.vtkVolume()
    actor.SetMapper(mapper)
    actor.SetProperty(prop)
    ren = vtk.vtkRenderer()
    ren.AddVolume(actor)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(SIZE, SIZE)
    cam = ren.GetActiveCamera()
    cam.ParallelProjectionOn()
    center = vol.center
    cam.SetFocalPoint(*center)
    cam.SetPosition(*(center - np.asarray(cam_info["forward"]) * 1000))
    cam.SetViewUp(*cam_info["up"])
    cam.SetParallelScale(cam_info["pixel"] * SIZE / 2)
    ren.ResetCameraClippingRange()
    return vtk, win, ren

def vtk_image(vtk, win):
    from vtk.util import numpy_support

    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.Update()
    out = numpy_support.vtk_to_numpy(grab.GetOutput().GetPointData().GetScalars())
    return out.reshape(SIZE, SIZE, -1)[::-1, :, 0].astype(np.float64)


# -- main ----------------------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "BENCHMARKS.md"))
    args = ap.parse_args(argv)
    path = Path(args.data) / "engine.nii.gz"
    if not path.exists():
        sys.exit(f"bench: {path} is absent")
    vol = voxray.load(path)
    cam = Camera(azimuth=30, elevation=20)
    quality = {}
    # Every contender gets one render per round, in turn, so that the machine's noise falls on
    # all of them alike; medians over the rounds.
    contenders = {}
    for mode in ("mip", "xray"):
        for threads in (1, 2):
            contenders[("voxray", mode, threads)] = (
                lambda mode=mode, threads=threads: voxray.render(vol, mode, camera=cam, size=SIZE, step=STEP, threads=threads)
            )
    img = voxray.render(vol, "mip", camera=cam, size=SIZE, step=STEP)
    windows = {}
    for threads in (1, 2):
        vtk, win, ren = vtk_setup(vol, img.camera, threads)
        win.Render()
        windows[threads] = (win, ren)

        def vtk_render(win=win, ren=ren):
            ren.GetActiveCamera().Modified()  # force a new frame
            win.Render()

        contenders[("vtk", "mip", threads)] = vtk_render
    times = {k: [] for k in contenders}
    for fn in contenders.values():
        fn()  # warm-up
    for _ in range(REPEAT):
        for k, fn in contenders.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    for mode in ("mip", "xray"):
        img = voxray.render(vol, mode, camera=cam, size=SIZE, step=STEP)
        ref, (ri, ci) = reference(vol, img, mode, STEP / 10)
        peak = float(ref.max())
        quality[(mode, "voxray")] = psnr(img.values[np.ix_(ri, ci)], ref, peak)
        if mode == "mip":
            quality[(mode, "vtk")] = psnr(vtk_image(vtk, windows[1][0])[np.ix_(ri, ci)], ref, peak)
    rows = [(m, t, med[("voxray", m, t)], med.get(("vtk", m, t))) for m in ("mip", "xray") for t in (1, 2)]
    base = {(m, t): med[("voxray", m, t)] for m in ("mip", "xray") for t in (1, 2)}
    lines = [
        "## Projections",
        "",
        "Produced by `python benchmarks/bench_projection.py` (see its docstring for the setup).",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}; VTK {__import__('vtk').vtkVersion.GetVTKVersion()}.",
        "",
        f"`engine.nii.gz` (256 x 256 x 128 uint8), {SIZE} x {SIZE} pixels, orthographic, azimuth 30, elevation 20, "
        f"trilinear, sample distance {STEP} voxel. Median of {REPEAT} rounds; each round renders every "
        "contender once, in turn.",
        "",
        "| mode | threads | voxray (ms) | VTK FixedPoint (ms) | VTK / voxray |",
        "| --- | --- | --- | --- | --- |",
    ]
    for mode, threads, t, vt in rows:
        ratio = f"{vt / t:.2f}x" if vt else "n/a"
        vts = f"{vt * 1e3:.1f}" if vt else "n/a (no line-integral blend in the fixed-point mapper)"
        lines.append(f"| {mode} | {threads} | {t * 1e3:.1f} | {vts} | {ratio} |")
    ratio2 = med[("vtk", "mip", 2)] / med[("voxray", "mip", 2)]
    lines += [
        "",
        f"Target (issue: core engine): MIP at least 3x faster than VTK with equal settings; measured "
        f"{ratio2:.2f}x with 2 threads, {'met' if ratio2 >= 3 else 'not met yet'}.",
        "",
        "Thread scaling (1 -> 2 threads): "
        + ", ".join(f"{m} {base[(m, 1)] / base[(m, 2)]:.2f}x" for m in ("mip", "xray")),
        "",
        "Image quality, PSNR (dB) against the float64 reference at step "
        f"{STEP / 10} (peak: the reference's maximum; VTK's image is 8-bit):",
        "",
        "| mode | voxray | VTK |",
        "| --- | --- | --- |",
    ]
    for mode in ("mip", "xray"):
        v = quality.get((mode, "vtk"))
        lines.append(f"| {mode} | {quality[(mode, 'voxray')]:.1f} | {f'{v:.1f}' if v else 'n/a'} |")
    text = "\n".join(lines) + "\n"
    write_section(Path(args.out), "bench_projection", text)
    print(text)


if __name__ == "__main__":
    main()
