"""voxray DVR against VTK's vtkFixedPointVolumeRayCastMapper (composite blend) on the engine CT.

Both renderers get the same volume (engine.nii.gz, 256 x 256 x 128 uint8), the same
orthographic view (azimuth 30, elevation 20, voxray's framing copied onto VTK's camera),
512 x 512 pixels, trilinear interpolation, the same sample distance (0.5 voxel, VTK's automatic
adjustment off), the same transfer function (colour and opacity points; opacity per unit
length, VTK's ScalarOpacityUnitDistance = 1 voxel = voxray's reference step) and the same
Blinn-Phong weights under a headlight. Two transfer functions: a mostly opaque CT-like one
and a faint one (largest opacity 0.02, where early termination cannot help).

Quality is PSNR of the RGB (premultiplied, over black) against a float64 reference computed
here in numpy (scipy.ndimage.map_coordinates sampling, exact piecewise-linear transfer
function, no early termination) at one eighth of the step, on every fourth row and column.

Also: what each acceleration (early termination, empty-space skipping) gives on engine, bonsai
and heptane, and how long rebuilding the skipping structure takes after a transfer function
change.

Run: python benchmarks/bench_dvr.py [--runs 5] [--data ../shared/data] [--out BENCHMARKS.md]
(`--runs N` repeats the timings N times and reports medians over the runs: the machine's speed
drifts over minutes, so one run can catch voxray slow and VTK quick, or the other way round.)
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from voxray import Camera, TransferFunction  # noqa: E402

from common import (DEFAULT_DATA, DEFAULT_OUT, machine_line, over_runs, psnr, rounds,  # noqa: E402
                    runs_of_rounds, vtk_image_data, vtk_pixels, vtk_window, write_section)

SIZE = 512
STEP = 0.5
REPEAT = 5
SUB = 4
LIGHTING = (0.2, 0.7, 0.3, 40.0)

OPAQUE = TransferFunction([(0, 0, 0, 0, 0), (70, 0, 0, 0, 0), (90, 0.8, 0.5, 0.3, 0.3),
                           (160, 0.9, 0.8, 0.7, 0.6), (255, 1, 1, 1, 0.9)])
FAINT = TransferFunction([(p[0], *p[1:4], p[4] * 0.02 / 0.9) for p in OPAQUE.points])


# -- reference -----------------------------------------------------------------------------------

def reference(vol, camera: dict, tf: TransferFunction, shade: bool, step: float, batch: int = 32):
    """float64 DVR of the rays through every SUB-th pixel (axis-aligned volumes)."""
    from scipy.ndimage import map_coordinates

    data = vol.data.astype(np.float64)
    spacing = np.asarray(vol.spacing_xyz, np.float64)
    idx = np.arange(SUB // 2, SIZE, SUB)
    u = (idx + 0.5 - SIZE / 2) * camera["pixel"]
    v = (SIZE / 2 - idx - 0.5) * camera["pixel"]
    right, up, fwd, eye = (np.asarray(camera[k], np.float64) for k in ("right", "up", "forward", "eye"))
    o = eye + u[None, :, None] * right + v[:, None, None] * up  # rows x cols
    o = o.reshape(-1, 3)
    oi = (o - vol.origin) / spacing  # index space (x, y, z)
    di = fwd / spacing
    hi = np.asarray(vol.dims, np.float64) - 0.5
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-0.5 - oi) / di, (hi - oi) / di
    tin = np.nanmax(np.minimum(t1, t2), axis=1).clip(min=0)
    tout = np.nanmin(np.maximum(t1, t2), axis=1)
    pts = np.array([p[0] for p in tf.points])
    chans = [np.array([p[c] for p in tf.points]) for c in range(1, 5)]
    n = len(o)
    rgb = np.zeros((n, 3))
    trans = np.ones(n)
    view = -fwd
    k0 = np.floor(tin / step - 0.5).astype(int).clip(min=0)
    k_end = int(np.ceil((tout.max()) / step))
    live_rays = np.nonzero(tout > tin)[0]
    for k in range(int(k0[live_rays].min()), k_end, batch):
        t = (np.arange(k, k + batch)[:, None] + 0.5) * step  # batch x rays
        t = np.broadcast_to(t, (batch, n))
        inside = (t >= tin) & (t < tout)
        if not inside.any():
            continue
        r_idx = np.nonzero(inside.any(axis=0))[0]
        tt = t[:, r_idx]
        p = oi[r_idx][None] + tt[..., None] * di  # batch x m x 3 (x, y, z)
        flat = p.reshape(-1, 3)

        def sample(q):
            return map_coordinates(data, [q[:, 2], q[:, 1], q[:, 0]], order=1, mode="nearest")

        val = sample(flat)
        a = np.interp(val, pts, chans[3])
        c = np.stack([np.interp(val, pts, chans[i]) for i in range(3)], -1)
        if shade:
            g = np.zeros_like(flat)
            for ax in range(3):
                lo, hi_ = flat.copy(), flat.copy()
                lo[:, ax] -= 0.5
                hi_[:, ax] += 0.5
                g[:, ax] = (sample(hi_) - sample(lo)) / spacing[ax]
            norm = np.linalg.norm(g, axis=1)
            nrm = np.where(norm[:, None] > 0, -g / np.where(norm > 0, norm, 1)[:, None], 0)
            ndl = np.abs(nrm @ view)
            amb, diff, spec, shin = LIGHTING
            c = np.minimum(c * (amb + diff * ndl)[:, None] + (spec * ndl**shin)[:, None], 1.0)
        m = len(r_idx)
        a = a.reshape(batch, m) * inside[:, r_idx]
        a = 1 - (1 - a) ** (step / min(vol.spacing))
        c = c.reshape(batch, m, 3)
        tr = trans[r_idx]
        for b in range(batch):
            rgb[r_idx] += (tr * a[b])[:, None] * c[b]
            tr = tr * (1 - a[b])
        trans[r_idx] = tr
    return rgb.reshape(idx.size, idx.size, 3)


# -- VTK -----------------------------------------------------------------------------------------

def vtk_dvr(vol, camera: dict, tf: TransferFunction, shade: bool, threads: int):
    import vtk

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(vtk_image_data(vol))
    mapper.SetBlendModeToComposite()
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetLockSampleDistanceToInputSpacing(0)
    mapper.SetSampleDistance(STEP)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetNumberOfThreads(threads)
    prop = vtk.vtkVolumeProperty()
    prop.SetInterpolationTypeToLinear()
    ctf, otf = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
    for value, r, g, b, a in tf.points:
        ctf.AddRGBPoint(value, r, g, b)
        otf.AddPoint(value, a)
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    prop.SetScalarOpacityUnitDistance(min(vol.spacing))
    if shade:
        prop.ShadeOn()
        amb, diff, spec, shin = LIGHTING
        prop.SetAmbient(amb)
        prop.SetDiffuse(diff)
        prop.SetSpecular(spec)
        prop.SetSpecularPower(shin)
    actor = vtk.vtkVolume()
    actor.SetMapper(mapper)
    actor.SetProperty(prop)
    win, ren = vtk_window(actor, vol, camera, SIZE)

    def render():
        ren.GetActiveCamera().Modified()  # force a new frame
        win.Render()

    return render, win


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--runs", type=int, default=1,
                    help="whole timings to take the median over (the machine's speed drifts over minutes)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        sys.exit("bench: --runs must be at least 1")
    data = Path(args.data)
    if not (data / "engine.nii.gz").exists():
        sys.exit(f"bench: {data / 'engine.nii.gz'} is absent")
    vol = voxray.load(data / "engine.nii.gz")
    cam = Camera(azimuth=30, elevation=20)
    camera = voxray.render(vol, "mip", camera=cam, size=SIZE).camera
    tfs = {"opaque": OPAQUE, "faint": FAINT}
    cases = [(name, shade) for name in tfs for shade in (False, True)]

    def ours(tf, shade, threads=2):
        return lambda: voxray.render(vol, "dvr", camera=cam, size=SIZE, step=STEP, transfer_function=tf,
                                     shade=shade, lighting=LIGHTING, threads=threads)

    contenders, windows = {}, {}
    for name, shade in cases:
        contenders[("voxray", name, shade)] = ours(tfs[name], shade)
        fn, win = vtk_dvr(vol, camera, tfs[name], shade, threads=2)
        contenders[("vtk", name, shade)] = fn
        windows[(name, shade)] = win
    contenders[("voxray1", "opaque", True)] = ours(OPAQUE, True, threads=1)
    # Per run, every contender's median; the table gives the medians over the runs, of the times
    # and of each run's ratios (with their range when there are several runs).
    per_run = runs_of_rounds(contenders, REPEAT, args.runs)
    med = {k: statistics.median(r[k] for r in per_run) for k in contenders}

    def ratio(name, shade):
        return over_runs(r[("vtk", name, shade)] / r[("voxray", name, shade)] for r in per_run)

    sub = np.ix_(np.arange(SUB // 2, SIZE, SUB), np.arange(SUB // 2, SIZE, SUB))
    quality = {}
    for name, shade in cases:
        ref = reference(vol, camera, tfs[name], shade, STEP / 8)
        img = ours(tfs[name], shade)().values[..., :3][sub]
        windows[(name, shade)].Render()
        theirs = vtk_pixels(windows[(name, shade)], SIZE)[sub]
        quality[(name, shade)] = (psnr(img, ref), psnr(theirs, ref))

    lines = [
        "## Direct volume rendering",
        "",
        f"Produced by `python benchmarks/bench_dvr.py{f' --runs {args.runs}' if args.runs > 1 else ''}` "
        "(see its docstring for the setup).",
        "",
        machine_line(),
        "",
        f"`engine.nii.gz`, {SIZE} x {SIZE}, orthographic, azimuth 30, elevation 20, trilinear, sample distance "
        f"{STEP} voxel, 2 threads each, early termination at 0.99 (voxray; VTK's own), Blinn-Phong "
        f"{LIGHTING} under a headlight when shaded. Median of {REPEAT} interleaved rounds (order shuffled each round)"
        + (f" in each of {args.runs} runs; times and ratios are the medians over the runs, the ratios' lowest and "
           "highest run in parentheses" if args.runs > 1 else "") + ". PSNR (dB) of RGB "
        f"against the float64 reference at step {STEP / 8}.",
        "",
        "| transfer function | shading | voxray (ms) | VTK FixedPoint (ms) | VTK / voxray | PSNR voxray | PSNR VTK |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, shade in cases:
        t, vt = med[("voxray", name, shade)], med[("vtk", name, shade)]
        q = quality[(name, shade)]
        r, lo, hi = ratio(name, shade)
        spread = f" ({lo:.2f}-{hi:.2f})" if args.runs > 1 else ""
        lines.append(f"| {name} | {'on' if shade else 'off'} | {t * 1e3:.0f} | {vt * 1e3:.0f} | {r:.2f}x{spread} | "
                     f"{q[0]:.1f} | {q[1]:.1f} |")
    r_opaque = min(ratio("opaque", s)[0] for s in (False, True))
    r_faint = min(ratio("faint", s)[0] for s in (False, True))
    lines += [
        "",
        f"Targets (issue: DVR): at least 4x faster than VTK with the opaque function (measured {r_opaque:.2f}x, "
        f"{'met' if r_opaque >= 4 else 'not met yet'}), at least 3x with the faint one (measured {r_faint:.2f}x, "
        f"{'met' if r_faint >= 3 else 'not met yet'}), at equal or better PSNR.",
        "",
        f"Thread scaling, opaque shaded, 1 -> 2 threads: "
        f"{med[('voxray1', 'opaque', True)] / med[('voxray', 'opaque', True)]:.2f}x.",
        "",
        "### What each acceleration gives",
        "",
        "Opaque transfer function, shaded, 2 threads; times in ms, speed-up over both off.",
        "",
        "| volume | both | skipping only | early termination only | neither |",
        "| --- | --- | --- | --- | --- |",
    ]
    for fname in ("engine.nii.gz", "bonsai.nii.gz", "heptane.nii.gz"):
        if not (data / fname).exists():
            continue
        v = voxray.load(data / fname)
        c = Camera(azimuth=30, elevation=20)

        def run(skipping, early, v=v, c=c):
            return lambda: voxray.render(v, "dvr", camera=c, size=SIZE, step=STEP, transfer_function=OPAQUE,
                                         shade=True, skipping=skipping, early_stop=0.99 if early else 1.0,
                                         threads=2)

        t = rounds({"both": run(True, True), "skip": run(True, False), "early": run(False, True),
                    "none": run(False, False)}, 3)
        cell = lambda k: f"{t[k] * 1e3:.0f} ({t['none'] / t[k]:.1f}x)"  # noqa: E731
        lines.append(f"| {fname} | {cell('both')} | {cell('skip')} | {cell('early')} | {cell('none')} |")
    rebuild = voxray._core._time_transfer_function(OPAQUE._core_look()["points"], 21)
    lines += [
        "",
        "Without skipping, a ray takes every sample of the empty space in front of the material, which "
        "early termination cannot shorten: on bonsai and heptane, whose material fills little of the box, "
        "that is most of the time, so early termination alone gives little there (within the noise of "
        "these single sets of rounds). Once skipping has removed the empty space, it gives the ratio of "
        "'skipping only' to 'both'.",
        "",
        f"Rebuilding after a transfer function change (the compact interpolated tables a render reads and "
        f"the range-maximum tables the skipping reads; every path reads tables of this one kind): "
        f"{rebuild * 1e3:.2f} ms (median of 21). Each render then flags the bricks "
        "the function leaves visible, in parallel, inside its own time. The per-volume min/max bricks (and, "
        "for a uint8 volume's DVR, its padded copy) do not depend on the transfer function: a volume builds "
        "them on its first render and keeps them (`Volume.modified()` drops them).",
    ]
    text = "\n".join(lines) + "\n"
    write_section(Path(args.out), "bench_dvr", text)
    print(text)


if __name__ == "__main__":
    main()
