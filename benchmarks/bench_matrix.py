"""The speed matrix: voxray against VTK's fixed-point ray caster over the volumes people bring,
every view and every mode; the figure that counts is each mode's worst cell.

Volumes: ``engine`` (uint8, 256 x 256 x 128), the DICOM MR head (``mr-head``: uint16,
120 x 512 x 512 slices, spacing 1.5 x 0.41 x 0.41 mm, stored LPS, so its grid is flipped in the
world), ``CT_AVM`` (float32 after the file's scaling, 256 x 242 x 154, anisotropic), ``heptane``
(uint8, 302^3), ``ct-body`` (``voxray.phantoms.ct_body()``: int16 Hounsfield units,
512 x 512 x 400, air around a trunk) and ``specimen`` (``voxray.phantoms.specimen()``: uint16,
1024 x 1024 x 256, a porous cylinder).

Views (azimuth, elevation): oblique (30, 20), front (0, 0), side (90, 0), below (0, -90), and a
turntable of 36 frames (azimuth 0 to 350 by 10, elevation 20) reported per frame.

Modes: MIP, MinIP, X-ray, average, DVR with an opaque and a faint transfer function, shaded
DVR (opaque, Blinn-Phong 0.2/0.7/0.3/40 under a headlight), ray-cast isosurface.

Both renderers get the same volume, 512 x 512 pixels, orthographic, voxray's framing copied
onto VTK's camera (its parallel scale from voxray's pixel size), trilinear interpolation, the
sample distance voxray uses by default (half the smallest spacing; VTK's automatic adjustment
off), 2 threads each, and the same transfer function points (from the quantiles of the
volume: the background below Otsu's threshold transparent, ramps at the quantiles of the
object). VTK FixedPoint renders MIP, MinIP and composite (DVR) blends; X-ray, average and
isosurface cells are voxray's alone (its additive blend runs, but its picture is not the line
integral: correlation 0.6 with it on engine, half the pixels lit; it has no average or
isosurface blend). VTK takes a grid that
is flipped or rotated in the world (the MR head) axis-aligned, with the camera turned into the
grid's frame: both render the same picture.

Timing: per cell, the median over ``--rounds`` rounds, each rendering every contender once in
an order shuffled each round (after one warm-up render each); the turntable is one pass, its
frames alternating between the contenders. Also: voxray alone on ``ct-body`` stored as uint8,
uint16, int16 and float32 (the same picture: values and transfer functions mapped linearly),
1 -> 2 thread scaling at the oblique view, and the bytes of what voxray keeps per volume after
every mode has rendered (skipping blocks, cell bounds, padded copies) against the volume's
own size.

Run: python benchmarks/bench_matrix.py [--rounds 3] [--volumes engine,mr-head,...]
[--no-turntable] [--no-vtk] [--out BENCHMARKS.md]
(about 30 minutes on 2 cores; ``--volumes`` and ``--no-turntable`` for a quicker look, in which
case the section is not written unless ``--out`` is given.)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import voxray  # noqa: E402
from common import DEFAULT_DATA, DEFAULT_OUT, machine_line, rounds, write_section  # noqa: E402
from voxray import Camera, TransferFunction, phantoms  # noqa: E402

SIZE = 512
THREADS = 2
LIGHTING = (0.2, 0.7, 0.3, 40.0)
VIEWS = {"oblique": (30, 20), "front": (0, 0), "side": (90, 0), "below": (0, -90)}
TURNTABLE = [(float(a), 20.0) for a in range(0, 360, 10)]
MODES = ["mip", "minip", "xray", "average", "dvr-opaque", "dvr-faint", "dvr-shaded", "iso"]
VTK_MODES = {"mip", "minip", "dvr-opaque", "dvr-faint", "dvr-shaded"}
VOLUMES = ["engine", "mr-head", "CT_AVM", "heptane", "ct-body", "specimen"]
#: The issue's targets: VTK / voxray at the worst cell, per mode family.
TARGETS = {"mip": 3.0, "minip": 3.0, "dvr-opaque": 3.0, "dvr-faint": 3.0, "dvr-shaded": 3.0}
#: Full-quality 512 x 512 renders of the 1024 x 1024 x 256 volume, 2 threads (ms).
LARGE_TARGETS = {"mip": 300.0, "dvr-opaque": 150.0, "dvr-faint": 150.0, "dvr-shaded": 150.0}


# -- volumes and their looks ------------------------------------------------------------------

def load_volume(name: str, data: Path) -> voxray.Volume:
    if name == "ct-body":
        return phantoms.ct_body()
    if name == "specimen":
        return phantoms.specimen()
    files = {"engine": "engine.nii.gz", "mr-head": "dicom-mr-head", "CT_AVM": "CT_AVM.nii.gz",
             "heptane": "heptane.nii.gz"}
    return voxray.load(data / files[name])


def otsu(sample: np.ndarray, bins: int = 256) -> float:
    """Otsu's threshold of ``sample``: the split of its histogram with the largest variance
    between the two classes (background and object)."""
    counts, edges = np.histogram(sample, bins=bins)
    mids = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(counts)
    w1 = w0[-1] - w0
    m0 = np.cumsum(counts * mids)
    mean0 = m0 / np.maximum(w0, 1)
    mean1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mean0 - mean1) ** 2
    return float(edges[1:][np.argmax(between[:-1])])


class Look:
    """What a volume is shown with, the same for both renderers: the background below Otsu's
    threshold hidden, the transfer function's ramps at the quantiles of the object above it,
    and the iso level at the object's median."""

    def __init__(self, vol: voxray.Volume):
        data = vol.data
        sample = data.ravel()[:: max(1, data.size // 4_000_000)].astype(np.float64)
        sample = sample[np.isfinite(sample)]
        lo, hi = float(sample.min()), float(np.nanmax(data))
        t0 = otsu(sample)
        t1, t2 = np.quantile(sample[sample > t0], [0.5, 0.9])
        eps = 1e-3 * (hi - lo)
        t1, t2 = max(t1, t0 + eps), max(t2, t0 + 2 * eps)
        self.range = (lo, hi)
        self.opaque = TransferFunction([(lo, 0, 0, 0, 0), (t0, 0, 0, 0, 0), (t1, 0.8, 0.5, 0.3, 0.3),
                                        (t2, 0.9, 0.8, 0.7, 0.6), (max(hi, t2 + eps), 1, 1, 1, 0.9)])
        self.faint = TransferFunction([(p[0], *p[1:4], p[4] * 0.02 / 0.9) for p in self.opaque.points])
        self.iso = float(t1)

    def mapped(self, f) -> "Look":
        """The same look for the volume's values mapped by the increasing linear ``f``."""
        out = object.__new__(Look)
        out.range = (f(self.range[0]), f(self.range[1]))
        out.opaque = TransferFunction([(f(p[0]), *p[1:]) for p in self.opaque.points])
        out.faint = TransferFunction([(f(p[0]), *p[1:]) for p in self.faint.points])
        out.iso = f(self.iso)
        return out


def voxray_render(vol, look: Look, mode: str, cam: Camera, threads: int = THREADS):
    kw = dict(camera=cam, size=SIZE, threads=threads)
    if mode.startswith("dvr"):
        tf = look.faint if mode == "dvr-faint" else look.opaque
        return voxray.render(vol, "dvr", transfer_function=tf, shade=mode == "dvr-shaded", lighting=LIGHTING, **kw)
    if mode == "iso":
        return voxray.render(vol, "iso", iso_level=look.iso, **kw)
    return voxray.render(vol, mode, **kw)


# -- VTK ----------------------------------------------------------------------------------------

class VtkScene:
    """One VTK FixedPoint pipeline (one blend mode and look) on a shared vtkImageData, aimed
    through voxray's resolved cameras."""

    def __init__(self, vol, image, look: Look, mode: str, step: float, threads: int = THREADS):
        import vtk

        vtk.vtkObject.GlobalWarningDisplayOff()
        mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        mapper.SetInputData(image)
        {"mip": mapper.SetBlendModeToMaximumIntensity, "minip": mapper.SetBlendModeToMinimumIntensity}.get(
            mode, mapper.SetBlendModeToComposite)()
        mapper.SetAutoAdjustSampleDistances(0)
        mapper.SetLockSampleDistanceToInputSpacing(0)
        mapper.SetSampleDistance(step)
        mapper.SetImageSampleDistance(1.0)
        mapper.SetNumberOfThreads(threads)
        prop = vtk.vtkVolumeProperty()
        prop.SetInterpolationTypeToLinear()
        ctf, otf = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
        if mode.startswith("dvr"):
            for value, r, g, b, a in (look.faint if mode == "dvr-faint" else look.opaque).points:
                ctf.AddRGBPoint(value, r, g, b)
                otf.AddPoint(value, a)
            prop.SetScalarOpacityUnitDistance(min(vol.spacing))
            if mode == "dvr-shaded":
                prop.ShadeOn()
                amb, diff, spec, shin = LIGHTING
                prop.SetAmbient(amb)
                prop.SetDiffuse(diff)
                prop.SetSpecular(spec)
                prop.SetSpecularPower(shin)
        else:
            lo, hi = look.range
            ctf.AddRGBPoint(lo, 0, 0, 0)
            ctf.AddRGBPoint(hi, 1, 1, 1)
            otf.AddPoint(lo, 1)
            otf.AddPoint(hi, 1)
        prop.SetColor(ctf)
        prop.SetScalarOpacity(otf)
        actor = vtk.vtkVolume()
        actor.SetMapper(mapper)
        actor.SetProperty(prop)
        self.ren = vtk.vtkRenderer()
        self.ren.AddVolume(actor)
        self.win = vtk.vtkRenderWindow()
        self.win.SetOffScreenRendering(1)
        self.win.AddRenderer(self.ren)
        self.win.SetSize(SIZE, SIZE)
        # VTK's world is the grid's frame: q = origin + R^T (p - origin) for voxray's world p.
        self.turn = np.asarray(vol.direction, np.float64).T
        self.origin = np.asarray(vol.origin, np.float64)
        self.center = self.origin + self.turn @ (np.asarray(vol.center) - self.origin)

    def aim(self, camera: dict) -> None:
        cam = self.ren.GetActiveCamera()
        cam.ParallelProjectionOn()
        forward = self.turn @ np.asarray(camera["forward"], np.float64)
        cam.SetFocalPoint(*self.center)
        cam.SetPosition(*(self.center - forward * 1e4))
        cam.SetViewUp(*(self.turn @ np.asarray(camera["up"], np.float64)))
        cam.SetParallelScale(camera["pixel"] * SIZE / 2)
        self.ren.ResetCameraClippingRange()

    def render(self) -> None:
        self.ren.GetActiveCamera().Modified()  # force a new frame
        self.win.Render()


def vtk_image(vol):
    """The voxels as vtkImageData in the grid's own frame (spacing and origin, no direction)."""
    import vtk
    from vtk.util import numpy_support

    image = vtk.vtkImageData()
    image.SetDimensions(*vol.dims)
    image.SetSpacing(*vol.spacing_xyz)
    image.SetOrigin(*vol.origin)
    types = {np.dtype(np.uint8): vtk.VTK_UNSIGNED_CHAR, np.dtype(np.uint16): vtk.VTK_UNSIGNED_SHORT,
             np.dtype(np.int16): vtk.VTK_SHORT, np.dtype(np.float32): vtk.VTK_FLOAT}
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(np.ascontiguousarray(vol.data).ravel(), deep=False,
                                                               array_type=types[vol.data.dtype]))
    image._keep = vol.data  # the array VTK reads without copying
    return image


# -- measuring ------------------------------------------------------------------------------------

def measure_volume(name, vol, modes, use_vtk, repeat, turntable):
    """Per mode and view: voxray's and VTK's median seconds."""
    look = Look(vol)
    step = 0.5 * min(vol.spacing)
    scenes = {}
    if use_vtk:
        image = vtk_image(vol)
        scenes = {m: VtkScene(vol, image, look, m, step) for m in modes if m in VTK_MODES}
    cells = {}
    for view, (az, el) in VIEWS.items():
        cam = Camera(azimuth=az, elevation=el)
        resolved = voxray.render(vol, "mip", camera=cam, size=8).camera
        full = voxray.render(vol, "mip", camera=cam, size=SIZE).camera
        assert abs(full["pixel"] * SIZE - resolved["pixel"] * 8) < 1e-6 * full["pixel"] * SIZE
        contenders = {}
        for m in modes:
            contenders[("voxray", m)] = lambda m=m, cam=cam: voxray_render(vol, look, m, cam)
            if m in scenes:
                scenes[m].aim(full)
                contenders[("vtk", m)] = scenes[m].render
        # Each VTK scene keeps its camera between rounds; voxray's renders take theirs.
        med = rounds(contenders, repeat)
        for m in modes:
            cells[(m, view)] = (med[("voxray", m)], med.get(("vtk", m)))
        print(f"  {name} {view}: " + ", ".join(f"{m} {cells[(m, view)][0] * 1e3:.0f}" for m in modes),
              file=sys.stderr)
    if turntable:
        for m in modes:
            ours, theirs = [], []
            for az, el in TURNTABLE:
                cam = Camera(azimuth=az, elevation=el)
                t = time.perf_counter()
                img = voxray_render(vol, look, m, cam)
                ours.append(time.perf_counter() - t)
                if m in scenes:
                    scenes[m].aim(img.camera)
                    t = time.perf_counter()
                    scenes[m].render()
                    theirs.append(time.perf_counter() - t)
            cells[(m, "turntable")] = (statistics.mean(ours), statistics.mean(theirs) if theirs else None)
            cells[(m, "turntable-worst")] = (max(ours), max(theirs) if theirs else None)
        print(f"  {name} turntable done", file=sys.stderr)
    return cells


def thread_scaling(vol, look, modes, repeat):
    cam = Camera(azimuth=30, elevation=20)
    contenders = {(m, t): (lambda m=m, t=t: voxray_render(vol, look, m, cam, threads=t))
                  for m in modes for t in (1, 2)}
    med = rounds(contenders, repeat)
    return {m: med[(m, 1)] / med[(m, 2)] for m in modes}


def kept_after_all_modes(vol, look) -> float:
    cam = Camera(azimuth=30, elevation=20)
    for m in MODES:
        voxray_render(vol, look, m, cam)
    return vol.kept_bytes / vol.nbytes


def types_matrix(repeat):
    """ct-body as each voxel type: voxray's median seconds per (type, mode, view)."""
    base = phantoms.ct_body()
    hu = base.data
    look16 = Look(base)
    maps = {
        "int16": (lambda v: v, hu),
        "uint16": (lambda v: v + 1024.0, (hu.astype(np.int32) + 1024).astype(np.uint16)),
        "float32": (lambda v: v, hu.astype(np.float32)),
        "uint8": (lambda v: (v + 1024.0) / 16.0, ((hu.astype(np.float32) + 1024.0) / 16.0).astype(np.uint8)),
    }
    modes = ["mip", "minip", "xray", "dvr-opaque", "dvr-shaded"]
    out = {}
    vols = {t: (voxray.Volume(d, spacing=base.spacing), look16.mapped(f)) for t, (f, d) in maps.items()}
    for view in ("oblique", "side"):
        cam = Camera(azimuth=VIEWS[view][0], elevation=VIEWS[view][1])
        contenders = {(t, m): (lambda v=v, lk=lk, m=m: voxray_render(v, lk, m, cam))
                      for t, (v, lk) in vols.items() for m in modes}
        med = rounds(contenders, repeat)
        for k, v in med.items():
            out[(k[0], k[1], view)] = v
    return out, modes


# -- report -------------------------------------------------------------------------------------

def fmt_cell(ours, theirs):
    if theirs is None:
        return f"{ours * 1e3:.0f}"
    return f"{ours * 1e3:.0f} / {theirs * 1e3:.0f} ({theirs / ours:.2f}x)"


def report(args, results, types, scaling, kept, shapes) -> str:
    views = list(VIEWS) + (["turntable"] if not args.no_turntable else [])
    lines = [
        "## The speed matrix",
        "",
        f"Produced by `python benchmarks/bench_matrix.py{' ' + ' '.join(args.argv) if args.argv else ''}` "
        "(see its docstring for the setup).",
        "",
        machine_line(),
        "",
        f"{SIZE} x {SIZE} pixels, orthographic, trilinear, sample distance half the smallest spacing, {THREADS} "
        f"threads each. Each cell: voxray ms / VTK FixedPoint ms (VTK / voxray), the median of {args.rounds} "
        "interleaved rounds; the turntable column is the mean frame of 36 (its slowest frame in the worst-view "
        "column's reckoning). Worst / best view: voxray's slowest view over its fastest, turntable frames included.",
        "",
    ]
    worst = {}
    spread = {}
    for name, cells in results.items():
        lines += [f"### {name} ({shapes[name]})", "",
                  "| mode | " + " | ".join(views) + " | worst / best view |",
                  "| --- | " + " | ".join("---" for _ in views) + " | --- |"]
        for m in MODES:
            if (m, "oblique") not in cells:
                continue
            row = [fmt_cell(*cells[(m, v)]) for v in views]
            times = [cells[(m, v)][0] for v in VIEWS]
            if (m, "turntable-worst") in cells:
                times.append(cells[(m, "turntable-worst")][0])
            fastest = min(times + ([cells[(m, "turntable")][0]] if (m, "turntable") in cells else []))
            ratio = max(times) / fastest
            lines.append(f"| {m} | " + " | ".join(row) + f" | {ratio:.2f} |")
            if spread.get(m, (0,))[0] < ratio:
                spread[m] = (ratio, name)
            for v in views:
                ours, theirs = cells[(m, v)]
                if theirs is not None and (m not in worst or theirs / ours < worst[m][0]):
                    worst[m] = (theirs / ours, f"{name}, {v}")
        lines.append("")
    lines += ["### Worst cells", "",
              "| mode | worst VTK / voxray (where) | target | worst / best view (where) | target |",
              "| --- | --- | --- | --- | --- |"]
    for m in MODES:
        if m not in spread:
            continue
        w = f"{worst[m][0]:.2f}x ({worst[m][1]})" if m in worst else "n/a (no VTK blend)"
        t = TARGETS.get(m)
        tw = (f"{t:.0f}x: {'met' if m in worst and worst[m][0] >= t else 'not met'}" if t else
              ("faster than VTK: " + ("met" if worst[m][0] >= 1 else "not met") if m in worst else "-"))
        lines.append(f"| {m} | {w} | {tw} | {spread[m][0]:.2f} ({spread[m][1]}) | 2: "
                     f"{'met' if spread[m][0] <= 2 else 'not met'} |")
    if "specimen" in results:
        cells = results["specimen"]
        lines += ["", "### 1024 x 1024 x 256 at full quality", "",
                  "| mode | slowest view (ms) | target (ms) |", "| --- | --- | --- |"]
        for m, target in LARGE_TARGETS.items():
            if (m, "oblique") in cells:
                slowest = max(cells[(m, v)][0] for v in VIEWS) * 1e3
                lines.append(f"| {m} | {slowest:.0f} | {target:.0f}: {'met' if slowest <= target else 'not met'} |")
    if types:
        out, modes = types
        lines += ["", "### Voxel types", "",
                  "`ct-body` (512 x 512 x 400) stored as each type, voxray alone (ms); last column: the slowest type "
                  "over the fastest (target 1.5).", "",
                  "| mode | view | uint8 | uint16 | int16 | float32 | slowest / fastest |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for m in modes:
            for view in ("oblique", "side"):
                ts = [out[(t, m, view)] for t in ("uint8", "uint16", "int16", "float32")]
                lines.append(f"| {m} | {view} | " + " | ".join(f"{t * 1e3:.0f}" for t in ts)
                             + f" | {max(ts) / min(ts):.2f} |")
    if scaling:
        lines += ["", "### Threads and memory", "",
                  "| volume | 1 -> 2 threads (" + ", ".join(scaling[next(iter(scaling))]) + ") | kept / volume size |",
                  "| --- | --- | --- |"]
        for name in results:
            sc = ", ".join(f"{v:.2f}x" for v in scaling[name].values())
            lines.append(f"| {name} | {sc} | {kept[name]:.2f} |")
        lines += ["", "Targets: 1 -> 2 threads at least 1.8x; what voxray keeps at most 1.5x the volume."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--out", default=None)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--volumes", default=",".join(VOLUMES))
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--no-turntable", action="store_true")
    ap.add_argument("--no-vtk", action="store_true")
    ap.add_argument("--no-types", action="store_true")
    args = ap.parse_args(argv)
    args.argv = list(argv if argv is not None else sys.argv[1:])
    names = [n for n in args.volumes.split(",") if n]
    modes = [m for m in args.modes.split(",") if m]
    for n in names:
        if n not in VOLUMES:
            sys.exit(f"bench: unknown volume {n!r}; choose from {', '.join(VOLUMES)}")
    for m in modes:
        if m not in MODES:
            sys.exit(f"bench: unknown mode {m!r}; choose from {', '.join(MODES)}")
    full = names == VOLUMES and modes == MODES and not (args.no_turntable or args.no_vtk or args.no_types)
    out = Path(args.out) if args.out else (DEFAULT_OUT if full else None)
    results, scaling, kept, shapes = {}, {}, {}, {}
    for name in names:
        vol = load_volume(name, Path(args.data))
        _ = vol.data
        shapes[name] = " x ".join(map(str, vol.dims)) + f" {vol.dtype}"
        print(f"{name}: {shapes[name]}", file=sys.stderr)
        results[name] = measure_volume(name, vol, modes, not args.no_vtk, args.rounds, not args.no_turntable)
        look = Look(vol)
        scaling[name] = thread_scaling(vol, look, [m for m in ("mip", "dvr-opaque") if m in modes], args.rounds)
        fresh = voxray.Volume(vol.data, spacing=vol.spacing, origin=vol.origin, direction=vol.direction)
        kept[name] = kept_after_all_modes(fresh, look)
        del vol, fresh
    types = None if args.no_types else types_matrix(args.rounds)
    text = report(args, results, types, scaling, kept, shapes)
    print(text)
    if out is not None:
        write_section(out, "bench_matrix", text)


if __name__ == "__main__":
    main()
