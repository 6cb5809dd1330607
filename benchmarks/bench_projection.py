"""voxray against VTK's CPU ray caster on the engine CT: MIP and X-ray at 512 x 512.

Both renderers get the same volume (engine.nii.gz, 256 x 256 x 128 uint8), the same
orthographic view (azimuth 30, elevation 20, voxray's framing copied onto VTK's camera), the
same image size, trilinear interpolation and the same sample distance (0.5 voxel). Times are
medians of repeated renders in this one process. Quality is PSNR against a float64 reference
computed here with scipy.ndimage.map_coordinates at a ten times finer step on a 128 x 128 subset
of the pixels (every fourth row and column).

Run: python benchmarks/bench_projection.py [--runs 5] [--data ../shared/data] [--out BENCHMARKS.md]
(`--runs N` repeats the timings N times and reports medians over the runs, with the range of the
ratios: the machine's speed drifts over minutes, so one run can catch voxray slow and VTK quick,
or the other way round.)
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from common import (DEFAULT_DATA, DEFAULT_OUT, machine_line, over_runs, psnr, runs_of_rounds,  # noqa: E402
                    vtk_image_data, vtk_pixels, vtk_window, write_section)
from voxray import Camera  # noqa: E402

SIZE = 512
STEP = 0.5
REPEAT = 9
SUB = 4  # reference on every SUB-th pixel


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


# -- VTK -----------------------------------------------------------------------------------------

def vtk_mip(vol, camera: dict, threads: int):
    """VTK's fixed-point ray caster in MIP blend, through voxray's camera: a render function and
    the window."""
    import vtk

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(vtk_image_data(vol))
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
    win, ren = vtk_window(actor, vol, camera, SIZE)
    win.Render()

    def render():
        ren.GetActiveCamera().Modified()  # force a new frame
        win.Render()

    return render, win


def vtk_grey(win):
    """The window's red channel in 0..255 (the MIP is grey), row 0 at the top."""
    return vtk_pixels(win, SIZE)[..., 0] * 255.0


# -- main ----------------------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--runs", type=int, default=1,
                    help="whole timings to take the median over (the machine's speed drifts over minutes)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        sys.exit("bench: --runs must be at least 1")
    path = Path(args.data) / "engine.nii.gz"
    if not path.exists():
        sys.exit(f"bench: {path} is absent")
    vol = voxray.load(path)
    cam = Camera(azimuth=30, elevation=20)
    contenders = {}
    for mode in ("mip", "xray"):
        for threads in (1, 2):
            contenders[("voxray", mode, threads)] = (
                lambda mode=mode, threads=threads: voxray.render(vol, mode, camera=cam, size=SIZE, step=STEP,
                                                                 threads=threads)
            )
    img = voxray.render(vol, "mip", camera=cam, size=SIZE, step=STEP)
    windows = {}
    for threads in (1, 2):
        contenders[("vtk", "mip", threads)], windows[threads] = vtk_mip(vol, img.camera, threads)
    # Per run, every contender's median over interleaved rounds; the table gives the medians over
    # the runs, of the times and of each run's ratios (with their range when there are several).
    per_run = runs_of_rounds(contenders, REPEAT, args.runs)
    med = {k: statistics.median(r[k] for r in per_run) for k in contenders}

    def ratio(threads):
        return over_runs(r[("vtk", "mip", threads)] / r[("voxray", "mip", threads)] for r in per_run)

    def scaling(mode):
        return over_runs(r[("voxray", mode, 1)] / r[("voxray", mode, 2)] for r in per_run)

    several = args.runs > 1
    spread = (lambda lo, hi: f" ({lo:.2f}-{hi:.2f})") if several else (lambda lo, hi: "")
    quality = {}
    for mode in ("mip", "xray"):
        img = voxray.render(vol, mode, camera=cam, size=SIZE, step=STEP)
        ref, (ri, ci) = reference(vol, img, mode, STEP / 10)
        peak = float(ref.max())
        quality[(mode, "voxray")] = psnr(img.values[np.ix_(ri, ci)], ref, peak)
        if mode == "mip":
            windows[1].Render()
            quality[(mode, "vtk")] = psnr(vtk_grey(windows[1])[np.ix_(ri, ci)], ref, peak)
    lines = [
        "## Projections",
        "",
        f"Produced by `python benchmarks/bench_projection.py{f' --runs {args.runs}' if several else ''}` "
        "(see its docstring for the setup).",
        "",
        machine_line(),
        "",
        f"`engine.nii.gz` (256 x 256 x 128 uint8), {SIZE} x {SIZE} pixels, orthographic, azimuth 30, elevation 20, "
        f"trilinear, sample distance {STEP} voxel. Median of {REPEAT} rounds, each rendering every contender once in "
        "an order shuffled each round"
        + (f", in each of {args.runs} runs; times and ratios are the medians over the runs, the ratios' lowest and "
           "highest run in parentheses" if several else "") + ".",
        "",
        "| mode | threads | voxray (ms) | VTK FixedPoint (ms) | VTK / voxray |",
        "| --- | --- | --- | --- | --- |",
    ]
    for mode in ("mip", "xray"):
        for threads in (1, 2):
            t = med[("voxray", mode, threads)]
            if mode == "mip":
                r, lo, hi = ratio(threads)
                vts, rs = f"{med[('vtk', mode, threads)] * 1e3:.1f}", f"{r:.2f}x{spread(lo, hi)}"
            else:
                vts, rs = "n/a (no line-integral blend in the fixed-point mapper)", "n/a"
            lines.append(f"| {mode} | {threads} | {t * 1e3:.1f} | {vts} | {rs} |")
    ratio2 = ratio(2)[0]
    lines += [
        "",
        f"Target (issue: core engine): MIP at least 3x faster than VTK with equal settings; measured "
        f"{ratio2:.2f}x with 2 threads, {'met' if ratio2 >= 3 else 'not met yet'}.",
        "",
        "Thread scaling (1 -> 2 threads): "
        + ", ".join(f"{m} {scaling(m)[0]:.2f}x{spread(*scaling(m)[1:])}" for m in ("mip", "xray")),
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
