"""What the benchmark scripts share: interleaved timing rounds, PSNR, VTK scene setup with
voxray's camera, and writing one script's section of BENCHMARKS.md without touching the rest."""

from __future__ import annotations

import os
import platform
import random
import statistics
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"


def rounds(contenders: dict, repeat: int) -> dict:
    """Median seconds per contender. Every round runs each contender once, so the machine's
    noise falls on all of them alike, in an order shuffled afresh each round (seeded): what
    ran just before (the caches it left, a second core it left idle) is a different contender
    from round to round, not always the same one."""
    for fn in contenders.values():
        fn()  # warm-up
    order = list(contenders)
    shuffle = random.Random(0).shuffle
    times = {k: [] for k in contenders}
    for _ in range(repeat):
        shuffle(order)
        for k in order:
            t = time.perf_counter()
            contenders[k]()
            times[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def runs_of_rounds(contenders: dict, repeat: int, runs: int) -> list[dict]:
    """:func:`rounds` taken ``runs`` times over, one dict of medians per run: the machine's speed
    drifts over minutes, so a report takes the medians over the runs (see :func:`over_runs`)."""
    per_run = []
    for run in range(runs):
        per_run.append(rounds(contenders, repeat))
        if runs > 1:
            print(f"run {run + 1} of {runs} done", file=sys.stderr)
    return per_run


def over_runs(values) -> tuple[float, float, float]:
    """The median, lowest and highest of one quantity's per-run values."""
    values = list(values)
    return statistics.median(values), min(values), max(values)


def psnr(img, ref, peak: float = 1.0) -> float:
    mse = float(np.mean((np.asarray(img, np.float64) - ref) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(peak * peak / mse)


def machine_line() -> str:
    import vtk

    return (f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}; VTK {vtk.vtkVersion.GetVTKVersion()}.")


def vtk_image_data(vol):
    """The volume as vtkImageData (axis-aligned geometry only)."""
    import vtk
    from vtk.util import numpy_support

    image = vtk.vtkImageData()
    image.SetDimensions(*vol.dims)
    image.SetSpacing(*vol.spacing_xyz)
    image.SetOrigin(*vol.origin)
    types = {np.dtype(np.uint8): vtk.VTK_UNSIGNED_CHAR, np.dtype(np.uint16): vtk.VTK_UNSIGNED_SHORT,
             np.dtype(np.int16): vtk.VTK_SHORT, np.dtype(np.float32): vtk.VTK_FLOAT}
    image.GetPointData().SetScalars(
        numpy_support.numpy_to_vtk(np.ascontiguousarray(vol.data).ravel(), deep=True,
                                   array_type=types[vol.data.dtype]))
    return image


def vtk_window(actor, vol, camera: dict, size: int):
    """An off-screen window showing ``actor`` through voxray's resolved orthographic camera."""
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()
    ren = vtk.vtkRenderer()
    ren.AddVolume(actor)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(size, size)
    cam = ren.GetActiveCamera()
    cam.ParallelProjectionOn()
    center = vol.center
    cam.SetFocalPoint(*center)
    cam.SetPosition(*(center - np.asarray(camera["forward"]) * 1000))
    cam.SetViewUp(*camera["up"])
    cam.SetParallelScale(camera["pixel"] * size / 2)
    ren.ResetCameraClippingRange()
    return win, ren


def vtk_pixels(win, size: int) -> np.ndarray:
    """The window's RGB as floats in [0, 1], row 0 at the top."""
    import vtk
    from vtk.util import numpy_support

    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.Update()
    out = numpy_support.vtk_to_numpy(grab.GetOutput().GetPointData().GetScalars())
    return out.reshape(size, size, -1)[::-1, :, :3].astype(np.float64) / 255.0


def write_section(path: Path, name: str, text: str) -> None:
    """Replace the part of ``path`` between this script's markers (or append it)."""
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    block = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in old and end in old:
        new = old[: old.index(begin)] + block + old[old.index(end) + len(end):]
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(new)
